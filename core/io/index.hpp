#pragma once
// The results index (SPEC §5 "Index"): one SQLite file that every stage appends its run to, and that
// pilebed-query reads. The schema is results_schema/index.sql (documented in results_schema/index.md);
// this module is the only code that speaks SQLite, and the connection hides behind an opaque pointer.
//
// Concurrency: parallel `make -j` stages each open their own Index on the same file. The file is kept in
// WAL mode (readers never block the writer), every write is one `BEGIN IMMEDIATE` transaction (a writer
// takes the lock up front, so it never fails half-way on a lock upgrade), and a lock that stays taken for
// longer than the busy timeout is reported, not waited on forever. One Index object belongs to one thread,
// and to one process: open a new one after fork().
//
// On a cluster the index is not written by the jobs: SQLite's WAL mode needs memory shared by every
// process on one host, and its locks are unreliable over a network file system. Each job writes its runs
// into a record of its own instead (Mode::record: an index file only that job opens), and one process
// folds the records into the index afterwards (merge_records). results_schema/index.md, "Records".
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/model/pile_layout.hpp"

namespace pilebed {

// The schema version this build writes (results_schema/index.md, "Changing the schema").
inline constexpr int kIndexSchemaVersion = 4;

// The stages of this build's pipeline. The index takes any stage name (check_stage_name): a new stage
// needs no schema change, and these are only the names the stage executables record.
enum class Stage { fit, deposit, install, cure, load };
// abandoned: a run killed while running, found so by the next run of its output (which holds the output's
// lock, so the first one's process is gone); superseded: an ok run whose output a later ok run of the same
// file replaced. Both name that run (RunRecord::replaced_by).
enum class RunStatus { running, ok, failed, abandoned, superseded };
// at_0_1D: at settlement 0.1 D (the design criterion); max: where R_t is largest over the loading.
enum class CapacityKind { at_0_1D, max };

// Spelled as in the index ('at_0.1D' for CapacityKind::at_0_1D).
std::string_view to_string(Stage stage);
std::string_view to_string(RunStatus status);
std::string_view to_string(CapacityKind kind);
// A stage name the index takes: a lowercase letter, then lowercase letters, digits or '_', at most
// kMaxStageName characters ("fit", "load", a later "extract"). Throws InputError(source, field, ...) for
// any other.
inline constexpr std::size_t kMaxStageName = 32;
void check_stage_name(std::string_view name, const std::string& source, const std::string& field = "stage");

struct CaseRecord {
  std::string name;         // single_open | three_open | three_closed | ...
  std::string scale;        // paper | demo | tiny | ...
  std::string description;  // kept from the first writer that gave one
};

// One run of a stage. In every text field, empty means "not known" and is stored as NULL.
struct RunRecord {
  std::int64_t run_id = 0;                 // given by the index; ignored by begin_run
  std::optional<CaseRecord> case_record;   // none for runs every case shares (fit, deposit)
  std::string stage;                       // to_string(Stage::...) or a later stage's name (check_stage_name)
  std::optional<std::int64_t> parent_run_id;  // the run whose output this one read
  std::string input_digest;
  std::string output_digest;
  std::string output_path;
  // output_path made absolute and normal (the stage's lock guards this file): begin_run marks the runs of
  // it still `running` abandoned, and an ok finish_run supersedes its earlier ok runs. Empty: neither.
  std::string output_file;
  RunStatus status = RunStatus::running;   // begin_run always starts `running`
  std::string started_at;                  // ISO-8601 UTC, set by the index
  std::string ended_at;                    // set by finish_run
  std::optional<double> wall_time_s;
  std::optional<std::int64_t> steps;
  std::optional<int> threads;
  std::string program_version;
  std::string git_revision;
  std::optional<std::int64_t> seed;
  std::string scene_digest;
  std::string message;                     // why a run failed
  std::optional<std::int64_t> replaced_by;  // abandoned or superseded: the run that replaced it
};

// What finish_run records; empty/none leaves what begin_run stored.
struct RunFinish {
  std::string output_digest;
  std::string output_path;
  std::optional<double> wall_time_s;
  std::optional<std::int64_t> steps;
  std::string message;
};

struct Parameter {
  std::string name;
  std::string value;  // as written in the scene or on the command line
  std::string unit;
};

struct Metric {
  std::string name;
  double value = 0;
  std::string unit;
};

// Tip capacity of one pile, N per metre of thickness. R_s = R_fi + W, R_t = (R_p + R_s) + R_fe and
// R_p + R_s are computed by the index, not given.
struct Capacity {
  int pile_index = 0;
  PipeRole role = PipeRole::Single;  // its place in the row (never Joint); the reported pile is `reported`, not a role
  bool reported = false;  // the pile the run reports (PileLayout::reported): one per run and kind at most
  CapacityKind kind = CapacityKind::at_0_1D;
  double settlement_m = 0;
  double r_p = 0;         // on the tip segments
  double r_fi = 0;        // on the inner faces
  double w = 0;           // weight of the soil inside the pipe
  double r_s_direct = 0;  // force across the tip plane inside the pipe
  double r_fe = 0;        // on the outer faces within 1 D above the tip
};

// One sample of the energy ledger, J per metre of thickness (SPEC §2).
struct LedgerRow {
  std::int64_t step = 0;
  double time_s = 0;
  double e_pot = 0, e_kin = 0, e_strain = 0;   // state at this step
  double d_visc = 0, d_fric = 0, w_boundary = 0;  // cumulative since the run started
  double err_abs = 0, err_rel = 0;
};

// A run made as one variant of a study (the stage's --study and --variant; table study_runs): one
// setting of one knob. reference: the study's most accurate setting, which the others are compared with.
struct StudyTag {
  std::string study;            // the knob, e.g. load_rate: a name check_stage_name would take
  std::string variant;          // its setting, e.g. v0.15 (letters, digits, '_', '.', '-')
  std::optional<double> value;  // the knob's value, for ordering and the halving/doubling check
  bool reference = false;
};

// The answer to a query, as text: what a report prints, not what a computation reads.
struct Table {
  struct Cell {
    std::optional<std::string> text;  // nullopt: SQL NULL
    bool number = false;              // INTEGER or REAL, printed so that it reads back to the same bits
  };
  std::vector<std::string> columns;
  std::vector<std::vector<Cell>> rows;
};

// An ORDER BY term for rows with a case_name column: the cases in the order of the study's Table 2
// columns, others after them by name.
inline constexpr const char* kTable2CaseOrder =
    "CASE case_name WHEN 'single_open' THEN 0 WHEN 'three_open' THEN 1 WHEN 'three_closed' THEN 2 ELSE 3 END, "
    "case_name";

enum class TableFormat { aligned, csv, json };
// aligned: columns padded, numbers right-aligned and shown to 6 significant digits (for reading);
// csv: RFC 4180, NULL as an empty field and the empty string as "";
// json: an array of objects keyed by column name, numbers unquoted, NULL as null.
std::string format_table(const Table& table, TableFormat format);

class Index {
 public:
  enum class Mode {
    read_only,   // the file must exist and hold an index of this version
    read_write,  // created, or migrated to this version, when needed
    // A per-job record: read_write for one process on any file system. Rollback journal instead of WAL
    // and the lock held exclusively from the first read to the close, so SQLite needs no shared memory
    // and takes no lock a network file system could lose; another process opening it waits for the
    // busy timeout and is refused. Parents are not found in a record (find_run_by_output looks only in
    // it): merge_records links them by digest.
    record,
  };

  // Throws InputError naming `path` for a missing file (read_only), a file that is not SQLite, an
  // SQLite file that is not a pilebed index, or an index newer than this build; none of these is
  // modified.
  explicit Index(const std::string& path, Mode mode = Mode::read_write, double busy_timeout_s = 30.0);
  ~Index();
  Index(const Index&) = delete;
  Index& operator=(const Index&) = delete;

  const std::string& path() const;
  int schema_version() const;

  // A write transaction: BEGIN IMMEDIATE when outermost, a savepoint when nested. Rolled back on
  // destruction unless committed, so an exception leaves the index as it was. Every add_* call runs
  // inside one; wrap several calls to make them land together or not at all.
  class Transaction {
   public:
    explicit Transaction(Index& index);
    ~Transaction();
    Transaction(const Transaction&) = delete;
    Transaction& operator=(const Transaction&) = delete;
    void commit();

   private:
    Index& index_;
    int depth_;
    bool open_ = true;
  };

  // Records a new run, status running; creates its case if new. Returns the run id. InputError naming the
  // index and "runs.stage" for a stage name check_stage_name refuses. With run.output_file, the runs of
  // that file still `running` become abandoned, replaced by this one: the caller holds the file's lock
  // (OutputLock), so their processes are gone.
  std::int64_t begin_run(const RunRecord& run);
  // status must be ok or failed; the run must be running. An ok run of an output_file supersedes the
  // file's other ok runs (the one that ended last stays ok).
  void finish_run(std::int64_t run_id, RunStatus status, const RunFinish& result = {});
  void add_parameters(std::int64_t run_id, const std::vector<Parameter>& parameters);
  void add_capacities(std::int64_t run_id, const std::vector<Capacity>& capacities);
  void add_metrics(std::int64_t run_id, const std::vector<Metric>& metrics);
  void add_ledger(std::int64_t run_id, const std::vector<LedgerRow>& rows);
  // Tags a run as a variant of a study. InputError naming the index and the field for a study or variant
  // name outside the spelling StudyTag gives.
  void add_study_run(std::int64_t run_id, const StudyTag& tag);
  // Replaces a finished run's message (why it failed: the stage's error, known only after the run ended).
  void set_run_message(std::int64_t run_id, const std::string& message);

  // The run and its ancestors, the run first, the root (no parent) last.
  std::vector<RunRecord> lineage(std::int64_t run_id) const;
  // The newest successful run that wrote a file with this digest: how a stage finds its parent run
  // from the parent digest recorded in its input checkpoint. An ok run before a superseded one (a
  // superseded run did write that file; a child that read it before the later run replaced it is its).
  std::optional<std::int64_t> find_run_by_output(const std::string& digest) const;

  // One SQL statement; `params` bind to ?1, ?2, ... as text. Bad SQL is an InputError, and so is a
  // statement that writes when the index is open read-only. Meant for reading: a write made through it
  // (read_write mode) bypasses the checks of the add_* calls.
  Table query(std::string_view sql, const std::vector<std::string>& params = {}) const;

  // What merge_records did: how many runs it copied, how many the index already held (records merged
  // before), and how many it left out because their record still says `running` or `abandoned` (attempts
  // killed before they finished, whose job was then run again).
  struct MergeSummary {
    int records = 0;
    int runs_added = 0;
    int runs_present = 0;
    int attempts_left_out = 0;
  };
  // Folds records (files written with Mode::record, or any index of this version) into this index, all
  // of them in one transaction. A run is identified by stage, case, output path, input digest and start
  // time, whatever it ended as (never by the bytes it wrote: two runs may write equal files), so merging a
  // record twice adds nothing. Of the ok runs of one output file the one that ended last stays ok, the
  // others become superseded, as finish_run does it. Run
  // and case ids are given anew; a run's parent is the newest ok run whose output digest is the run's
  // input digest, found in this index as the stages find it when writing directly, and records are taken
  // parents first. Every record is checked before anything is written, and an InputError names the first
  // one refused, its field and what was expected: not an index, damaged (SQLite's quick_check), an
  // unfinished transaction in a journal beside it, no finished run, an ok run without its output digest,
  // a load run without capacities, a stage name check_stage_name does not take. Then the index is left as
  // it was.
  MergeSummary merge_records(const std::vector<std::string>& records);

  // The schema and migrations compiled into this build (for the tests that hold them to the files in
  // results_schema/). migration_sql(v) upgrades version v to v + 1.
  static std::string_view schema_sql();
  static std::string_view migration_sql(int from_version);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace pilebed
