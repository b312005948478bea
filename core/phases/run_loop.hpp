#pragma once
// The stepping loop of a stage, with rolling checkpoints and resume (SPEC §5, §7):
//
//   World w = <built from the stage's input>;            // also when resuming: validates the input
//   StageState st;
//   RunOptions opt{.total_steps = n, .checkpoint_every_seconds = 300,
//                  .checkpoint_path = rolling_path_for(out)};
//   resume_or_start(w, st, prov, opt, cli.resume);       // loads the rolling file if asked and valid
//   evaluate_ledger(w);
//   write_checkpoint(out, w, prov, st);                   // the stage's output
//   discard_rolling_checkpoint(opt);                      // only after the output is in place
//
// A resumed run ends in exactly the state an uninterrupted one reaches, bit for bit: a checkpoint
// holds the whole World and StageState, and writing one changes neither. That is also why a
// checkpoint may be triggered by the wall clock without making results depend on timing. For the
// same reason an after_step hook must keep everything it needs in the World or the StageState,
// never in variables of its own.
//
// One rolling file belongs to one run_steps call: a stage with two phases uses two paths.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/io/index.hpp"

#include "core/io/checkpoint.hpp"
#include "core/engine/world.hpp"

namespace pilebed {

struct RunProgress {
  std::int64_t done = 0;   // steps of this run done, those before a resume included
  std::int64_t total = 0;  // steps of this run
  std::int64_t step = 0;   // the world's step counter
  bool checkpoint_written = false;  // a rolling checkpoint was written after this step
};

struct RunOptions {
  std::int64_t total_steps = 0;
  // Rolling checkpoints: at world steps that are multiples of this (0: never), so that a resumed
  // run writes them where the original did ...
  std::int64_t checkpoint_every_steps = 0;
  // ... and/or whenever this much wall time has passed since the last one (0: never).
  double checkpoint_every_seconds = 0;
  std::string checkpoint_path;  // the rolling file; empty: no rolling checkpoints
  // The energy ledger is appended to the stage's series (ledger_step, ledger_time, ledger_e_pot, ...;
  // study Fig. 6) every this many steps of the run and at its end; 0: about 400 rows a run.
  std::int64_t ledger_every = 0;
  std::string label;            // for progress lines; empty: the stage name
  // Runs at the step boundary; may change the World (a loading ramp, say) and record into the state. With
  // after_step_every = 0 after every step; with k > 0 after the steps k, 2k, ... from the world step
  // after_step_start and after the last step of the run, and the steps between are advanced with their
  // passes fused (the same bits: a hook that acts only on those steps may say so and gain the fusing).
  std::function<void(World&, StageState&)> after_step;
  std::int64_t after_step_every = 0;
  std::int64_t after_step_start = 0;
  // Runs in every step once its forces are known (engine.hpp, advance's on_forces: positions, contacts and
  // forces of the step's end, the passes still fused); for sums over every step (the driving record).
  std::function<void(const World&, StageState&)> on_forces;
  // Called after every stretch of steps (one step where after_step runs after every step, else at most 64);
  // empty: a Progress bar or log lines on stderr.
  std::function<void(const RunProgress&)> progress;
};

// Wall time of a run by phase, seconds spent by this process: the engine's step phases (StepTimes)
// and the run loop's own work around them.
struct PhaseTimes {
  double neighbour = 0, forces = 0, integrate = 0, guards = 0;  // the engine's (StepTimes)
  double measure = 0;     // the stage's hooks (pile forces, records): after_step and on_forces
  double ledger = 0;      // energy ledger rows of the stage's series
  double checkpoint = 0;  // rolling checkpoints
  double total = 0;       // the whole loop; what the parts leave is progress lines and bookkeeping
  double rebuilds = 0, steps = 0, candidate_steps = 0;  // the engine's counts over the loop (StepTimes)
};
// "forces 45% (12.3 s), integrate 30%, ..., other 1%" in decreasing order, then the total, then the contact
// list's rebuilds and mean candidate count (what the Verlet skin trades).
std::string describe(const PhaseTimes& t);
// The engine's phases and counts over a run: its StepTimes now less their values at the start (a
// default-constructed start: since the world was made).
void engine_times(const StepTimes& now, const StepTimes& start, PhaseTimes& t);
// The same as index metrics (time_<phase>_s), with the process's peak resident memory (peak_rss_mib).
std::vector<Metric> phase_metrics(const PhaseTimes& t);

struct RunResult {
  PhaseTimes times;
  bool resumed = false;
  std::int64_t start_step = 0;    // world step at which the run began (before any interruption)
  std::int64_t resumed_at = 0;    // world step at which this process began stepping
  std::int64_t end_step = 0;
  std::int64_t checkpoints = 0;   // rolling checkpoints written by this process
  double wall_s = 0;              // this process's
  // Wall time the interrupted attempts had spent up to the rolling checkpoint this run resumed from (the
  // loop record carries it; the work lost after that checkpoint is done again and counted once). 0 unless
  // resumed: wall_s + earlier_wall_s is the run's cost.
  double earlier_wall_s = 0;
};

// "<dir>/<stem>.partial.h5" for an output "<dir>/<stem>.h5".
std::string rolling_path_for(const std::string& output_path);

// Advances the world to the end of the run recorded in state.meta["run_loop"] (set here on the
// first call: start = the world's step, target = start + total_steps), writing rolling checkpoints
// as asked (partial = true in their provenance). The rolling path is checked before any step.
RunResult run_steps(World& world, const RunOptions& options, StageState& state, const Provenance& provenance);

// With `resume` and an existing rolling file: reads it (InputError if it is unreadable or belongs
// to another run: other stage, scene, parent, seed, start step or length) and continues from it;
// otherwise starts from the given world and state. Then run_steps.
RunResult resume_or_start(World& world, StageState& state, const Provenance& provenance, const RunOptions& options,
                          bool resume);

// Removes the rolling file (and its XDMF sidecar, if any); no error if there is none.
void discard_rolling_checkpoint(const RunOptions& options);

}  // namespace pilebed
