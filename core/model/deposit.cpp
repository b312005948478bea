// deposit_bed (deposit.hpp): the chamber or the resumed state, the lifts one after the other, the trim and
// the final settle, the scene's table put back, the report. The steps it calls live beside it
// (deposit_steps.hpp lists them).
#include "core/model/deposit.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed {
namespace deposition {
namespace {

constexpr int kStateFormat = 1;

// A deposition in progress: the world and the counts from which a resumed run continues.
struct Progress {
  World w;
  std::int64_t n_boundary = 0, created = 0;
  int lifts_done = 0;
  std::vector<LiftReport> lifts;

  // The state handed to DepositHooks::lift_done (and read back by resume_progress).
  nlohmann::json state_json() const {
    nlohmann::json l = nlohmann::json::array();
    for (const LiftReport& r : lifts) l.push_back(to_json(r));
    return nlohmann::json{{"format", kStateFormat}, {"lifts_done", lifts_done}, {"particles_created", created},
                          {"boundary_bodies", n_boundary}, {"lifts", l}};
  }
};

using Log = std::function<void(const std::string&)>;

// The world and counts of a resumed run, checked against the state and the scene's step.
Progress resume_progress(const Setup& s, const DepositResume& resume, const Log& log) {
  const DepositSpec& dp = s.scene->deposit;
  const nlohmann::json& st = resume.state;
  if (!st.is_object() || st.value("format", 0) != kStateFormat || !st.contains("lifts_done") ||
      !st.contains("particles_created") || !st.contains("boundary_bodies") || !st.contains("lifts"))
    throw InputError("deposition state", "meta", "a deposition state of format " + std::to_string(kStateFormat), st.dump());
  Progress p;
  p.w = resume.world;
  p.lifts_done = st["lifts_done"].get<int>();
  p.created = st["particles_created"].get<std::int64_t>();
  p.n_boundary = st["boundary_bodies"].get<std::int64_t>();
  for (const nlohmann::json& l : st["lifts"]) p.lifts.push_back(lift_report_from_json(l));
  if (static_cast<std::int64_t>(p.w.n_bodies()) != p.n_boundary + p.created || p.lifts_done != static_cast<int>(p.lifts.size()))
    throw InputError("deposition state", "meta", std::to_string(p.n_boundary + p.created) + " bodies after " +
                     std::to_string(p.lifts_done) + " lifts", std::to_string(p.w.n_bodies()) + " bodies");
  if (p.w.params.dt != dp.dt) throw InputError("deposition state", "dt", "deposit.dt = " + fmt(dp.dt, 17), fmt(p.w.params.dt, 17));
  p.w.set_materials(s.table.size(), s.settle);
  log("resuming after lift " + std::to_string(p.lifts_done) + " at step " + std::to_string(p.w.step) + " (" +
      std::to_string(p.created) + " particles)");
  return p;
}

// A fresh start: the empty chamber with the settling table, its ledger referenced now.
Progress start_progress(const Setup& s, const Log& log) {
  const Scene& scene = *s.scene;
  const DepositSpec& dp = scene.deposit;
  Progress p;
  World& w = p.w;
  w.params.dt = dp.dt;
  w.params.gx = 0;
  w.params.gy = -scene.gravity;
  w.params.skin = scene.skin;
  apply_numerics(w.params, scene);
  w.set_materials(s.table.size(), s.settle);
  p.n_boundary = build_chamber(w, s);
  prepare(w);
  reset_ledger(w);
  log("chamber: " + fmt(s.W) + " m wide, walls to y = " + fmt(s.wall_top) + " m, " + std::to_string(p.n_boundary) +
      " boundary circles of r = " + fmt(s.rb) + " m; base y = " + fmt(s.base) + " m, interface y = " +
      fmt(s.y_interface) + " m, surface y = " + fmt(s.y_surface) + " m; " + std::to_string(s.lifts.size()) +
      " lifts planned; " + std::to_string(s.tmpl.size()) + " templates, sizes " + fmt(s.smin) + "-" + fmt(s.smax) +
      " m (" + scene.particles.mass_convention + " mass)");
  log("settling: contact damping ratio " + fmt(dp.settle_damping_ratio) + " (c = 2h sqrt(k m), m = " +
      fmt(s.m_rep[s.m_bearing]) + " / " + fmt(s.m_rep[s.m_surface]) + " kg bearing / surface); dt " + fmt(dp.dt) +
      " s, critical " + fmt(s.dt_crit) + " s; settled when unbalanced < " + fmt(dp.max_unbalanced) +
      " and mean speed < " + fmt(dp.max_mean_speed) + " m/s (whole bed and current lift), checked every " +
      std::to_string(s.chunk) + " steps");
  return p;
}

// The next lift's layer and target: the planned lifts, then up to two more if the bed still falls short
// of the overfilled surface (a poor porosity estimate on a thin layer); whether one is needed is a
// function of the state, so a resumed run decides the same. False when there is none.
bool next_lift(const Progress& p, const Setup& s, int& layer, double& target) {
  const int planned = static_cast<int>(s.lifts.size());
  layer = 0;
  target = s.lifts.back().target;
  if (p.lifts_done < planned) {
    layer = s.lifts[p.lifts_done].layer;
    target = s.lifts[p.lifts_done].target;
    return true;
  }
  const BedState b = bed_state(p.w, s);
  if (p.lifts_done >= planned + 2 || b.top_mean >= s.y_surface + 0.5 * s.overfill) return false;
  layer = s.lifts.back().layer;
  return true;
}

// One lift: sized from the bed's measured fill to reach `target`, placed above the bed, settled.
LiftReport run_lift(Progress& p, const Setup& s, std::uint64_t seed, int layer, double target, const DepositHooks& hooks,
                    const Log& log) {
  World& w = p.w;
  const int planned = static_cast<int>(s.lifts.size());
  const BedState b = bed_state(w, s);
  // Fill fraction: measured on the bed so far (its rough top included, as the target is), or a first
  // guess of 0.82, dense random packing of two-disc clumps in 2D.
  double fill = 0.82;
  if (b.particles > 0 && b.top_mean > s.base + s.smax) fill = std::clamp(b.area / (s.W * (b.top_mean - s.base)), 0.5, 0.95);
  const std::int64_t count = std::max<std::int64_t>(0, std::llround(fill * s.W * (target - b.top_mean) / s.mean_area));
  LiftReport lr;
  lr.index = p.lifts_done + 1;
  lr.layer = layer_name(layer);
  lr.particles = count;
  lr.target_top_y_m = target;
  const std::string label = "lift " + std::to_string(lr.index) + "/" + std::to_string(planned) + " (" + lr.layer +
                            (p.lifts_done >= planned ? ", extra" : "") + ")";
  const auto t_wall = std::chrono::steady_clock::now();
  if (count > 0) {
    const Ledger before = evaluate_ledger(w);
    const double y0 = b.top_max + s.gap;
    lr.band_top_y_m = place_lift(w, s, seed, p.created, count, layer, y0);
    rebase_ledger(w, before);
    lr.min_time_s = std::sqrt(2 * (lr.band_top_y_m - b.top_max) / s.scene->gravity);
    lr.kinetic_damping_from_s = lr.min_time_s;
    log(label + ": " + std::to_string(count) + " particles in y = " + fmt(y0) + ".." + fmt(lr.band_top_y_m) +
        " m, target top " + fmt(target) + " m (fill " + fmt(fill, 3) + "), fall " + fmt(lr.min_time_s, 3) + " s");
    const std::int64_t first_id = static_cast<std::int64_t>(w.n_bodies()) - count;
    p.created += count;
    settle(w, s, first_id, lr, label, hooks.log);
  } else {
    lr.band_top_y_m = b.top_max;
    log(label + ": bed already at " + fmt(b.top_mean) + " m >= target " + fmt(target) + " m, nothing to add");
  }
  lr.top_mean_y_m = bed_state(w, s).top_mean;
  const double ws = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_wall).count();
  log(label + ": settled in " + fmt(lr.time_s, 4) + " s (" + std::to_string(lr.steps) + " steps, " + fmt(ws, 3) +
      " s wall), top " + fmt(lr.top_mean_y_m) + " m; " + measure_line(lr.settled) + "; kinetic damping " +
      std::to_string(lr.kinetic_damping_events) + "x, " + fmt(lr.kinetic_damping_J, 3) + " J");
  return lr;
}

// Trim: every particle whose centroid lies above the nominal surface is removed; returns how many.
std::int64_t trim(World& w, const Setup& s) {
  std::vector<char> drop(w.n_bodies(), 0);
  std::int64_t trimmed = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] == BodyKind::Dynamic && w.by[b] > s.y_surface) {
      drop[id] = 1;
      ++trimmed;
    }
  }
  const Ledger before = evaluate_ledger(w);
  w = without_bodies(w, drop);
  rebase_ledger(w, before);
  return trimmed;
}

// The final settle after the trim, for at least deposit.final_settle_time.
LiftReport final_settle(World& w, const Setup& s, int index, std::int64_t trimmed, const DepositHooks& hooks,
                        const Log& log) {
  const DepositSpec& dp = s.scene->deposit;
  LiftReport fin;
  fin.index = index;
  fin.layer = "final";
  fin.particles = trimmed;
  fin.target_top_y_m = s.y_surface;
  fin.min_time_s = dp.final_settle_time;
  fin.kinetic_damping_from_s = 0;  // nothing falls: the trim only unloads the bed
  log("trim: " + std::to_string(trimmed) + " particles above y = " + fmt(s.y_surface) + " m removed; final settle (at least " +
      fmt(dp.final_settle_time) + " s)");
  const auto t_wall = std::chrono::steady_clock::now();
  settle(w, s, static_cast<std::int64_t>(w.n_bodies()), fin, "final settle", hooks.log);
  fin.top_mean_y_m = bed_state(w, s).top_mean;
  log("final settle: " + fmt(fin.time_s, 4) + " s (" + std::to_string(fin.steps) + " steps, " +
      fmt(std::chrono::duration<double>(std::chrono::steady_clock::now() - t_wall).count(), 3) + " s wall); " +
      measure_line(fin.settled) + "; kinetic damping " + std::to_string(fin.kinetic_damping_events) + "x, " +
      fmt(fin.kinetic_damping_J, 3) + " J");
  return fin;
}

// The bed's report: measure_bed, then the plan, the criterion and the lifts.
void fill_report(BedReport& r, const World& w, const Setup& s, std::size_t n_templates, std::int64_t trimmed,
                 const std::vector<LiftReport>& lifts, const LiftReport& fin) {
  const DepositSpec& dp = s.scene->deposit;
  r = BedReport{};
  measure_bed(w, *s.scene, s.table, r);
  r.templates = static_cast<std::int64_t>(n_templates);
  r.trimmed = trimmed;
  r.max_unbalanced = dp.max_unbalanced;
  r.max_mean_speed_m_s = dp.max_mean_speed;
  r.final_measure = fin.settled;
  r.settle_damping_ratio = dp.settle_damping_ratio;
  r.representative_mass_bearing_kg = s.m_rep[s.m_bearing];
  r.representative_mass_surface_kg = s.m_rep[s.m_surface];
  r.lifts = lifts;
  r.lifts.push_back(fin);
  r.steps = w.step;
  r.time_s = w.time;
  r.dt_s = w.params.dt;
  r.dt_crit_s = critical_dt(w).dt_crit;
}

}  // namespace
}  // namespace deposition

World deposit_bed(const Scene& scene, const std::vector<TwoDiscTemplate>& templates, std::uint64_t seed,
                  BedReport* report, const std::function<void(const std::string&)>& log) {
  DepositHooks h;
  h.log = log;
  return deposit_bed(scene, templates, seed, report, h, nullptr);
}

World deposit_bed(const Scene& scene, const std::vector<TwoDiscTemplate>& templates, std::uint64_t seed,
                  BedReport* report, const DepositHooks& hooks, const DepositResume* resume) {
  using namespace deposition;
  const Setup s = make_setup(scene, templates);
  auto log = [&](const std::string& line) {
    if (hooks.log) hooks.log(line);
  };
  Progress p = resume ? resume_progress(s, *resume, log) : start_progress(s, log);

  int layer = 0;
  double target = 0;
  while (next_lift(p, s, layer, target)) {
    p.lifts.push_back(run_lift(p, s, seed, layer, target, hooks, log));
    ++p.lifts_done;
    if (hooks.lift_done) hooks.lift_done(p.w, p.state_json());
  }

  const std::int64_t trimmed = trim(p.w, s);
  const LiftReport fin = final_settle(p.w, s, p.lifts_done + 1, trimmed, hooks, log);

  // The bed file carries the scene's parameters: restore the table and evaluate the forces with it.
  World& w = p.w;
  w.set_materials(s.table.size(), s.table.pair_array());
  w.forces_valid = false;
  prepare(w);
  evaluate_ledger(w);

  if (report) fill_report(*report, w, s, templates.size(), trimmed, p.lifts, fin);
  return std::move(p.w);
}

}  // namespace pilebed
