#include "core/io/index_sqlite.hpp"

namespace pilebed {

using index_sql::Connection;
using index_sql::Stmt;

// Merging records (results_schema/index.md, "Records")

namespace {

// One finished run of a record: what merge_records orders by and looks up; the rest is copied as is.
struct RecordRun {
  std::size_t record = 0;  // position in the list of records
  std::int64_t run_id = 0;  // its id in the record
  std::string stage, status, input_digest, output_digest, output_path, output_file, started_at;
  std::optional<CaseRecord> case_record;
};

// Copies the rows `select` yields for run `from_id` of `from` into `to` through `insert`, whose ?1 is
// the run's new id and ?2, ?3, ... the selected columns in order. Values go across as SQLite holds them
// (type and bits), so a capacity reads back as the same double it was in the record.
void copy_rows(const Connection& from, std::int64_t from_id, std::string_view select, const Connection& to,
               std::int64_t to_id, std::string_view insert, const std::string& what) {
  Stmt src(from, select, what);
  src.bind(1, from_id);
  Stmt dst(to, insert, what);
  const int n = sqlite3_column_count(src.get());
  while (src.step()) {
    dst.bind(1, to_id);
    for (int c = 0; c < n; ++c) dst.bind_value(c + 2, sqlite3_column_value(src.get(), c));
    dst.run();
  }
}

// Parents before children: Kahn's order over "my input digest is your output digest", taking among the
// runs that are free the one that started first (then record and run id), so the order, and with it the
// run ids the index hands out, depends only on the records, not on the order they were named in.
std::vector<RecordRun> parents_first(std::vector<RecordRun> runs, const std::vector<std::string>& records) {
  std::map<std::string, std::vector<std::size_t>> producers;  // output digest -> ok runs that wrote it
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (runs[i].status == "ok" || runs[i].status == "superseded") producers[runs[i].output_digest].push_back(i);
  std::vector<std::size_t> waiting(runs.size(), 0);
  std::vector<std::vector<std::size_t>> children(runs.size());
  for (std::size_t i = 0; i < runs.size(); ++i) {
    if (runs[i].input_digest.empty()) continue;
    const auto p = producers.find(runs[i].input_digest);
    if (p == producers.end()) continue;
    for (std::size_t j : p->second) {
      if (j == i) continue;
      children[j].push_back(i);
      ++waiting[i];
    }
  }
  auto key = [&](std::size_t i) { return std::tie(runs[i].started_at, runs[i].record, runs[i].run_id); };
  auto earlier = [&](std::size_t a, std::size_t b) { return key(a) < key(b); };
  std::set<std::size_t, decltype(earlier)> free(earlier);
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (waiting[i] == 0) free.insert(i);
  std::vector<RecordRun> out;
  out.reserve(runs.size());
  while (!free.empty()) {
    const std::size_t i = *free.begin();
    free.erase(free.begin());
    out.push_back(runs[i]);
    for (std::size_t c : children[i])
      if (--waiting[c] == 0) free.insert(c);
  }
  if (out.size() != runs.size()) {
    for (std::size_t i = 0; i < runs.size(); ++i)
      if (waiting[i] != 0)
        throw InputError(records[runs[i].record], "runs.input_digest",
                         "a lineage without cycles (no run reads a file that it or its descendants wrote)",
                         "run " + std::to_string(runs[i].run_id) + " in a cycle");
  }
  return out;
}

}  // namespace

namespace {

// A record opened read-only: refused when its job left an unfinished transaction or the file is damaged;
// its finished runs, each checked (a known stage, an ok run's digest, an ok load's capacities); `running`
// counts the attempts its job never finished (still running, or abandoned by the job's next attempt).
std::vector<RecordRun> read_record(const Connection& rec, const std::string& path, std::size_t k, int& running) {
  {
    Stmt q(rec, "PRAGMA quick_check", "quick_check");
    q.step();
    if (q.text(0) != "ok") throw InputError(path, "quick_check", "an intact SQLite file (quick_check: ok)", q.text(0));
  }
  Stmt s(rec,
         "SELECT r.run_id, r.stage, r.status, r.input_digest, r.output_digest, r.started_at, c.name, c.scale,"
         " c.description, (SELECT count(*) FROM capacities k WHERE k.run_id = r.run_id), r.output_path,"
         " r.output_file"
         " FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id ORDER BY r.run_id",
         "runs");
  std::vector<RecordRun> runs;
  running = 0;
  while (s.step()) {
    RecordRun r;
    r.record = k;
    r.run_id = s.integer(0);
    r.stage = s.text(1);
    r.status = s.text(2);
    r.input_digest = s.text(3);
    r.output_digest = s.text(4);
    r.started_at = s.text(5);
    if (!s.null(6)) r.case_record = CaseRecord{s.text(6), s.text(7), s.text(8)};
    r.output_path = s.text(10);
    r.output_file = s.text(11);
    if (r.status == "running" || r.status == "abandoned") {
      ++running;
      continue;
    }
    const std::string field = "runs[run_id " + std::to_string(r.run_id) + "].";
    check_stage_name(r.stage, path, field + "stage");
    const bool wrote = r.status == "ok" || r.status == "superseded";
    if (wrote && r.output_digest.empty())
      throw InputError(path, field + "output_digest", "the digest of the file an ok run wrote", "none");
    if (wrote && r.stage == "load" && s.integer(9) == 0)
      throw InputError(path, field + "capacities", "the capacities an ok load run records", "none");
    runs.push_back(std::move(r));
  }
  if (runs.empty())
    throw InputError(path, "runs.status", "a finished run (ok or failed) in a record its job completed",
                     running ? std::to_string(running) + " run(s) still 'running' (a job killed and not run again)"
                             : "no runs");
  return runs;
}

// Merged before? One rule for every run, whatever it ended as: the same stage and case, writing the same
// path, from the same input, started at the same moment (to the millisecond; one writer per output means
// no two runs of a path start together). Never by what it wrote alone: two runs that wrote equal bytes
// (two beds' fits, the same outlines) are two runs, as they are in an index the stages write directly.
bool merged_before(const Connection& into, const RecordRun& r, std::optional<std::int64_t> case_id) {
  Stmt q(into,
         "SELECT run_id FROM runs WHERE stage = ?1 AND case_id IS ?2 AND output_path IS ?3 AND input_digest IS ?4"
         " AND started_at = ?5 AND status NOT IN ('running', 'abandoned')",
         "runs");
  q.bind(1, r.stage).bind(2, case_id).bind(3, r.output_path).bind(4, r.input_digest).bind(5, r.started_at);
  return q.step();
}

// One run copied from its record: the run row under its new case and parent, then its parameters,
// metrics, capacities, ledger and study tag. Returns its new id.
std::int64_t copy_run(const Connection& from, const std::string& path, const RecordRun& r, const Connection& into,
                      std::optional<std::int64_t> case_id, std::optional<std::int64_t> parent) {
  Stmt src(from,
           "SELECT stage, input_digest, output_digest, output_path, status, started_at, ended_at, wall_time_s, steps,"
           " threads, program_version, git_revision, seed, scene_digest, message, output_file FROM runs"
           " WHERE run_id = ?1",
           "runs");
  src.bind(1, r.run_id);
  if (!src.step()) throw InputError(path, "runs", "run " + std::to_string(r.run_id) + " while the merge reads it");
  Stmt ins(into,
           "INSERT INTO runs (case_id, parent_run_id, stage, input_digest, output_digest, output_path, status,"
           " started_at, ended_at, wall_time_s, steps, threads, program_version, git_revision, seed, scene_digest,"
           " message, output_file) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17,"
           " ?18)",
           "runs");
  ins.bind(1, case_id).bind(2, parent);
  for (int c = 0; c < 16; ++c) ins.bind_value(c + 3, sqlite3_column_value(src.get(), c));
  // A run its record shows superseded comes in ok: which run of a file stays ok is settled over the
  // whole index once every record is in (settle_output_file), by the rule a stage's finish applies.
  if (r.status == "superseded") ins.bind(7, std::string("ok"));
  ins.run();
  const std::int64_t id = sqlite3_last_insert_rowid(into.db);
  copy_rows(from, r.run_id, "SELECT name, value, unit FROM parameters WHERE run_id = ?1 ORDER BY rowid", into, id,
            "INSERT INTO parameters (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "parameters");
  copy_rows(from, r.run_id, "SELECT name, value, unit FROM metrics WHERE run_id = ?1 ORDER BY rowid", into, id,
            "INSERT INTO metrics (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "metrics");
  copy_rows(from, r.run_id,
            "SELECT pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe FROM capacities"
            " WHERE run_id = ?1 ORDER BY rowid",
            into, id,
            "INSERT INTO capacities (run_id, pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct,"
            " R_fe) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            "capacities");
  copy_rows(from, r.run_id,
            "SELECT stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel"
            " FROM ledger WHERE run_id = ?1 ORDER BY rowid",
            into, id,
            "INSERT INTO ledger (run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary,"
            " err_abs, err_rel) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
            "ledger");
  copy_rows(from, r.run_id, "SELECT study, variant, value, reference FROM study_runs WHERE run_id = ?1", into, id,
            "INSERT INTO study_runs (run_id, study, variant, value, reference) VALUES (?1, ?2, ?3, ?4, ?5)",
            "study_runs");
  return id;
}

}  // namespace

Index::MergeSummary Index::merge_records(const std::vector<std::string>& records) {
  MergeSummary sum;
  // Every record is opened and checked before the first write, so a refused one leaves the index as it
  // was (and a record is never changed: it is opened read-only).
  std::vector<std::unique_ptr<Index>> opened;
  std::vector<RecordRun> runs;
  for (std::size_t k = 0; k < records.size(); ++k) {
    const std::string& path = records[k];
    // A non-empty journal beside a record is a transaction its job did not finish (killed while it
    // wrote). Reading would have to roll it back, which is the next attempt's business, not a merge's.
    const std::string journal = path + "-journal";
    std::error_code ec;
    if (std::filesystem::is_regular_file(journal, ec) && std::filesystem::file_size(journal, ec) > 0)
      throw InputError(path, "journal", "a record whose job finished writing it",
                       "an unfinished transaction in " + journal + " (its job was killed while writing: run it again)");
    auto rec = std::make_unique<Index>(path, Mode::read_only, impl_->busy_timeout_s);
    int running = 0;
    for (RecordRun& r : read_record(*rec->impl_, path, k, running)) runs.push_back(std::move(r));
    sum.attempts_left_out += running;
    opened.push_back(std::move(rec));
  }
  sum.records = static_cast<int>(records.size());

  Transaction tx(*this);
  std::set<std::string> files;  // the output files of the runs copied that wrote one
  for (const RecordRun& r : parents_first(std::move(runs), records)) {
    std::optional<std::int64_t> case_id;
    if (r.case_record) case_id = impl_->case_id_of(*r.case_record);
    if (merged_before(*impl_, r, case_id)) {
      ++sum.runs_present;
      continue;
    }
    const std::optional<std::int64_t> parent =
        r.input_digest.empty() ? std::nullopt : find_run_by_output(r.input_digest);
    copy_run(*opened[r.record]->impl_, records[r.record], r, *impl_, case_id, parent);
    if (r.status != "failed" && !r.output_file.empty()) files.insert(r.output_file);
    ++sum.runs_added;
  }
  for (const std::string& f : files) impl_->settle_output_file(f);
  tx.commit();
  return sum;
}

}  // namespace pilebed
