#include "core/phases/pile_phases.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <optional>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/engine/engine.hpp"
#include "core/phases/stage_meta.hpp"

namespace pilebed {
namespace {
using nlohmann::json;
}  // namespace

// ---- stage phases ---------------------------------------------------------------------------------

namespace {

const char* const kForceNames[] = {"R_p", "R_p_left", "R_p_right", "R_p_inside", "R_fi", "W", "R_plug", "R_s",
                                   "R_s_direct", "R_fe", "R_fo", "R_t", "R_ps", "total", "R_p_cap", "ring", "core",
                                   "plug_length"};

std::string prefix(int pile) { return "p" + std::to_string(pile) + "_"; }

void push_forces(StageState& st, const PileForces& f) {
  const std::string p = prefix(f.pile);
  const double v[] = {f.r_p, f.r_p_left, f.r_p_right, f.r_p_inside, f.r_fi, f.w, f.r_plug, f.r_s,
                      f.r_s_direct, f.r_fe, f.r_fo, f.r_t, f.r_ps, f.total, f.r_p_cap, f.ring, f.core, f.plug_length};
  for (std::size_t i = 0; i < std::size(kForceNames); ++i) st.series[p + kForceNames[i]].push_back(v[i]);
}

// The world step of each record, to line the records up with the ledger rows the run loop writes
// (ledger_step, ledger_e_pot, ...; run_loop.hpp).
void push_step(const World& w, StageState& st) { st.series["step"].push_back(static_cast<double>(w.step)); }

const std::vector<double>& series(const StageState& st, const std::string& name) {
  auto it = st.series.find(name);
  if (it == st.series.end()) throw Error("stage state: no series '" + name + "'");
  return it->second;
}

json forces_json(const PileForces& f) {
  return json{{"pile", f.pile}, {"tip_y", f.tip_y}, {"R_p", f.r_p}, {"R_p_left", f.r_p_left},
              {"R_p_right", f.r_p_right}, {"R_p_inside", f.r_p_inside}, {"R_fi", f.r_fi}, {"W", f.w}, {"R_plug", f.r_plug}, {"R_s", f.r_s},
              {"R_s_direct", f.r_s_direct}, {"R_fe", f.r_fe}, {"R_fo", f.r_fo}, {"R_t", f.r_t}, {"R_ps", f.r_ps},
              {"total", f.total}, {"R_p_cap", f.r_p_cap}, {"ring", f.ring}, {"core", f.core},
              {"ring_share", f.ring_share()}, {"plug_length", f.plug_length}, {"n_inside", f.n_inside}};
}

std::int64_t steps_for(double distance, double per_step) {
  return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(distance / per_step - 1e-9)));
}

// The driving record's running sums: per pipe R_p, R_fi, R_fo summed over the steps since the last
// row, then the count of those steps (a series, so that a checkpoint carries it).
constexpr const char* kDriveAcc = "drive_acc";

void accumulate_drive(const World& w, const PileLayout& L, WallContactCache& cache, StageState& st) {
  const std::vector<WallForces> f = wall_forces(w, L, cache);
  std::vector<double>& acc = st.series[kDriveAcc];
  if (acc.size() != 3 * f.size() + 1) throw Error("install: the driving record's running sums have the wrong size");
  for (std::size_t i = 0; i < f.size(); ++i) {
    acc[3 * i] += f[i].r_p;
    acc[3 * i + 1] += f[i].r_fi;
    acc[3 * i + 2] += f[i].r_fo;
  }
  acc.back() += 1;
}

void record_install(const World& w, const PileLayout& L, double surface_y, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  const double tip = f[L.reported].tip_y;
  std::vector<double>& depth = st.series["depth"];
  depth.push_back(surface_y - tip);
  st.series["tip_y"].push_back(tip);
  for (const PileForces& x : f) push_forces(st, x);
  std::vector<double>& acc = st.series[kDriveAcc];
  if (acc.size() != 3 * f.size() + 1) acc.assign(3 * f.size() + 1, 0.0);
  const double n = acc.back();
  const std::size_t r = depth.size();
  for (std::size_t i = 0; i < f.size(); ++i) {
    const std::string p = prefix(f[i].pile);
    // Work done ÷ penetration over the row's interval: at constant speed the mean over its steps (the
    // first row has no interval: its own forces).
    const double rp = n > 0 ? acc[3 * i] / n : f[i].r_p, rfi = n > 0 ? acc[3 * i + 1] / n : f[i].r_fi,
                 rfo = n > 0 ? acc[3 * i + 2] / n : f[i].r_fo;
    st.series[p + "R_p_avg"].push_back(rp);
    st.series[p + "R_fi_avg"].push_back(rfi);
    st.series[p + "R_fo_avg"].push_back(rfo);
    st.series[p + "total_avg"].push_back((rp + rfi) + rfo);
    const std::vector<double>& pl = series(st, p + "plug_length");
    const double ifr = ifr_at(depth, pl, r - 1), plr = plr_at(depth, pl, r - 1);
    st.series[p + "ifr"].push_back(ifr);
    st.series[p + "plr"].push_back(plr);
    if (i == L.reported) {
      st.series["plug_length"].push_back(pl[r - 1]);
      st.series["ifr"].push_back(ifr);
      st.series["plr"].push_back(plr);
    }
  }
  std::fill(acc.begin(), acc.end(), 0.0);
  push_step(w, st);
}

void record_cure(const World& w, const PileLayout& L, std::int64_t start, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  st.series["time"].push_back(static_cast<double>(w.step - start) * w.params.dt);
  for (const PileForces& x : f) push_forces(st, x);
  push_step(w, st);
}

struct Window {
  double x0, x1, y0, y1;
};

// Touching contacts whose contact point lies in the window, as lines (study Fig. 9).
void write_snapshot(const World& w, const Window& win, StageState& st) {
  std::vector<double> x1, y1, x2, y2, fm, fn;
  for (const std::int32_t k : w.corder) {
    const std::size_t kk = static_cast<std::size_t>(k);
    const ContactForce& f = w.cforce[kk];
    if (f.fx == 0 && f.fy == 0) continue;
    const ContactGeometry g = contact_geometry(w, kk);
    if (!g.touching || g.px < win.x0 || g.px > win.x1 || g.py < win.y0 || g.py > win.y1) continue;
    const Contact& c = w.contacts[kk];
    const bool cc = kk < w.n_cc;
    x1.push_back(w.el[c.a].x);
    y1.push_back(w.el[c.a].y);
    x2.push_back(cc ? w.el[c.b].x : g.px);
    y2.push_back(cc ? w.el[c.b].y : g.py);
    fm.push_back(std::hypot(f.fx, f.fy));
    fn.push_back(-(f.fx * g.nx + f.fy * g.ny));
  }
  st.series["snap_x1"] = std::move(x1);
  st.series["snap_y1"] = std::move(y1);
  st.series["snap_x2"] = std::move(x2);
  st.series["snap_y2"] = std::move(y2);
  st.series["snap_f"] = std::move(fm);
  st.series["snap_fn"] = std::move(fn);
}

void record_load(const World& w, const PileLayout& L, double tip0, const Window& win, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  const double s = tip0 - f[L.reported].tip_y;
  std::vector<double>& sv = st.series["settlement"];
  sv.push_back(s);
  for (const PileForces& x : f) push_forces(st, x);
  push_step(w, st);
  json& mx = st.meta["load"]["max"];
  const double rt = f[L.reported].r_t;
  if (mx["record"].get<long long>() < 0 || rt > mx["R_t"].get<double>()) {
    mx = json{{"record", static_cast<long long>(sv.size() - 1)}, {"R_t", rt}, {"settlement", s}};
    write_snapshot(w, win, st);
  }
}

LoadPoint point_at(const StageState& st, const PileLayout& L, std::size_t i, std::size_t rec) {
  LoadPoint p;
  p.record = rec;
  p.settlement = series(st, "settlement")[rec];
  p.f = forces_at(st, L.pipes[i].pile, rec);
  return p;
}

}  // namespace

double quasi_static(const PileForces& f) {
  const double ref = f.r_s + f.r_p_inside;
  return (f.r_s_direct - ref) / (std::fabs(ref) > 0 ? std::fabs(ref) : 1.0);
}

PileForces forces_at(const StageState& st, int pile, std::size_t i) {
  const std::string p = prefix(pile);
  double v[std::size(kForceNames)];
  for (std::size_t q = 0; q < std::size(kForceNames); ++q) {
    const std::vector<double>& s = series(st, p + kForceNames[q]);
    if (i >= s.size()) throw Error("stage state: series '" + p + kForceNames[q] + "' has no record " + std::to_string(i));
    v[q] = s[i];
  }
  PileForces f;
  f.pile = pile;
  f.r_p = v[0]; f.r_p_left = v[1]; f.r_p_right = v[2]; f.r_p_inside = v[3]; f.r_fi = v[4]; f.w = v[5];
  f.r_plug = v[6]; f.r_s = v[7]; f.r_s_direct = v[8]; f.r_fe = v[9]; f.r_fo = v[10]; f.r_t = v[11]; f.r_ps = v[12];
  f.total = v[13]; f.r_p_cap = v[14]; f.ring = v[15]; f.core = v[16]; f.plug_length = v[17];
  return f;
}

void check_install(const PileLayout& L, const PileSpec& spec, double surface_y, const std::string& file) {
  const double D = L.diameter;
  const double target = surface_y - spec.install_depth;
  if (target < L.chamber.bottom + D)
    throw InputError(file, "pile.install_depth",
                     "a depth that leaves the tip at least one diameter above the chamber bottom (y = " +
                         num(L.chamber.bottom) + " m, surface at " + num(surface_y) + " m): at most " +
                         num(surface_y - L.chamber.bottom - D) + " m",
                     num(spec.install_depth));
  if (spec.length < spec.install_depth + D)
    throw InputError(file, "pile.length",
                     "at least pile.install_depth + pile.diameter = " + num(spec.install_depth + D) +
                         " m, so that the pipe top stays a diameter above the surface (the plug rises inside)",
                     num(spec.length));
}

ImpactOverlap impact_overlap(const World& w, int pile_mat, double v, double limit) {
  std::vector<double> ratio;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic || !(w.bm[b] > 0)) continue;
    double worst = 0;
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
      const double kn = w.pair(pile_mat, w.el[k].mat).kn;
      if (kn > 0) worst = std::max(worst, v * std::sqrt(w.bm[b] / kn) / w.el[k].r);
    }
    ratio.push_back(worst);
  }
  ImpactOverlap o;
  o.bodies = ratio.size();
  if (ratio.empty()) return o;
  const auto mid = ratio.begin() + static_cast<std::ptrdiff_t>(ratio.size() / 2);
  std::nth_element(ratio.begin(), mid, ratio.end());
  o.median = *mid;
  o.speed_at_limit = o.median > 0 ? v * limit / o.median : std::numeric_limits<double>::infinity();
  return o;
}

Phase begin_install(World& w, PileLayout& L, StageState& st, const PileSpec& spec, double surface_y,
                    const std::string& file) {
  check_install(L, spec, surface_y, file);
  const double target = surface_y - spec.install_depth;
  if (!L.pipes.empty() && L.pipes[0].body >= 0) throw Error("begin_install: the layout is already placed");
  w.params.dt = spec.dt;
  const double tip0 = clear_tip_level(w, L);
  const double dist = tip0 - target;
  if (!(dist > 0))
    throw InputError(file, "pile.install_depth",
                     "a tip target below the soil under the pile (the soil reaches " + num(tip0) +
                         " m; the target is " + num(target) + " m: is the bed's surface height right?)",
                     num(spec.install_depth));
  const ImpactOverlap io = impact_overlap(w, L.material, spec.install_speed, w.params.max_overlap_ratio);
  if (io.median > w.params.max_overlap_ratio)
    throw InputError(file, "pile.install_speed",
                     "a speed at which a grain struck by the tip overlaps it by at most numerics.max_overlap_ratio = " +
                         num(w.params.max_overlap_ratio) + " of its radius: v·√(m/k_n) / r, the head-on impact's, is " +
                         num(io.median) + " for the median of the bed's " + std::to_string(io.bodies) +
                         " grains (whatever dt), so at most " + num(io.speed_at_limit) +
                         " m/s; or raise numerics.max_overlap_ratio knowingly",
                     num(spec.install_speed));
  add_piles(w, L, tip0);
  // A whole number of steps at a speed at most the nominal one ends exactly at the target depth.
  const std::int64_t n = steps_for(dist, spec.install_speed * spec.dt);
  const double v = dist / (static_cast<double>(n) * spec.dt);
  set_pile_velocity(w, L, 0.0, -v);
  prepare(w);
  reset_ledger(w);
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / (v * spec.dt)));
  const std::int64_t start = w.step;
  json lj = layout_to_json(L);
  lj["surface_y"] = surface_y;
  lj["tip_y_placed"] = tip0;
  st.meta["piles"] = lj;
  InstallMeta im;
  im.speed = v;
  im.speed_nominal = spec.install_speed;
  im.dt = spec.dt;
  im.steps = n;
  im.start_step = start;
  im.record_every_steps = rec;
  im.surface_y = surface_y;
  im.tip_y_start = tip0;
  im.tip_y_target = target;
  im.distance = dist;
  st.meta["install"] = im;
  st.series.clear();
  record_install(w, L, surface_y, st);
  Phase ph;
  ph.steps = n;
  const PileLayout Lc = L;
  // The wall-contact cache is a function of the contact list alone (rebuilt with it), so a resumed
  // process that starts with an empty one books the same sums.
  auto cache = std::make_shared<WallContactCache>();
  ph.record_every = rec;
  ph.record_start = start;
  ph.on_forces = [Lc, cache](const World& ww, StageState& s) { accumulate_drive(ww, Lc, *cache, s); };
  ph.after_step = [Lc, surface_y, start, n, rec](World& ww, StageState& s) {
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_install(ww, Lc, surface_y, s);
  };
  return ph;
}

void attach(const Phase& ph, RunOptions& ro) {
  ro.after_step = ph.after_step;
  ro.after_step_every = ph.record_every;
  ro.after_step_start = ph.record_start;
  ro.on_forces = ph.on_forces;
}

std::vector<PileForces> end_install(World& w, const PileLayout& L, StageState& st) {
  std::vector<PileForces> f = measure_all(w, L);
  set_pile_velocity(w, L, 0.0, 0.0);
  st.meta["piles"]["tip_y_installed"] = f[L.reported].tip_y;
  json fin = json::array();
  for (const PileForces& x : f) fin.push_back(forces_json(x));
  st.meta["install"]["final"] = fin;
  // The plug: IFR over the last diameter of driving (the last rows' own IFR is one row's noise).
  const std::vector<double>& depth = series(st, "depth");
  std::vector<PlugRecord> plug;
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const std::vector<double>& pl = series(st, prefix(L.pipes[i].pile) + "plug_length");
    const std::size_t last = depth.size() - 1;
    const double ifr = ifr_over_last(depth, pl, L.diameter), plr = plr_at(depth, pl, last);
    plug.push_back({L.pipes[i].pile, to_string(L.pipes[i].role), pl[last], depth[last], ifr, plr, plug_mode(ifr)});
  }
  st.meta["install"]["plug"] = plug;
  return f;
}

namespace {
// The far field frozen for this stage (a body frozen by an earlier stage stays frozen: counted there).
void far_field(World& w, const PileLayout& L, StageState& st, const char* stage, double distance) {
  if (!(distance > 0)) return;
  const FarFieldResult r = freeze_far_field(w, L, distance);
  st.meta["far_field"][stage] = FarFieldMeta{distance, r.frozen, r.x0, r.x1, r.y0};
}

// This stage's far-field section, if it froze one.
std::optional<FarFieldMeta> far_field_of(const StageState& st, const std::string& stage) {
  if (!st.meta.contains("far_field") || !st.meta["far_field"].contains(stage)) return std::nullopt;
  return st.meta["far_field"][stage].get<FarFieldMeta>();
}
}  // namespace

int far_field_frozen(const StageState& st, const std::string& stage) {
  const auto f = far_field_of(st, stage);
  return f ? f->frozen : 0;
}

std::string far_field_note(const StageState& st, const std::string& stage) {
  const auto f = far_field_of(st, stage);
  if (!f) return "";
  return "far field: " + std::to_string(f->frozen) + " soil bodies farther than " + num(f->distance) +
         " m from the pile row frozen (numerics.freeze_far_field)";
}

Phase begin_cure(World& w, const PileLayout& L, StageState& st, const CureSpec& spec, double freeze_far_field) {
  w.params.dt = spec.dt;
  if (spec.plug == "frozen") {
    const FreezeResult fr = freeze_plug(w, L, spec.plug_height);
    st.meta["plug"] = PlugMeta{true, spec.plug_height, fr.total, fr.bodies};
  } else if (spec.plug == "open") {
    st.meta["plug"] = PlugMeta{};
  } else {
    throw InputError("scene", "cure.plug", "\"open\" or \"frozen\"", spec.plug);
  }
  far_field(w, L, st, "cure", freeze_far_field);
  set_pile_velocity(w, L, 0.0, 0.0);
  prepare(w);
  reset_ledger(w);
  const std::int64_t n = std::max<std::int64_t>(1, std::llround(spec.time / spec.dt));
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / spec.dt));
  const std::int64_t start = w.step;
  st.meta["cure"] = {{"time", static_cast<double>(n) * spec.dt}, {"dt", spec.dt}, {"steps", n},
                     {"start_step", start}, {"record_every_steps", rec}, {"plug", spec.plug}};
  st.series.clear();
  record_cure(w, L, start, st);
  Phase ph;
  ph.steps = n;
  ph.record_every = rec;
  ph.record_start = start;
  ph.after_step = [L, start, n, rec](World& ww, StageState& s) {
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_cure(ww, L, start, s);
  };
  return ph;
}

CureSummary end_cure(const World& w, const PileLayout& L, StageState& st) {
  CureSummary s;
  s.final = measure_all(w, L);
  s.frozen = st.meta.contains("plug") ? st.meta["plug"].get<PlugMeta>().total : 0;
  const std::vector<double>& t = series(st, "time");
  const std::vector<double>& rp = series(st, prefix(L.pipes[L.reported].pile) + "R_p");
  const std::size_t n = t.size();
  if (n >= 2) {
    const double T = t.back();
    std::size_t i0 = n - 1;
    while (i0 > 0 && t[i0 - 1] >= 0.9 * T) --i0;
    double lo = rp[i0], hi = rp[i0], sum = 0;
    for (std::size_t i = i0; i < n; ++i) { lo = std::min(lo, rp[i]); hi = std::max(hi, rp[i]); sum += rp[i]; }
    // Relative to the final force, but never to less than 1e-3 of the peak of the hold: a tip that has
    // let go of the soil (force ~0) converged, it did not change by "infinitely many percent".
    double peak = 0;
    for (double v : rp) peak = std::max(peak, std::fabs(v));
    const double ref = std::max(std::fabs(rp.back()), 1e-3 * peak);
    const double mean = std::max(std::fabs(sum / static_cast<double>(n - i0)), 1e-3 * peak);
    s.tip_rel_change = ref > 0 ? std::fabs(rp.back() - rp[i0]) / ref : 0.0;
    s.tip_rel_range = mean > 0 ? (hi - lo) / mean : 0.0;
  }
  s.quasi_static = quasi_static(s.final[L.reported]);
  if (n >= 1) {
    const int pile = L.pipes[L.reported].pile;
    std::size_t i0 = n - 1;
    while (i0 > 0 && t[i0 - 1] >= 0.9 * t.back()) --i0;
    PileForces mean;
    for (std::size_t i = i0; i < n; ++i) {
      const PileForces f = forces_at(st, pile, i);
      mean.r_s_direct += f.r_s_direct;
      mean.r_s += f.r_s;
      mean.r_p_inside += f.r_p_inside;
    }
    s.quasi_static_mean = quasi_static(mean);
  }
  json fin = json::array();
  for (const PileForces& x : s.final) fin.push_back(forces_json(x));
  st.meta["cure"]["summary"] = {{"final", fin}, {"frozen", s.frozen}, {"tip_rel_change_last10pct", s.tip_rel_change},
                                {"tip_rel_range_last10pct", s.tip_rel_range}, {"quasi_static", s.quasi_static},
                                {"quasi_static_mean_last10pct", s.quasi_static_mean}};
  return s;
}

Phase begin_load(World& w, const PileLayout& L, StageState& st, const LoadSpec& spec, double freeze_far_field) {
  w.params.dt = spec.dt;
  const std::int64_t n = steps_for(spec.settlement, spec.rate * spec.dt);
  const double v = spec.settlement / (static_cast<double>(n) * spec.dt);
  far_field(w, L, st, "load", freeze_far_field);
  set_pile_velocity(w, L, 0.0, -v);
  prepare(w);
  reset_ledger(w);
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / (v * spec.dt)));
  const std::int64_t start = w.step;
  const double tip0 = tip_level(w, L.pipes[L.reported]);
  // Snapshot window: the row and two diameters either side, three below the tip and two above
  // (study Fig. 9 shows the tip region).
  const double D = L.diameter;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const Pipe& p : L.pipes) {
    lo = std::min(lo, p.x - 0.5 * p.diameter);
    hi = std::max(hi, p.x + 0.5 * p.diameter);
  }
  const Window win{lo - 2 * D, hi + 2 * D, tip0 - 3 * D, tip0 + 2 * D};
  st.meta["load"] = {{"rate", v}, {"rate_nominal", spec.rate}, {"dt", spec.dt}, {"steps", n},
                     {"start_step", start}, {"record_every_steps", rec}, {"tip_y_start", tip0},
                     {"settlement", spec.settlement},
                     {"snapshot", {{"window", {win.x0, win.x1, win.y0, win.y1}}}},
                     {"max", {{"record", -1}, {"R_t", 0.0}, {"settlement", 0.0}}}};
  st.series.clear();
  std::vector<double> x0(w.n_bodies()), y0(w.n_bodies());
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    x0[id] = w.bx[w.body_slot[id]];
    y0[id] = w.by[w.body_slot[id]];
  }
  st.series["disp_x0"] = std::move(x0);
  st.series["disp_y0"] = std::move(y0);
  record_load(w, L, tip0, win, st);
  Phase ph;
  ph.steps = n;
  ph.record_every = rec;
  ph.record_start = start;
  ph.after_step = [L, tip0, win, start, n, rec](World& ww, StageState& s) {
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_load(ww, L, tip0, win, s);
  };
  return ph;
}

LoadSummary end_load(World& w, const PileLayout& L, StageState& st) {
  const std::vector<double>& x0 = series(st, "disp_x0");
  const std::vector<double>& y0 = series(st, "disp_y0");
  if (x0.size() != w.n_bodies()) throw Error("end_load: the displacement reference does not match the bodies");
  std::vector<double> dx(w.n_bodies()), dy(w.n_bodies());
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    dx[id] = w.bx[w.body_slot[id]] - x0[id];
    dy[id] = w.by[w.body_slot[id]] - y0[id];
  }
  st.series["disp_dx"] = std::move(dx);
  st.series["disp_dy"] = std::move(dy);
  set_pile_velocity(w, L, 0.0, 0.0);

  LoadSummary s;
  const std::vector<double>& sv = series(st, "settlement");
  const std::size_t n = sv.size();
  if (n == 0) throw Error("end_load: no records");
  const double crit = 0.1 * L.diameter;
  std::size_t r01 = n - 1;
  s.reached_0_1D = false;
  for (std::size_t i = 0; i < n; ++i)
    if (sv[i] >= crit * (1 - 1e-6)) { r01 = i; s.reached_0_1D = true; break; }
  json sj = json::array();
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const std::vector<double>& rt = series(st, prefix(L.pipes[i].pile) + "R_t");
    std::size_t im = 0;
    for (std::size_t q = 1; q < n; ++q)
      if (rt[q] > rt[im]) im = q;
    s.at_0_1D.push_back(point_at(st, L, i, r01));
    s.at_max.push_back(point_at(st, L, i, im));
    s.final.push_back(point_at(st, L, i, n - 1));
    sj.push_back({{"pile", L.pipes[i].pile}, {"role", to_string(L.pipes[i].role)},
                  {"at_0.1D", forces_json(s.at_0_1D.back().f)}, {"settlement_0.1D", s.at_0_1D.back().settlement},
                  {"max", forces_json(s.at_max.back().f)}, {"settlement_max", s.at_max.back().settlement}});
  }
  s.quasi_static = quasi_static(s.at_0_1D[L.reported].f);
  st.meta["load"]["summary"] = {{"piles", sj}, {"reached_0.1D", s.reached_0_1D}, {"quasi_static", s.quasi_static}};
  return s;
}

std::vector<Capacity> capacities(const LoadSummary& s, const PileLayout& L) {
  std::vector<Capacity> out;
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const Pipe& p = L.pipes[i];
    if (p.joint()) continue;
    for (const auto& [kind, pt] : {std::pair{CapacityKind::at_0_1D, &s.at_0_1D[i]}, {CapacityKind::max, &s.at_max[i]}}) {
      Capacity c;
      c.pile_index = p.pile;
      c.role = p.role;
      c.reported = i == L.reported;
      c.kind = kind;
      c.settlement_m = pt->settlement;
      c.r_p = pt->f.r_p;
      c.r_fi = pt->f.r_fi + pt->f.r_plug;
      c.w = pt->f.w;
      c.r_s_direct = pt->f.r_s_direct;
      c.r_fe = pt->f.r_fe;
      out.push_back(c);
    }
  }
  return out;
}

std::string format_load_table(const LoadSummary& s, const PileLayout& L) {
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof buf, "%-4s %-7s %-6s %8s %10s %9s %9s %9s %9s %9s %10s %9s %10s %7s\n", "pile", "role",
                "kind", "s mm", "R_p", "R_p_in", "R_fi", "W", "R_plug", "R_s", "R_s_dir", "R_fe", "R_t", "R_p/R_t");
  out += buf;
  for (std::size_t i = 0; i < L.pipes.size(); ++i)
    for (const auto& [kind, pt] : {std::pair{"0.1D", &s.at_0_1D[i]}, {"max", &s.at_max[i]}}) {
      const PileForces& f = pt->f;
      std::snprintf(buf, sizeof buf,
                    "%-4d %-7s %-6s %8.2f %10.2f %9.2f %9.2f %9.2f %9.2f %9.2f %10.2f %9.2f %10.2f %7.3f\n",
                    L.pipes[i].pile, to_string(L.pipes[i].role), kind, 1e3 * pt->settlement, 1e-3 * f.r_p,
                    1e-3 * f.r_p_inside, 1e-3 * f.r_fi, 1e-3 * f.w, 1e-3 * f.r_plug, 1e-3 * f.r_s, 1e-3 * f.r_s_direct, 1e-3 * f.r_fe,
                    1e-3 * f.r_t, f.r_t != 0 ? f.r_p / f.r_t : 0.0);
      out += buf;
    }
  out += "(forces kN per metre of thickness; s: settlement of the reported pile's tip; R_p_in: the part of R_p "
         "from soil inside the pipe)\n";
  return out;
}

}  // namespace pilebed
