#pragma once
// What every stage main shares (STYLE.md #10): the common options, the error
// policy (typed exceptions → one line on stderr → exit code), the run log, and
// the run's row in the SQLite index. A stage main parses its own options on top,
// builds its World from its input, runs, and hands its outputs here.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/base/output_lock.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/index.hpp"
#include "core/phases/piles.hpp"
#include "core/phases/run_loop.hpp"
#include "core/model/scene.hpp"

namespace pilebed {

struct StageOptions {
  std::string scene_path;               // --scene (JSON); empty: the study-scale defaults
  std::vector<std::string> overrides;   // --set section.key=value (repeatable)
  std::string in;                       // --in: the previous stage's checkpoint
  std::string out;                      // --out: this stage's checkpoint
  std::string index;                    // --index: SQLite index to record the run in (optional)
  std::string record;                   // --record: a per-job record instead (cluster runs; pilebed-merge)
  std::string case_name;                // --case: single_open, three_open, three_closed, ...
  std::string scale;                    // --scale label for the index (default: the scene's name)
  std::string log;                      // --log: run log (default: <out>.log)
  int threads = 0;                      // --threads (0: OpenMP's default); with --share-cores, the most this stage takes
  std::string share_cores;              // --share-cores: the pool folder of the stages sharing this machine's cores
  std::optional<std::uint64_t> seed;    // --seed (overrides the scene's)
  bool resume = false;                  // --resume from the rolling checkpoint
  bool wait = false;                    // --wait for another run of the same --out to end (else: refused)
  double checkpoint_seconds = 300;      // --checkpoint-every-s
  std::int64_t checkpoint_steps = 0;    // --checkpoint-every-steps
  StudyTag study;                       // --study, --variant, --study-value, --study-reference (empty: none)
};

// Adds the common options. needs_input: the stage reads --in.
void add_stage_options(CLI::App& app, StageOptions& opt, bool needs_input);

// The error policy of every main: runs `body`, maps InputError → 2,
// SimulationError → 3, other pilebed::Error → 4, anything else → 70, printing
// "pilebed-<stage>: <message>" once. A run that the error stopped gets that
// message in the index (runs.message), so a study's failed variant says why.
int run_stage_main(const std::string& stage, const std::function<int()>& body);

// Parses the command line: an exit code to return at once (help, version, a
// bad option), or -1 to go on.
int parse_stage_cli(CLI::App& app, int argc, char** argv);

// The input of a stage that works on installed piles: the checkpoint of
// `expected_stage` with the pile layout pilebed-install recorded in its meta.
// Read before the log and the index row open, so bad input leaves no trace.
struct PileInput {
  World world;
  StageState state;
  PileLayout layout;
};
PileInput read_pile_input(const std::string& path, const std::string& expected_stage);

// The run log: each line to stderr and to the log file, prefixed with the stage and the wall time since t0
// (seconds of the steady clock, now_seconds()); the file's lines begin with the UTC time.
class RunLog {
 public:
  RunLog(const std::string& path, std::string stage, double t0, bool append);
  ~RunLog();
  RunLog(const RunLog&) = delete;
  RunLog& operator=(const RunLog&) = delete;
  void operator()(const std::string& line);

 private:
  std::string stage_;
  double t0_;
  std::FILE* f_ = nullptr;
};
double now_seconds();

// The lock of one writer per output, taken for `stage` on `out` (OutputLock): refused at once naming the
// holder, or with `wait` after it lets go (the wait announced on stderr). Also removes what a run of this
// output killed between its renames left in `.<name>.finishing` (returns whether there was any), which no
// other run can be using once the lock is held.
std::unique_ptr<OutputLock> lock_output(const std::string& stage, const std::string& out, bool wait,
                                        bool* removed_finishing = nullptr);
// `out` absolute and normal, its folder's links resolved: RunRecord::output_file.
std::string output_file_of(const std::string& out);

// One run of a stage: scene, threads, log, provenance and the index row.
class StageRun {
 public:
  StageRun(std::string stage, const StageOptions& opt);
  ~StageRun();  // an unfinished run is marked failed in the index
  StageRun(const StageRun&) = delete;
  StageRun& operator=(const StageRun&) = delete;

  const Scene& scene() const { return scene_; }
  const StageOptions& options() const { return opt_; }
  std::uint64_t seed() const { return seed_; }
  // Provenance for this stage's outputs (parent digest = the input's).
  Provenance provenance() const;
  // Rolling-checkpoint options for a phase (several phases: distinct names).
  RunOptions run_options(std::int64_t total_steps, const std::string& phase = "") const;

  // A line to stderr and the run log, prefixed with the stage and the wall time.
  void log(const std::string& line);
  // After a stepping loop: logs where its time went (and the step it resumed at), and counts the wall time
  // of interrupted attempts before the resume into the run's wall time.
  void ran(const RunResult& rr);

  // Writes the final checkpoint (and its XDMF sidecar), records the run as ok
  // with its ledger, metrics and capacities. The rolling files are removed after.
  void finish(const World& w, const StageState& state, std::int64_t steps, const std::vector<Metric>& metrics = {},
              const std::vector<Capacity>& capacities = {}, const std::vector<std::string>& rolling = {});
  // Records a failure (called by the destructor when finish() was not reached).
  void fail(const std::string& message);

 private:
  std::string stage_;
  StageOptions opt_;
  Scene scene_;
  std::uint64_t seed_ = 1;
  std::string input_digest_;
  std::unique_ptr<OutputLock> lock_;  // before index_ and log_: let go after both are closed
  std::unique_ptr<Index> index_;
  std::int64_t run_id_ = 0;
  bool done_ = false;
  double t0_ = 0;
  double earlier_wall_ = 0;  // wall seconds of interrupted attempts this run resumed from
  std::unique_ptr<RunLog> log_;
};

}  // namespace pilebed
