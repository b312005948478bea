#include "core/phases/run_loop.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <vector>
#include <chrono>
#include <filesystem>
#include <memory>

#include "core/engine/engine.hpp"
#include "core/base/core_share.hpp"
#include "core/base/error.hpp"
#include "core/io/h5.hpp"
#include "core/base/format.hpp"
#include "core/base/progress.hpp"

namespace pilebed {
namespace {

constexpr const char* kLoopKey = "run_loop";
constexpr std::int64_t kChunk = 64;  // steps between looks at the clock when no hook runs every step

// Steps from `step` to the next multiple of `every` counted from `start` (every > 0, step >= start): 1 .. every.
std::int64_t steps_to_next(std::int64_t step, std::int64_t start, std::int64_t every) {
  return every - (step - start) % every;
}

bool file_exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}

std::int64_t meta_int(const nlohmann::json& j, const char* key, const std::string& where) {
  if (!j.contains(key) || !j[key].is_number_integer())
    throw Error(where + ": stage state meta/run_loop/" + key + ": expected an integer");
  return j[key].get<std::int64_t>();
}

// Refuses a rolling file that is not this run's, naming what differs.
void check_same_run(const std::string& path, const Checkpoint& c, const Provenance& prov, const World& fresh,
                    const RunOptions& opt) {
  const std::string fix = "; delete it or run without --resume";
  const Provenance& p = c.provenance;
  if (p.scene_digest != prov.scene_digest)
    throw InputError(path, "/@scene_digest", "the scene of this run (" + prov.scene_digest + ")", p.scene_digest + fix);
  if (p.parent_digest != prov.parent_digest)
    throw InputError(path, "/@parent_digest", "the input of this run (" + prov.parent_digest + ")",
                     p.parent_digest + fix);
  if (p.seed != prov.seed)
    throw InputError(path, "/@seed", "seed " + std::to_string(prov.seed), std::to_string(p.seed) + fix);
  const nlohmann::json& m = c.state.meta;
  if (!m.is_object() || !m.contains(kLoopKey) || !m[kLoopKey].is_object())
    throw InputError(path, "/pilebed/stage/meta", "the run_loop record of a rolling checkpoint", "none" + fix);
  const nlohmann::json& loop = m[kLoopKey];
  const std::int64_t start = meta_int(loop, "start_step", path), total = meta_int(loop, "total_steps", path);
  if (start != fresh.step || total != opt.total_steps)
    throw InputError(path, "/pilebed/stage/meta", "a run of " + std::to_string(opt.total_steps) +
                     " steps from step " + std::to_string(fresh.step),
                     "one of " + std::to_string(total) + " steps from step " + std::to_string(start) + fix);
}

// The run's first and target steps, from the loop record of the stage state (written at the start of a
// run, so that a resumed run knows where its run began and must end).
struct LoopRange {
  std::int64_t start = 0, target = 0;
};

LoopRange loop_range(const World& w, const RunOptions& opt, StageState& state) {
  if (!state.meta.is_object()) state.meta = nlohmann::json::object();
  if (!state.meta.contains(kLoopKey))
    state.meta[kLoopKey] = {{"start_step", w.step}, {"total_steps", opt.total_steps},
                            {"target_step", w.step + opt.total_steps}};
  const nlohmann::json& loop = state.meta[kLoopKey];
  const std::string where = opt.checkpoint_path.empty() ? std::string("run") : opt.checkpoint_path;
  if (meta_int(loop, "total_steps", where) != opt.total_steps)
    throw Error(where + ": the stage state belongs to a run of " + std::to_string(meta_int(loop, "total_steps", where)) +
                " steps, not " + std::to_string(opt.total_steps));
  return {meta_int(loop, "start_step", where), meta_int(loop, "target_step", where)};
}

// One row of the ledger series: the state terms against the stage's reference, the books, the error.
void record_ledger(World& w, StageState& state) {
  const Ledger& L = evaluate_ledger(w);
  auto& S = state.series;
  S["ledger_step"].push_back(static_cast<double>(w.step));
  S["ledger_time"].push_back(w.time);
  S["ledger_e_pot"].push_back(L.e_pot - L.e_pot0);
  S["ledger_e_kin"].push_back(L.e_kin - L.e_kin0);
  S["ledger_e_strain"].push_back(L.e_strain - L.e_strain0);
  S["ledger_d_visc"].push_back(L.d_visc);
  S["ledger_d_fric"].push_back(L.d_fric);
  S["ledger_w_bnd"].push_back(L.w_bnd);
  S["ledger_err_abs"].push_back(L.err_abs);
  S["ledger_err_rel"].push_back(L.err_rel);
}

double seconds_since(std::chrono::steady_clock::time_point a) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
}

// One stretch of steps: a single step and the hook where the hook runs after every step, else a chunk the
// engine may fuse (same bits, one pass fewer) that ends on the next checkpoint, ledger and hook steps, short
// enough for the wall clock and the progress line to be looked at often; then the hook if this is one of its
// steps (its time, and on_forces', booked as measurement).
void step_stretch(World& w, const RunOptions& opt, StageState& state, const LoopRange& r, std::int64_t ledger_every,
                  PhaseTimes& times) {
  std::function<void(const World&)> observe;
  if (opt.on_forces) observe = [&opt, &state](const World& ww) { opt.on_forces(ww, state); };
  std::int64_t n = 1;
  const bool every_step = opt.after_step && opt.after_step_every <= 0;
  if (!every_step) {
    n = std::min<std::int64_t>(r.target - w.step, kChunk);
    if (opt.checkpoint_every_steps > 0) n = std::min(n, opt.checkpoint_every_steps - w.step % opt.checkpoint_every_steps);
    n = std::min(n, steps_to_next(w.step, r.start, ledger_every));
    if (opt.after_step && w.step >= opt.after_step_start)
      n = std::min(n, steps_to_next(w.step, opt.after_step_start, opt.after_step_every));
  }
  if (every_step) step_once(w, observe);
  else advance(w, n, {}, observe);
  if (!opt.after_step) return;
  if (every_step || w.step == r.target ||
      (w.step > opt.after_step_start && (w.step - opt.after_step_start) % opt.after_step_every == 0)) {
    const auto tm = std::chrono::steady_clock::now();
    opt.after_step(w, state);
    times.measure += seconds_since(tm);
  }
}

}  // namespace

// The engine's phases over this run: its clocks now less their values at the start.
void engine_times(const StepTimes& now, const StepTimes& start, PhaseTimes& t) {
  t.neighbour = now.neighbour - start.neighbour;
  t.forces = now.forces - start.forces;
  t.integrate = now.integrate - start.integrate;
  t.guards = now.guards - start.guards;
  t.measure += now.observe - start.observe;
  t.rebuilds = now.rebuilds - start.rebuilds;
  t.steps = now.steps - start.steps;
  t.candidate_steps = now.candidate_steps - start.candidate_steps;
}

std::string rolling_path_for(const std::string& output_path) {
  std::filesystem::path p(output_path);
  const std::string stem = p.stem().string();
  return (p.parent_path() / (stem + ".partial.h5")).string();
}

RunResult run_steps(World& w, const RunOptions& opt, StageState& state, const Provenance& prov) {
  using Clock = std::chrono::steady_clock;
  if (opt.total_steps < 0) throw Error("run: total_steps must be >= 0, got " + std::to_string(opt.total_steps));
  const bool rolling = !opt.checkpoint_path.empty() &&
                       (opt.checkpoint_every_steps > 0 || opt.checkpoint_every_seconds > 0);
  if (rolling) h5::check_output_path(opt.checkpoint_path);
  const LoopRange range = loop_range(w, opt, state);
  const std::int64_t start = range.start, target = range.target;

  RunResult res;
  res.earlier_wall_s = state.meta[kLoopKey].value("wall_s", 0.0);
  res.start_step = start;
  res.resumed_at = w.step;
  prepare(w);

  std::unique_ptr<Progress> bar;
  if (!opt.progress)
    bar = std::make_unique<Progress>(opt.label.empty() ? prov.stage : opt.label, target - start, w.step - start);

  Provenance rp = prov;
  rp.partial = true;
  const std::int64_t ledger_every = opt.ledger_every > 0 ? opt.ledger_every : std::max<std::int64_t>(1, (target - start) / 400);
  if (w.step == start && !state.series.count("ledger_step")) record_ledger(w, state);
  const Clock::time_point t0 = Clock::now();
  const StepTimes engine0 = w.times;
  Clock::time_point last_ckpt = t0;
  while (w.step < target) {
    step_stretch(w, opt, state, range, ledger_every, res.times);
    core_share::poll();  // the cores of stages that ended meanwhile (--share-cores; no bit depends on it)
    if ((w.step - start) % ledger_every == 0 || w.step == target) {
      const Clock::time_point tl = Clock::now();
      record_ledger(w, state);
      res.times.ledger += seconds_since(tl);
    }
    bool wrote = false;
    if (rolling && w.step < target) {
      const bool by_steps = opt.checkpoint_every_steps > 0 && w.step % opt.checkpoint_every_steps == 0;
      const bool by_time = opt.checkpoint_every_seconds > 0 &&
                           std::chrono::duration<double>(Clock::now() - last_ckpt).count() >= opt.checkpoint_every_seconds;
      if (by_steps || by_time) {
        rp.created.clear();
        const Clock::time_point tc = Clock::now();
        // The cost so far travels with the checkpoint (the loop record, erased at the end: no output holds it).
        state.meta[kLoopKey]["wall_s"] = res.earlier_wall_s + std::chrono::duration<double>(tc - t0).count();
        write_checkpoint(opt.checkpoint_path, w, rp, state);
        last_ckpt = Clock::now();
        res.times.checkpoint += std::chrono::duration<double>(last_ckpt - tc).count();
        ++res.checkpoints;
        wrote = true;
      }
    }
    const RunProgress rpg{w.step - start, target - start, w.step, wrote};
    if (opt.progress) opt.progress(rpg);
    else bar->update(rpg.done);
  }
  if (bar) bar->finish();
  // The loop record has done its job; the next phase of a stage starts a record of its own.
  state.meta.erase(kLoopKey);
  res.end_step = w.step;
  res.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  engine_times(w.times, engine0, res.times);
  res.times.total = res.wall_s;
  return res;
}

std::string describe(const PhaseTimes& t) {
  std::vector<std::pair<double, const char*>> parts = {
      {t.forces, "forces"},       {t.integrate, "integrate"}, {t.neighbour, "neighbour list"}, {t.guards, "guards"},
      {t.measure, "measurements"}, {t.ledger, "ledger"},      {t.checkpoint, "checkpoints"}};
  double known = 0;
  for (const auto& p : parts) known += p.first;
  parts.push_back({std::max(0.0, t.total - known), "other"});
  std::stable_sort(parts.begin(), parts.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  std::string out;
  for (const auto& [sec, name] : parts) {
    if (!out.empty()) out += ", ";
    const double pct = t.total > 0 ? 100 * sec / t.total : 0;
    out += std::string(name) + " " + fmt("%.0f", pct) + "% (" + fmt("%.3g", sec) + " s)";
  }
  out += " of " + fmt("%.4g", t.total) + " s";
  if (t.steps > 0)
    out += "; contact list rebuilt " + fmt("%.0f", t.rebuilds) + " times in " + fmt("%.0f", t.steps) + " steps" +
           (t.rebuilds > 0 ? " (one per " + fmt("%.0f", t.steps / t.rebuilds) + ")" : std::string()) + ", " +
           fmt("%.0f", t.candidate_steps / t.steps) + " candidate contacts a step on average";
  return out;
}

RunResult resume_or_start(World& w, StageState& state, const Provenance& prov, const RunOptions& opt, bool resume) {
  const std::string& path = opt.checkpoint_path;
  if (resume && !path.empty() && file_exists(path)) {
    Checkpoint c = read_checkpoint(path, prov.stage, /*allow_partial=*/true);
    check_same_run(path, c, prov, w, opt);
    w = std::move(c.world);
    state = std::move(c.state);
    RunResult r = run_steps(w, opt, state, prov);
    r.resumed = true;
    return r;
  }
  if (state.meta.is_object()) state.meta.erase(kLoopKey);
  return run_steps(w, opt, state, prov);
}

void discard_rolling_checkpoint(const RunOptions& opt) {
  if (opt.checkpoint_path.empty()) return;
  ::unlink(opt.checkpoint_path.c_str());
  ::unlink(xdmf_path_for(opt.checkpoint_path).c_str());
}

std::vector<Metric> phase_metrics(const PhaseTimes& t) {
  return {{"time_forces_s", t.forces, "s"},         {"time_integrate_s", t.integrate, "s"},
          {"time_neighbour_s", t.neighbour, "s"},   {"time_guards_s", t.guards, "s"},
          {"time_measure_s", t.measure, "s"},       {"time_ledger_s", t.ledger, "s"},
          {"time_checkpoint_s", t.checkpoint, "s"}, {"time_loop_s", t.total, "s"},
          {"peak_rss_mib", peak_resident_mib(), "MiB"}};
}

}  // namespace pilebed
