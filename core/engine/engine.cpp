#include "core/engine/engine.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

#include <omp.h>

#include "core/engine/body_pass.hpp"
#include "core/engine/contact_law.hpp"
#include "core/engine/pair_forces.hpp"
#include "core/base/error.hpp"
#include "core/base/format.hpp"

namespace pilebed {
namespace {

using StepClock = std::chrono::steady_clock;
inline double seconds_since(StepClock::time_point t0) {
  return std::chrono::duration<double>(StepClock::now() - t0).count();
}

// After the drift: walls follow their bodies, and the skin test decides on a rebuild.
// vk: the largest speed of a kinematic body, found by the drift pass (a serial sweep over every body for
// it was about 1% of a one-thread step, and serial on two).
void after_drift(World& w, double dmax2, double vk) {
  w.seg_ref_disp += vk * w.params.dt;
  for (Segment& sg : w.segs) {
    const int b = w.body_slot[sg.body];
    sg.world_ax = w.bx[b] + sg.end_ax; sg.world_ay = w.by[b] + sg.end_ay;
    sg.world_bx = w.bx[b] + sg.end_bx; sg.world_by = w.by[b] + sg.end_by;
  }
  const double dmax = std::sqrt(dmax2);
  if (!w.list_valid || dmax + std::max(dmax, w.seg_ref_disp) > w.params.skin) {
    const auto t0 = StepClock::now();
    rebuild_contacts(w);
    w.times.neighbour += seconds_since(t0);
    w.times.rebuilds += 1;
  }
}

// A body pass (body_pass.hpp) over blocks of bodies shared out among the threads: each block's bodies and
// their elements are written by one thread only, and the drift bounds are reduced by max (exact in any
// order). pass(b0, b1) runs on the bodies [b0, b1).
template <class Pass>
DriftBounds over_body_blocks(const World& w, Pass pass) {
  constexpr std::int64_t kBlock = 256;
  const std::int64_t nb = static_cast<std::int64_t>(w.bx.size());
  const std::int64_t nblocks = (nb + kBlock - 1) / kBlock;
  double dmax2 = 0, vk = 0;
#pragma omp parallel for schedule(static) reduction(max : dmax2, vk)
  for (std::int64_t blk = 0; blk < nblocks; ++blk) {
    const std::int64_t b0 = blk * kBlock, b1 = std::min(nb, b0 + kBlock);
    const DriftBounds d = pass(b0, b1);
    dmax2 = std::max(dmax2, d.dmax2);
    vk = std::max(vk, d.vk);
  }
  return {dmax2, vk};
}

// The first half of a step from a step boundary: kick, drift, sync, skin test; the AVX2 pass where the
// force kernel is the vector one, the same bits either way.
void begin_step(World& w) {
  const auto t0 = StepClock::now();
  const BodyPass P(w);
  const bool vec = vector_kernel_enabled();
  const DriftBounds d = over_body_blocks(w, [&](std::int64_t b0, std::int64_t b1) {
    return vec ? kick_drift_avx2(P, b0, b1) : kick_drift_scalar(P, b0, b1);
  });
  w.times.integrate += seconds_since(t0);
  after_drift(w, d.dmax2, d.vk);
}

// The split of the element–element contacts into `chunks` runs of the list (multiples of four contacts,
// so that only the last chunk's tail takes the scalar kernel), and which contributions each chunk puts
// aside: those to an element an earlier chunk meets (ScatterPlan). Made again only when the list or the
// chunk count changes.
void plan_scatter(World& w, int chunks) {
  ScatterPlan& P = w.scatter;
  if (P.list_serial == w.list_serial && P.chunks == chunks) return;
  const std::int64_t ncc = static_cast<std::int64_t>(w.n_cc);
  P.list_serial = w.list_serial;
  P.chunks = chunks;
  P.begin.assign(static_cast<std::size_t>(chunks) + 1, ncc);
  for (int c = 0; c < chunks; ++c) P.begin[c] = (ncc * c / chunks) & ~std::int64_t{3};
  P.spill.assign(static_cast<std::size_t>(ncc), 0);
  P.aside.resize(static_cast<std::size_t>(chunks));
  if (chunks < 2) return;
  std::vector<std::int32_t> first(w.el.size(), -1);
  for (int c = 0; c < chunks; ++c)
    for (std::int64_t k = P.begin[c]; k < P.begin[c + 1]; ++k) {
      const Contact& ct = w.contacts[static_cast<std::size_t>(k)];
      std::uint8_t& sp = P.spill[static_cast<std::size_t>(k)];
      for (const auto& [e, bit] : {std::pair{ct.a, 1}, std::pair{ct.b, 2}}) {
        std::int32_t& f = first[static_cast<std::size_t>(e)];
        if (f < 0) f = c;
        else if (f < c) sp |= static_cast<std::uint8_t>(bit);
      }
    }
}

// Element–element contacts (pair_forces.cpp), one run of the list per thread: the vector kernel where the
// CPU has it, the scalar one otherwise, the same bits either way. Each element's sum gets its contributions
// in key order: its own chunk's as they come, then the later chunks' put aside, chunk by chunk — on one
// thread or two, the order of the whole list walked once. Returns 1 if one exceeded the overlap limit.
int element_pair_forces(World& w, double dt_hist) {
  const std::int64_t ncc = static_cast<std::int64_t>(w.n_cc);
  constexpr std::int64_t kMinChunk = 2048;  // no run shorter (about 40 µs of one core; not tuned)
  const int chunks = static_cast<int>(std::clamp<std::int64_t>(ncc / kMinChunk, 1, std::max(1, omp_get_max_threads())));
  plan_scatter(w, chunks);
  ScatterPlan& P = w.scatter;
  const bool vec = vector_kernel_enabled();
  int bad = 0;
#pragma omp parallel for schedule(static, 1) reduction(| : bad) if (chunks > 1)
  for (int c = 0; c < chunks; ++c) {
    std::vector<SpillEntry>* aside = &P.aside[static_cast<std::size_t>(c)];
    aside->clear();
    const std::int64_t k0 = P.begin[c], k1 = P.begin[c + 1];
    bad |= vec ? pair_forces_avx2(w, dt_hist, k0, k1, aside) : pair_forces_scalar(w, dt_hist, k0, k1, aside);
  }
  for (int c = 1; c < chunks; ++c) add_aside(w, P.aside[static_cast<std::size_t>(c)]);
  return bad;
}

// Element–wall (capsule) contacts: few, but the same law. Returns 1 if one exceeded the overlap limit.
int element_segment_forces(World& w, double dt_hist) {
  const double ratio = w.params.max_overlap_ratio;
  const std::int64_t ncc = static_cast<std::int64_t>(w.n_cc);
  const std::int64_t ncs = static_cast<std::int64_t>(w.n_cs);
  Contact* C = w.contacts.data();
  ContactForce* F = w.cforce.data();
  const ElemHot* E = w.el.data();
  const ContactParams* PT = w.pair_table.data();
  const int nm = w.n_mat;
  const Segment* S = w.segs.data();
  const std::int32_t* bslot = w.body_slot.data();
  const double *bvx = w.bvx.data(), *bvy = w.bvy.data();
  const double* binvm = w.binvm.data();
  const std::int32_t* ebody = w.ebody.data();
  int bad = 0;
#pragma omp parallel for schedule(static) reduction(| : bad)
  for (std::int64_t q = ncc; q < ncc + ncs; ++q) {
    Contact& c = C[q];
    const ElemHot& ea = E[c.a];
    const Segment& sg = S[c.b];
    const SegmentGap gap = segment_gap(ea, sg);
    const double dx = gap.dx, dy = gap.dy, rs = gap.rs, d2 = gap.d2;
    const bool apart = gap.apart();
    if (apart && !contact_held(c, F[q])) continue;
    // The geometry, also where apart (the release books the last drift with it; none where d = 0).
    const double d = d2 > 0 ? std::sqrt(d2) : 1.0;
    const double nx = dx / d, ny = dy / d;
    const double delta = rs - d;
    const double arm_a = ea.r - 0.5 * delta;
    const double vax = ea.vx - ea.w * arm_a * ny, vay = ea.vy + ea.w * arm_a * nx;
    const int ob = bslot[sg.body];
    const double vbx = bvx[ob], vby = bvy[ob];  // walls translate only
    if (apart) {
      release_contact(c, F[q], PT[ea.mat * nm + sg.mat].ks, nx, ny, vbx - vax, vby - vay, d2 > 0 ? dt_hist : 0.0);
      continue;
    }
    const auto sizes = [&] { return element_wall_sizes(ea.r, binvm[ebody[c.a]]); };
    const double ft =
        apply_contact_law(PT[ea.mat * nm + sg.mat], {nx, ny, delta, vbx - vax, vby - vay}, sizes, dt_hist, c, F[q]);
    F[q].ta = arm_a * ft;
    F[q].tb = 0;
    c.w_bnd += (F[q].fx * vbx + F[q].fy * vby) * dt_hist;
    bad |= delta > ratio * ea.r;
  }
  // Into the elements' sums in key order, after every element–element contact (a wall's id comes after every
  // element's); a contact apart adds its zero.
  ElemForce* Sum = w.esum.data();
  for (std::int64_t q = ncc; q < ncc + ncs; ++q) Sum[C[q].a].add(F[q].fx, F[q].fy, F[q].ta);
  return bad;
}

// Element–plane contacts. Returns 1 if one exceeded the overlap limit.
int element_plane_forces(World& w, double dt_hist) {
  const double ratio = w.params.max_overlap_ratio;
  const std::int64_t ncc = static_cast<std::int64_t>(w.n_cc);
  const std::int64_t ncs = static_cast<std::int64_t>(w.n_cs);
  const std::int64_t ncp = static_cast<std::int64_t>(w.n_cp);
  Contact* C = w.contacts.data();
  ContactForce* F = w.cforce.data();
  const ElemHot* E = w.el.data();
  const ContactParams* PT = w.pair_table.data();
  const int nm = w.n_mat;
  const Plane* PL = w.planes.data();
  ElemForce* Sum = w.esum.data();
  int bad = 0;
  // In key order, after the walls (a plane's id comes after every wall's), each into its element's sum.
  for (std::int64_t q = ncc + ncs; q < ncc + ncs + ncp; ++q) {
    Contact& c = C[q];
    const ElemHot& ea = E[c.a];
    const Plane& pl = PL[c.b];
    const double dist = (ea.x - pl.px) * pl.nx + (ea.y - pl.py) * pl.ny;
    const bool apart = dist >= ea.r;
    if (apart && !contact_held(c, F[q])) continue;
    const double nx = -pl.nx, ny = -pl.ny;
    const double delta = ea.r - dist;
    const double arm_a = ea.r - 0.5 * delta;
    const double vax = ea.vx - ea.w * arm_a * ny, vay = ea.vy + ea.w * arm_a * nx;
    if (apart) {
      release_contact(c, F[q], PT[ea.mat * nm + pl.mat].ks, nx, ny, -vax, -vay, dt_hist);
      continue;
    }
    const auto sizes = [&] { return element_wall_sizes(ea.r, w.binvm[w.ebody[c.a]]); };
    const double ft = apply_contact_law(PT[ea.mat * nm + pl.mat], {nx, ny, delta, -vax, -vay}, sizes, dt_hist, c, F[q]);
    F[q].ta = arm_a * ft;
    F[q].tb = 0;
    bad |= delta > ratio * ea.r;
    Sum[c.a].add(F[q].fx, F[q].fy, F[q].ta);
  }
  return bad;
}

// Contact forces: every contact on its own, so threads never share a write; one parallel loop per kind
// of contact (their ranges of the list are disjoint), each adding into the element sums, in that order.
// Returns true if some contact exceeded the overlap limit.
bool compute_forces(World& w, double dt_hist) {
  int bad = element_pair_forces(w, dt_hist);
  bad |= element_segment_forces(w, dt_hist);
  bad |= element_plane_forces(w, dt_hist);
  return bad != 0;
}

// The body pass after the forces (body_pass.hpp), the AVX2 one where the force kernel is the vector one.
// Returns, when fused, the squared skin displacement and the largest kinematic speed (after_drift's inputs).
DriftBounds gather_kick(World& w, bool kick, bool fuse) {
  const BodyPass P(w);
  const bool vec = vector_kernel_enabled();
  return over_body_blocks(w, [&](std::int64_t b0, std::int64_t b1) {
    return vec ? gather_kick_avx2(P, b0, b1, kick, fuse) : gather_kick_scalar(P, b0, b1, kick, fuse);
  });
}

[[noreturn]] void report_overlap(const World& w) {
  double worst = -1;
  std::size_t wk = 0;
  for (std::int32_t k : w.corder) {
    const ContactGeometry g = contact_geometry(w, static_cast<std::size_t>(k));
    if (!g.touching) continue;
    const Contact& c = w.contacts[k];
    double rmin = w.el[c.a].r;
    if (static_cast<std::size_t>(k) < w.n_cc) rmin = std::min(rmin, w.el[c.b].r);
    const double r = g.overlap / rmin;
    if (r > worst) { worst = r; wk = static_cast<std::size_t>(k); }
  }
  const Contact& c = w.contacts[wk];
  // Name what is touching: a second body's element, a pile wall (with the feature it touches), or a plane.
  std::string partner;
  if (wk < w.n_cc) {
    partner = "an element of radius " + num(w.el[c.b].r) + " m of body " + std::to_string(body_id_of_element(w, c.b));
  } else if (wk < w.n_cc + w.n_cs) {
    static const char* feature[] = {"tip", "inner face", "outer face", "wall"};
    const Segment& sg = w.segs[static_cast<std::size_t>(c.b)];
    partner = std::string("the ") + feature[static_cast<int>(contact_geometry(w, wk).feature)] + " of the wall of body " +
              std::to_string(sg.body) + " (half thickness " + num(sg.half_t) + " m)";
  } else {
    partner = "plane " + std::to_string(c.b);
  }
  throw SimulationError(w.step, body_id_of_element(w, c.a),
                        "explosive overlap: " + num(worst) + " of the smaller radius (limit " +
                            num(w.params.max_overlap_ratio) + ") between an element of radius " +
                            num(w.el[c.a].r) + " m and " + partner + " (contact key " + std::to_string(w.ckey[wk]) +
                            "); an impact's overlap is v·√(m/k_n) whatever dt: lower the speed of what strikes it (the driving "
                            "speed), or dt where it is near the critical step, or raise the limit knowingly "
                            "(numerics.max_overlap_ratio)");
}

// A NaN spreads through the contacts within a step: the bodies touching a bad one get a non-finite
// force, then velocity, while their positions are still finite. A body whose position has gone bad went
// bad first, so positions are searched before the rest and the body named is where it began.
void check_finite(const World& w) {
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (!(std::isfinite(w.bx[b]) && std::isfinite(w.by[b]) && std::isfinite(w.bth[b])))
      throw SimulationError(w.step, static_cast<long long>(id), "non-finite position");
  }
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (!(std::isfinite(w.bvx[b]) && std::isfinite(w.bvy[b]) && std::isfinite(w.bw[b]) && std::isfinite(w.bfx[b]) &&
          std::isfinite(w.bfy[b]) && std::isfinite(w.btq[b])))
      throw SimulationError(w.step, static_cast<long long>(id), "non-finite velocity or force");
  }
}

}  // namespace

CriticalStep critical_dt(const World& w) {
  CriticalStep out;
  // A law whose stiffness grows with the overlap is bounded at the largest element and the overlap limit.
  double r_max = 0;
  for (const ElemHot& e : w.el) r_max = std::max(r_max, e.r);
  for (const ContactParams& p : w.pair_table)
    out.k_max = std::max(out.k_max, contact_stiffness_bound(p, r_max, w.params.max_overlap_ratio));
  double omega_max = 0;
  for (std::size_t b = 0; b < w.bx.size(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    double rho = 0;
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k)
      rho = std::max(rho, std::hypot(w.el_offset_x[k], w.el_offset_y[k]) + w.el[k].r);
    const double om = std::sqrt(2 * out.k_max * (1 / w.bm[b] + rho * rho / w.bI[b]));
    if (om > omega_max) { omega_max = om; out.body = w.bid[b]; }
  }
  out.dt_crit = omega_max > 0 ? 2 / omega_max : std::numeric_limits<double>::infinity();
  return out;
}

void prepare(World& w) {
  if (!(w.params.dt > 0)) throw Error("time step: expected dt > 0, got " + num(w.params.dt));
  if (w.n_mat == 0) throw Error("no materials: set the material pair table before preparing the world");
  const CriticalStep cs = critical_dt(w);
  if (!w.params.allow_unstable_dt && w.params.dt > w.params.dt_safety * cs.dt_crit)
    throw Error("time step " + num(w.params.dt) + " s exceeds " + num(w.params.dt_safety) +
                " x the critical step " + num(cs.dt_crit) + " s (= " +
                num(w.params.dt_safety * cs.dt_crit) + " s; stiffest contact k = " + num(cs.k_max) +
                " N/m, lightest body id " + std::to_string(cs.body) +
                "); lower dt or set the explicit override for stability studies");
  if (!w.list_valid) rebuild_contacts(w);
  if (!w.forces_valid) {
    w.sync_elements();
    // An evaluation at fixed state: forces for the first half-kick, no history advance.
    const bool bad = compute_forces(w, 0.0);
    gather_kick(w, false, false);  // also clears the element sums, whatever follows
    if (bad) report_overlap(w);
    w.forces_valid = true;
  }
  if (!w.ledger_set) reset_ledger(w);
}

namespace {

// The energy guard's message. The balance is global, so the body it names is the one carrying the most
// kinetic energy (translation and rotation; the lowest stable id among equals), where an unstable step
// shows first. Runs only on the way out: a run that passes the guard computes none of this.
[[noreturn]] void report_energy_blowup(const World& w) {
  const Ledger& L = w.ledger;
  long long worst = -1;
  double e_worst = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    const double e = 0.5 * w.bm[b] * (w.bvx[b] * w.bvx[b] + w.bvy[b] * w.bvy[b]) + 0.5 * w.bI[b] * w.bw[b] * w.bw[b];
    if (worst < 0 || e > e_worst) { e_worst = e; worst = static_cast<long long>(id); }
  }
  throw SimulationError(w.step, worst,
                        "energy balance blew up: error " + num(L.err_abs) + " J = " + num(L.err_rel) +
                            " of the energy turnover (limit " + num(w.params.max_energy_err) +
                            "); the step is unstable or too coarse for its contacts (velocity Verlet's energy "
                            "readings swing by (ω dt)²/4 / (1 − (ω dt)²/4) of a mode's energy); the body named "
                            "carries the most kinetic energy, " + num(e_worst) + " J of " + num(L.e_kin) + " J");
}

// Step-boundary checks: NaN/Inf and the energy balance.
void guards(World& w) {
  check_finite(w);
  evaluate_ledger(w);
  const Ledger& L = w.ledger;
  const double scale = std::max(std::fabs(L.w_bnd), std::fabs(L.e_pot - L.e_pot0) + std::fabs(L.e_kin - L.e_kin0) +
                                                        std::fabs(L.e_strain - L.e_strain0) + L.d_visc + L.d_fric);
  if (scale > w.params.energy_err_floor && L.err_rel > w.params.max_energy_err) report_energy_blowup(w);
}

bool guard_step(const World& w, std::int64_t step) { return step % std::max(1, w.params.guard_every) == 0; }

// The second half of a step, from forces to the step boundary; with `fuse` it
// also runs the first half of the next step (see gather_kick).
void finish_step(World& w, bool fuse, const std::function<void(const World&)>& on_forces = {}) {
  const auto t0 = StepClock::now();
  const bool bad = compute_forces(w, w.params.dt);
  auto t1 = StepClock::now();
  w.times.steps += 1;
  w.times.candidate_steps += static_cast<double>(w.contacts.size());
  w.times.forces += std::chrono::duration<double>(t1 - t0).count();
  if (on_forces && !bad) {
    on_forces(w);
    const auto t2 = StepClock::now();
    w.times.observe += std::chrono::duration<double>(t2 - t1).count();
    t1 = t2;
  }
  fuse = fuse && !bad;
  const DriftBounds d = gather_kick(w, true, fuse);
  ++w.step;
  w.time += w.params.dt;
  w.times.integrate += seconds_since(t1);
  if (bad) report_overlap(w);
  if (guard_step(w, w.step)) {
    const auto t2 = StepClock::now();
    guards(w);
    w.times.guards += seconds_since(t2);
  }
  if (fuse) after_drift(w, d.dmax2, d.vk);
}

}  // namespace

void step_once(World& w, const std::function<void(const World&)>& on_forces) {
  begin_step(w);
  finish_step(w, false, on_forces);
}

void advance(World& w, std::int64_t nsteps, const std::function<void(const World&)>& after_step,
             const std::function<void(const World&)>& on_forces) {
  prepare(w);
  if (nsteps <= 0) return;
  begin_step(w);
  for (std::int64_t i = 0; i < nsteps; ++i) {
    // Fuse unless someone looks at the step boundary: the caller after every
    // step, the guards on their steps, or the end of this call.
    const bool fuse = !after_step && i + 1 < nsteps && !guard_step(w, w.step + 1);
    finish_step(w, fuse, on_forces);
    if (after_step) after_step(w);
    if (!fuse && i + 1 < nsteps) begin_step(w);
  }
}

ContactGeometry contact_geometry(const World& w, std::size_t k) {
  ContactGeometry g;
  const Contact& c = w.contacts[k];
  const ElemHot& ea = w.el[c.a];
  // Touching as the force pass decides it (element_gap, segment_gap: d² < (r_a + r_b)²), so that a contact
  // the law saw is a contact measured. The distance measured is hypot's, as it always was: the force pass's
  // √(dx² + dy²) rounds twice and differs from it in the last bit for some pairs, which would move the bits
  // of every measurement made from the normal and the contact point (the normal forces of a checkpoint's
  // contact lines, a pile's tip and face forces, the biaxial stresses); the force pass keeps its own.
  if (k < w.n_cc) {
    const ElementGap gap = element_gap(ea, w.el[c.b]);
    const double d = std::hypot(gap.dx, gap.dy);
    g.overlap = gap.rs - d;
    if (gap.apart() || !(d > 0)) return g;
    g.nx = gap.dx / d; g.ny = gap.dy / d;
  } else if (k < w.n_cc + w.n_cs) {
    const Segment& sg = w.segs[c.b];
    const SegmentGap gap = segment_gap(ea, sg);
    const double ex = sg.world_bx - sg.world_ax, ey = sg.world_by - sg.world_ay, u = gap.u;
    const double d = std::hypot(gap.dx, gap.dy);
    g.overlap = gap.rs - d;
    if (gap.apart()) return g;
    g.nx = gap.dx / d; g.ny = gap.dy / d;
    if (sg.feature_override != WallFeature::Other) g.feature = sg.feature_override;
    else if ((sg.tip_at_b && u >= 1.0) || (!sg.tip_at_b && u <= 0.0)) g.feature = WallFeature::Tip;
    else {
      const double side = ex * (ea.y - sg.world_ay) - ey * (ea.x - sg.world_ax);  // > 0: element left of a→b
      g.feature = ((side > 0) == sg.inner_left) ? WallFeature::InnerFace : WallFeature::OuterFace;
    }
  } else {
    const Plane& pl = w.planes[c.b];
    const double dist = (ea.x - pl.px) * pl.nx + (ea.y - pl.py) * pl.ny;
    g.overlap = ea.r - dist;
    if (g.overlap <= 0) return g;
    g.nx = -pl.nx; g.ny = -pl.ny;
  }
  g.touching = true;
  const double arm = ea.r - 0.5 * g.overlap;
  g.px = ea.x + arm * g.nx;
  g.py = ea.y + arm * g.ny;
  return g;
}

const Ledger& evaluate_ledger(World& w) {
  Ledger& L = w.ledger;
  double ep = 0, ek = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    ep -= w.bm[b] * (w.params.gx * w.bx[b] + w.params.gy * w.by[b]);
    ek += 0.5 * w.bm[b] * (w.bvx[b] * w.bvx[b] + w.bvy[b] * w.bvy[b]) + 0.5 * w.bI[b] * w.bw[b] * w.bw[b];
  }
  // Each contact's spring energy on its own (in parallel: the square roots are most of the ledger's cost),
  // then every sum in key order, one thread: the same bits on any thread count. A contact apart keeps 0, and
  // adding +0 to the sum (never below +0) changes no bit. An element pair is booked as the force pass sees
  // it (element_gap: touching unless d² ≥ (ra + rb)²; overlap ra + rb − √d²), the spring the law last
  // stored; the walls' contacts through contact_geometry. The buffer is kept from call to call (a
  // study-scale list is 0.8 MB: allocated and faulted in at every guard, it cost a third of the ledger).
  const std::int64_t nc = static_cast<std::int64_t>(w.contacts.size());
  static thread_local std::vector<double> strain;
  strain.assign(static_cast<std::size_t>(nc), 0.0);
  const std::int64_t ncc = static_cast<std::int64_t>(w.n_cc);
  double* SE = strain.data();
  const Contact* C = w.contacts.data();
  const ElemHot* E = w.el.data();
#pragma omp parallel
  {
#pragma omp for schedule(static) nowait
    for (std::int64_t k = 0; k < ncc; ++k) {
      const Contact& c = C[k];
      const ElemHot& ea = E[c.a];
      const ElemHot& eb = E[c.b];
      const ElementGap g = element_gap(ea, eb);
      if (g.apart()) continue;
      const double delta = g.rs - std::sqrt(g.d2);
      const auto sizes = [&] { return element_pair_sizes(ea.r, eb.r, w.binvm[w.ebody[c.a]], w.binvm[w.ebody[c.b]]); };
      SE[k] = contact_strain_energy(w.pair(ea.mat, eb.mat), delta, c.fs, sizes);
    }
#pragma omp for schedule(static)
    for (std::int64_t k = ncc; k < nc; ++k) {
      const std::size_t kk = static_cast<std::size_t>(k);
      const Contact& c = C[k];
      const ContactGeometry g = contact_geometry(w, kk);
      if (!g.touching) continue;
      const int mb = kk < w.n_cc + w.n_cs ? w.segs[c.b].mat : w.planes[c.b].mat;
      const auto sizes = [&] { return element_wall_sizes(E[c.a].r, w.binvm[w.ebody[c.a]]); };
      SE[k] = contact_strain_energy(w.pair(E[c.a].mat, mb), g.overlap, c.fs, sizes);
    }
  }
  double es = 0, dv = w.retired_visc, df = w.retired_fric, wb = w.retired_w;
  for (std::int32_t k : w.corder) {
    const Contact& c = w.contacts[k];
    dv += c.d_visc;
    df += c.d_fric;
    wb += c.w_bnd;
    es += SE[k];
  }
  L.e_pot = ep; L.e_kin = ek; L.e_strain = es;
  // Cumulative terms are stored as totals since the start of the run; the
  // reference point subtracts what had accumulated before it.
  L.d_visc = dv - w.ledger_ref_visc;
  L.d_fric = df - w.ledger_ref_fric;
  L.w_bnd = wb - w.ledger_ref_w;
  const double dE = (L.e_pot - L.e_pot0) + (L.e_kin - L.e_kin0) + (L.e_strain - L.e_strain0);
  L.err_abs = L.w_bnd - (dE + L.d_visc + L.d_fric);
  const double scale = std::max(std::fabs(L.w_bnd), std::fabs(L.e_pot - L.e_pot0) + std::fabs(L.e_kin - L.e_kin0) +
                                                        std::fabs(L.e_strain - L.e_strain0) + L.d_visc + L.d_fric);
  L.err_rel = scale > 0 ? std::fabs(L.err_abs) / scale : 0.0;
  return L;
}

void reset_ledger(World& w) {
  w.ledger_ref_visc = w.ledger_ref_fric = w.ledger_ref_w = 0;
  evaluate_ledger(w);
  Ledger& L = w.ledger;
  w.ledger_ref_visc = L.d_visc;
  w.ledger_ref_fric = L.d_fric;
  w.ledger_ref_w = L.w_bnd;
  L.e_pot0 = L.e_pot; L.e_kin0 = L.e_kin; L.e_strain0 = L.e_strain;
  L.d_visc = L.d_fric = L.w_bnd = L.err_abs = L.err_rel = 0;
  w.ledger_set = true;
}

}  // namespace pilebed
