// Stability at the extremes (issue #9, item 2): the time step around the critical step, a bed with
// neither friction nor damping, the two layers' density contrast and the soft boundary against the pile,
// and the particle-size bounds of the scene and of deposition. Every test compares with a closed form
// or a hand-built scene, so each can fail; the whole file runs in a few seconds.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/model/deposit.hpp"
#include "core/model/materials.hpp"
#include "core/model/scene.hpp"
#include "core/model/shape_fit.hpp"
#include "scenes.hpp"

using namespace pilebed;
using namespace pilebed::testing;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// ---- 1. the time step around the critical step ------------------------------------------------------

// A column of N equal discs on a floor, frictionless and undamped, placed at its static equilibrium
// under gravity (overlap of contact i = the weight above it / k), with alternating vertical velocities
// ±v0 that excite its highest mode while every contact stays closed (v0/ω_max is a tenth of the top
// contact's static overlap): a linear chain, fixed at the floor, free at the top.
constexpr int kColumn = 10;
constexpr double kK = 1e7, kR = 0.05, kRho = 2640, kV0 = 1e-3;

World column(double dt_over_crit) {
  World w = one_material(law(kK, 0.5 * kK, 0, 0, 0), 1e-5);
  const double m = disc_mass(kR, kRho);
  double y = 0;
  for (int i = 0; i < kColumn; ++i) {
    y += (i == 0 ? kR : 2 * kR) - (kColumn - i) * m * 9.81 / kK;
    add_disc(w, 0, y, kR, kRho);
    w.bvy[w.body_slot[i]] = (i % 2 ? kV0 : -kV0);
  }
  w.add_plane({0, 0, 0, 0, 1, 0});
  w.params.dt = dt_over_crit * critical_dt(w).dt_crit;
  return w;
}

// Closed forms of the column. The computed critical step of one disc: ω² = 2k(1/m + r²/I) = 6k/m. The
// chain's highest mode (fixed–free, N masses): ω_N² = 4(k/m) sin²((2N − 1)π / (4N + 2)). Velocity Verlet
// is stable for ω_N dt < 2, so the column's true limit is dt_crit · √6 / (2 sin(…)) (1.2386 for N = 10).
double column_dt_crit() { return 2 / std::sqrt(6 * kK / disc_mass(kR, kRho)); }
double column_omega_max() {
  return 2 * std::sqrt(kK / disc_mass(kR, kRho)) * std::sin((2 * kColumn - 1) * M_PI / (4 * kColumn + 2));
}
double column_limit_over_crit() { return 2 / column_omega_max() / column_dt_crit(); }
// Velocity Verlet conserves Q = v² + ω²(1 − (ωdt)²/4)x² of a linear mode exactly; the energy it reads,
// (v² + ω²x²)/2, lies between Q/2 and Q/2 / (1 − (ωdt)²/4). So for modes up to ω_N the reading departs
// from the true energy by at most (h²/4) / (1 − h²/4) of it, h = ω_N dt: bounded, however long the run.
double verlet_energy_swing(double dt) {
  const double h2 = std::pow(column_omega_max() * dt, 2) / 4;
  return h2 / (1 - h2);
}

struct ColumnRun {
  std::int64_t steps = 0;
  double worst = 0, worst_first = 0, worst_last = 0;  // largest |E − E0| / E_kin0: all, first and last 2000 steps
  double worst_ledger = 0;                             // largest ledger err_rel seen at a guard step
};

ColumnRun run_column(World& w, std::int64_t n) {
  prepare(w);
  const Ledger L0 = evaluate_ledger(w);
  const double E0 = L0.e_pot + L0.e_kin + L0.e_strain, K0 = L0.e_kin;
  ColumnRun r;
  for (std::int64_t i = 0; i < n; ++i) {
    step_once(w);
    ++r.steps;
    const Ledger& L = evaluate_ledger(w);
    const double d = std::fabs(L.e_pot + L.e_kin + L.e_strain - E0) / K0;
    r.worst = std::max(r.worst, d);
    if (i < 2000) r.worst_first = std::max(r.worst_first, d);
    if (i >= n - 2000) r.worst_last = std::max(r.worst_last, d);
    if (w.step % w.params.guard_every == 0) r.worst_ledger = std::max(r.worst_ledger, L.err_rel);
  }
  return r;
}

}  // namespace

TEST(ExtremeTimeStep, CriticalStepIsTheClosedFormAndTheLimitIsASafetyFractionOfIt) {
  World w = column(1.0);
  const CriticalStep cs = critical_dt(w);
  EXPECT_NEAR(cs.dt_crit / column_dt_crit(), 1.0, 1e-12);
  EXPECT_EQ(cs.k_max, kK);
  const double limit = w.params.dt_safety * cs.dt_crit;
  EXPECT_EQ(w.params.dt_safety, 0.25);
  // Without the override, 0.9 and 1.1 x the critical step are refused, naming the step, the critical
  // step and the step limit (dt_safety x critical).
  for (double f : {0.9, 1.1}) {
    w.params.dt = f * cs.dt_crit;
    try {
      prepare(w);
      ADD_FAILURE() << "dt = " << f << " x critical was accepted";
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_TRUE(contains(m, "time step " + num(w.params.dt) + " s exceeds 0.25 x the critical step " +
                                  num(column_dt_crit()) + " s (= " + num(limit) + " s"))
          << m;
      EXPECT_TRUE(contains(m, "override")) << m;
    }
  }
  // Both sides of the limit itself.
  w.params.dt = std::nextafter(limit, 1.0);
  EXPECT_THROW(prepare(w), Error);
  w.params.dt = limit;
  EXPECT_NO_THROW(prepare(w));
  // The scene key numerics.allow_unstable_dt is what lifts it.
  const Scene sc = scene_from_json(nlohmann::json{{"numerics", {{"allow_unstable_dt", true}}}}, "extremes.json");
  World u = column(1.1);
  apply_numerics(u.params, sc);
  EXPECT_TRUE(u.params.allow_unstable_dt);
  EXPECT_NO_THROW(prepare(u));
}

// With the override, 0.9 and 1.1 x the computed critical step are stable on the column: the energy reading
// stays inside velocity Verlet's closed-form swing (1.12 and 3.73 x the moving energy; measured 1.035 and
// 3.36) and does not grow over 2·10^4 steps. The computed critical step is a one-contact (pair) bound; this
// column, whose discs touch two others, is stable up to 1.2386 x it, so 1.1 x does not blow up.
TEST(ExtremeTimeStep, NinetyAndHundredTenPercentOfCriticalStayBoundedOnTheColumn) {
  for (double f : {0.9, 1.1}) {
    World w = column(f);
    w.params.allow_unstable_dt = true;
    w.params.max_energy_err = std::numeric_limits<double>::infinity();  // the reading, not the guard, is tested here
    const ColumnRun r = run_column(w, 20000);
    const double bound = verlet_energy_swing(w.params.dt);
    RecordProperty("worst_" + num(f), num(r.worst));
    RecordProperty("bound_" + num(f), num(bound));
    RecordProperty("first_last_" + num(f), num(r.worst_first) + " " + num(r.worst_last));
    EXPECT_LT(r.worst, bound) << "f " << f;
    EXPECT_GT(r.worst, 0.85 * bound) << "f " << f;      // the swing is real (the highest mode is excited)
    EXPECT_LT(r.worst_last, 1.01 * r.worst_first) << "f " << f;  // and it does not grow
  }
}

// The energy guard at its default limit (err_rel 0.5), with the floor below this column's tiny turnover
// (1e-4 J): at 0.9 x the ledger's error stays below it (measured 0.351 at the guard steps) and the run goes on; at 1.1 x the
// column is stable but Verlet's reading swings by 3.4 x the moving energy (ledger error 0.63) and the guard
// stops it (measured: step 2900), naming the step, a body and the cause.
TEST(ExtremeTimeStep, EnergyGuardPassesNinetyPercentAndStopsTheTooCoarseHundredTenPercent) {
  {
    World w = column(0.9);
    w.params.allow_unstable_dt = true;
    w.params.energy_err_floor = 1e-9;
    const ColumnRun r = run_column(w, 20000);
    EXPECT_EQ(r.steps, 20000);
    RecordProperty("ledger_0.9", num(r.worst_ledger));
    EXPECT_LT(r.worst_ledger, 0.4);
    EXPECT_GT(r.worst_ledger, 0.3);
  }
  World w = column(1.1);
  w.params.allow_unstable_dt = true;
  w.params.energy_err_floor = 1e-9;
  try {
    run_column(w, 20000);
    ADD_FAILURE() << "the energy guard did not stop 1.1 x critical";
  } catch (const SimulationError& e) {
    const std::string m = e.what();
    RecordProperty("msg_1.1", m);
    EXPECT_TRUE(contains(m, "energy balance blew up")) << m;
    EXPECT_TRUE(contains(m, "limit 0.5")) << m;
    EXPECT_EQ(e.step() % 100, 0) << m;  // a guard step
    EXPECT_GE(e.body(), 0) << m;
    EXPECT_LT(e.body(), kColumn) << m;
    EXPECT_TRUE(contains(m, "step " + std::to_string(e.step()) + ", body " + std::to_string(e.body()) + ": ")) << m;
  }
}

// Where it really goes unstable: 1 % either side of the closed-form limit 1.2386 x dt_crit. Below, with
// the energy guard off, 10^4 steps stay inside Verlet's swing; above, the highest mode grows by about
// 1 + √(8·0.01) per step, the discs leave contact and fly, and the energy guard (at its default floor)
// stops the run by the first guard step (measured: step 100), naming the disc with the most kinetic
// energy. With the energy guard off nothing else would stop it (no NaN or explosive overlap in 2·10^4
// steps: measured), so the energy guard is the one that matters here.
TEST(ExtremeTimeStep, TheColumnGoesUnstableAtItsClosedFormLimitAndTheEnergyGuardCatchesIt) {
  const double lim = column_limit_over_crit();
  EXPECT_NEAR(lim, 1.2386, 1e-4);
  {
    World w = column(0.99 * lim);
    w.params.allow_unstable_dt = true;
    w.params.max_energy_err = std::numeric_limits<double>::infinity();
    const ColumnRun r = run_column(w, 10000);
    RecordProperty("below", num(r.worst) + " of " + num(verlet_energy_swing(w.params.dt)));
    EXPECT_LT(r.worst, verlet_energy_swing(w.params.dt));
    EXPECT_LT(r.worst_last, 1.01 * r.worst_first);
  }
  {
    World w = column(1.01 * lim);
    w.params.allow_unstable_dt = true;
    w.params.max_energy_err = std::numeric_limits<double>::infinity();
    const ColumnRun r = run_column(w, 2000);
    RecordProperty("above", num(r.worst));
    EXPECT_GT(r.worst, 1e4);  // grown past 10^4 x the moving energy (measured 5.5e5): no swing (42 x at 0.99 x)
  }
  World w = column(1.01 * lim);
  w.params.allow_unstable_dt = true;
  try {
    advance(w, 10000);
    ADD_FAILURE() << "no guard stopped 1.01 x the column's limit";
  } catch (const SimulationError& e) {
    const std::string m = e.what();
    RecordProperty("msg_unstable", m);
    EXPECT_TRUE(contains(m, "energy balance blew up")) << m;
    EXPECT_LE(e.step(), 200) << m;
    EXPECT_GE(e.body(), 0) << m;
    EXPECT_LT(e.body(), kColumn) << m;
    // The body named carries the most kinetic energy.
    double emax = 0, e_named = 0;
    for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
      const int b = w.body_slot[id];
      const double e_b = 0.5 * w.bm[b] * (w.bvx[b] * w.bvx[b] + w.bvy[b] * w.bvy[b]) + 0.5 * w.bI[b] * w.bw[b] * w.bw[b];
      emax = std::max(emax, e_b);
      if (static_cast<long long>(id) == e.body()) e_named = e_b;
    }
    EXPECT_EQ(e_named, emax) << m;
  }
}

// ---- 2. no friction, no damping --------------------------------------------------------------------

// A bed of 48 discs and two-disc clumps in a box of planes, every friction and damping coefficient zero,
// at the largest step allowed without the override (0.25 x critical), squeezed by a wall moving down into
// it for 6000 steps and then held still for 12000. Exactly nothing is dissipated; the ledger closes within
// 1e-2 of the turnover (measured 2.4e-3: the rattling grains' impacts, resolved at 0.25 x critical, are
// where velocity Verlet's energy readings err); while the wall moves, kinetic + strain energy never exceed
// their start plus the wall's work minus the potential energy lost (within 1e-3 of the turnover; measured
// 4.7e-5); once it stops, the wall does no work at all (its book stays the same bits) and the closed bed's
// total energy stays within 1e-2 of its moving energy at the stop (measured 3.7e-3).
TEST(ExtremeElastic, FrictionlessUndampedBedClosesItsLedgerAndStaysBounded) {
  // 48 bodies (every other one a clump) on a loose lattice in a box 0.66 m wide: they fall, pile up and
  // rattle forever; the wall's tip starts 0.2 m above the lattice's top row and travels 0.6 m.
  World w = one_material(law(6.9e8, 1.2e8, 0, 0, 0), 1e-5);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> ur(0.04, 0.05), ang(0, 2 * M_PI);
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 6; ++i) {
      const double x = 0.055 + 0.11 * i, y = 0.055 + 0.11 * j, r = ur(rng);
      if ((i + j) % 2) add_pair_clump(w, x, y, ang(rng), 0.55 * r, 0.8 * 0.55 * r, 2640);
      else add_disc(w, x, y, r, 2640);
    }
  w.add_plane({0, 0, 0, 0, 1, 0});
  w.add_plane({0, 0, 0, 1, 0, 0});
  w.add_plane({0, 0.66, 0, -1, 0, 0});
  w.params.dt = w.params.dt_safety * critical_dt(w).dt_crit;
  const int wall = w.add_body(BodyKind::Kinematic, 0.33, 1.3, 0, 0, 0, {}, {}, {}, {});
  Segment sg;
  sg.body = wall; sg.end_ax = 0; sg.end_ay = 0; sg.end_bx = 0; sg.end_by = -0.3; sg.half_t = 0.011; sg.mat = 0;
  w.add_segment(sg);
  w.bvy[w.body_slot[wall]] = -0.6 / (6000 * w.params.dt);
  prepare(w);
  const Ledger L0 = evaluate_ledger(w);
  const double moving0 = L0.e_kin + L0.e_strain;
  double worst_err = 0, worst_excess = 0;
  for (int i = 0; i < 60; ++i) {
    advance(w, 100);
    const Ledger& L = evaluate_ledger(w);
    worst_err = std::max(worst_err, L.err_rel);
    const double turnover = std::fabs(L.e_pot - L.e_pot0) + std::fabs(L.e_kin - L.e_kin0) +
                            std::fabs(L.e_strain - L.e_strain0) + std::fabs(L.w_bnd);
    worst_excess = std::max(worst_excess, (L.e_kin + L.e_strain - (moving0 + L.w_bnd - (L.e_pot - L.e_pot0))) / turnover);
  }
  const Ledger at_stop = evaluate_ledger(w);
  ASSERT_GT(at_stop.w_bnd, 0.05 * (at_stop.e_pot0 - at_stop.e_pot)) << "the wall must do real work on the bed";
  RecordProperty("w_bnd", num(at_stop.w_bnd));
  RecordProperty("fall", num(at_stop.e_pot0 - at_stop.e_pot));
  w.bvy[w.body_slot[wall]] = 0;
  const double E_stop = at_stop.e_pot + at_stop.e_kin + at_stop.e_strain, W_stop = at_stop.w_bnd;
  double worst_drift = 0;
  for (int i = 0; i < 120; ++i) {
    advance(w, 100);
    const Ledger& L = evaluate_ledger(w);
    worst_err = std::max(worst_err, L.err_rel);
    worst_drift = std::max(worst_drift, std::fabs(L.e_pot + L.e_kin + L.e_strain - E_stop));
    ASSERT_EQ(L.w_bnd, W_stop) << "a wall at rest does no work";
  }
  const Ledger& L = evaluate_ledger(w);
  EXPECT_EQ(w.step, 18000);
  EXPECT_EQ(L.d_visc, 0.0);
  EXPECT_EQ(L.d_fric, 0.0);
  EXPECT_LT(worst_err, 1e-2);
  EXPECT_LT(worst_excess, 1e-3);
  EXPECT_LT(worst_drift / (at_stop.e_kin + at_stop.e_strain), 1e-2);
  RecordProperty("worst_err_rel", num(worst_err));
  RecordProperty("worst_excess", num(worst_excess));
  RecordProperty("drift_after_stop", num(worst_drift / (at_stop.e_kin + at_stop.e_strain)));
}

// ---- 3. the study's materials: density contrast, soft boundary, a grain wedged under the pile -------

namespace {

struct Table1World {
  World w;
  int bearing, surface, boundary, pile;
};

Table1World table1_world(double dt) {
  const MaterialTable t = make_table1(MaterialSource::AsPublished);
  Table1World o;
  o.w.set_materials(t.size(), t.pair_array());
  o.w.params.dt = dt;
  o.bearing = t.id("bearing_layer");
  o.surface = t.id("surface_layer");
  o.boundary = t.id("boundary");
  o.pile = t.id("pile");
  return o;
}

// Table 1 as published, by hand: the springs of each row (SPEC §2).
constexpr double kKnBearing = 6.9e8, kKnSurface = 3.3e8, kKnBoundary = 6.9e7, kKnPile = 6.9e8;
constexpr double kCnBoundary = 4.8e3, kCnPile = 4.8e2;

}  // namespace

// Heavy (8,000 kg/m³, surface layer) discs on light ones (2,640, bearing layer) on a boundary-material
// floor: the lighter disc sets the critical step (2/√(6 k_max/m) with k_max = 6.9e8 N/m), and the column,
// placed at its closed-form static equilibrium with the default pair rule done by hand (floor: the
// boundary governs, k = 6.9e7; bearing–surface: springs in series, 2.23e8), stays put for 10^4 steps at
// 0.25 x critical: the floor carries the weight to 1e-9 and no disc moves faster than 1e-9 m/s.
TEST(ExtremeMaterials, DensityContrastColumnHoldsItsClosedFormStatics) {
  const double r = 0.05, g = 9.81;
  Table1World t = table1_world(1e-5);
  const double mb = disc_mass(r, 2640), ms = disc_mass(r, 8000);
  const int n = 5;  // of each layer
  const double k_series = kKnBearing * kKnSurface / (kKnBearing + kKnSurface);
  double y = 0, above = n * (mb + ms) * g;
  for (int i = 0; i < 2 * n; ++i) {
    const bool light = i < n;
    const double k = i == 0 ? kKnBoundary : (i < n ? kKnBearing : (i == n ? k_series : kKnSurface));
    y += (i == 0 ? r : 2 * r) - above / k;
    add_disc(t.w, 0, y, r, light ? 2640 : 8000, BodyKind::Dynamic, light ? t.bearing : t.surface);
    above -= (light ? mb : ms) * g;
  }
  t.w.add_plane({0, 0, 0, 0, 1, t.boundary});
  const CriticalStep cs = critical_dt(t.w);
  EXPECT_EQ(cs.k_max, kKnBearing);
  EXPECT_LT(cs.body, n) << "a light (bearing-layer) disc sets the step";
  EXPECT_NEAR(cs.dt_crit / (2 / std::sqrt(6 * kKnBearing / mb)), 1.0, 1e-12);
  EXPECT_GT(2 / std::sqrt(6 * kKnBearing / ms) / cs.dt_crit, 1.7);  // √(8000/2640) = 1.74
  t.w.params.dt = 0.25 * cs.dt_crit;
  prepare(t.w);
  double vmax = 0;
  for (int i = 0; i < 100; ++i) {
    advance(t.w, 100);
    for (std::size_t b = 0; b < t.w.n_bodies(); ++b) vmax = std::max(vmax, std::hypot(t.w.bvx[b], t.w.bvy[b]));
  }
  double floor = 0;
  for (std::size_t k = t.w.n_cc + t.w.n_cs; k < t.w.contacts.size(); ++k) floor += t.w.cforce[k].fy;
  EXPECT_NEAR(floor / (n * (mb + ms) * g), 1.0, 1e-9);
  EXPECT_LT(vmax, 1e-9);
  RecordProperty("vmax", num(vmax));
}

namespace {

// A grain (radius 0.05 m) wedged on the line between a fixed boundary circle (0.125 m, Table 1's soft
// boundary: springs ÷10, dashpots ×10) and a 0.1 m pile tip element driven down at speed v, all touching
// at t = 0, no gravity. The pile is kinematic, so nothing can hold it: the squeeze grows with the pile's
// travel, and the only question is where the overlap guard stops it. Along the line, with x the grain's
// displacement (= the boundary overlap δ_b) and vt − x the pile overlap:
//   m x'' = k_p (vt − x) + c_p (v − x') − k_b x − c_b x'
// integrated here by RK4 at 1/50 of the engine's step.
struct WedgeState {
  double t = 0, x = 0, xd = 0;
};

// Integrates until `stop` holds; returns the state there.
template <class Stop>
WedgeState wedge_closed_form(double m, double v, double dt_engine, Stop stop) {
  const double kp = kKnPile, kb = kKnBoundary, cp = kCnPile, cb = kCnBoundary;
  // The contact law's force on each side: spring and dashpot while overlapping, never tensile.
  auto push = [](double k, double c, double d, double dd) { return d > 0 ? std::max(0.0, k * d + c * dd) : 0.0; };
  auto acc = [&](double t, double x, double xd) { return (push(kp, cp, v * t - x, v - xd) - push(kb, cb, x, xd)) / m; };
  const double h = dt_engine / 50;
  WedgeState s;
  while (!stop(s)) {
    const double t = s.t, x = s.x, xd = s.xd;
    const double k1x = xd, k1v = acc(t, x, xd);
    const double k2x = xd + 0.5 * h * k1v, k2v = acc(t + 0.5 * h, x + 0.5 * h * k1x, xd + 0.5 * h * k1v);
    const double k3x = xd + 0.5 * h * k2v, k3v = acc(t + 0.5 * h, x + 0.5 * h * k2x, xd + 0.5 * h * k2v);
    const double k4x = xd + h * k3v, k4v = acc(t + h, x + h * k3x, xd + h * k3v);
    s.x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    s.xd += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    s.t += h;
  }
  return s;
}

}  // namespace

class WedgedGrain : public ::testing::TestWithParam<std::tuple<bool, double>> {};

// The overlap guard stops it, every time, where the closed form says (within 2 steps), naming the grain,
// the boundary circle and the limit; the boundary takes k_p/(k_p + k_b) = 91 % of the squeeze, so the
// trip comes after the pile has travelled 0.5·r·(k_p + k_b)/k_p = 27.5 mm whatever the speed and the
// grain's density, with the boundary force then about k_b·r/2 = 1.7 MN/m. Before the trip the boundary
// force follows the closed form within 0.5 %. (At 3.5 m/s the first push throws the grain ahead of the
// pile: it leaves the tip, bounces off the boundary and is caught again, which is why the closed form
// keeps the no-tension clip of the contact law.)
TEST_P(WedgedGrain, OverlapGuardStopsTheSqueezeWhereTheClosedFormSays) {
  const bool heavy = std::get<0>(GetParam());
  const double v = std::get<1>(GetParam());
  const double r = 0.05, rb = 0.125, rt = 0.1, dt = 1e-5;
  const double rho = heavy ? 8000 : 2640;
  Table1World t = table1_world(dt);
  t.w.params.gy = 0;
  const int grain = add_disc(t.w, 0, rb + r, r, rho, BodyKind::Dynamic, heavy ? t.surface : t.bearing);
  const int bnd = add_disc(t.w, 0, 0, rb, 2640, BodyKind::Fixed, t.boundary);
  const int tip = add_disc(t.w, 0, rb + 2 * r + rt, rt, 7870, BodyKind::Kinematic, t.pile);
  t.w.bvy[t.w.body_slot[tip]] = -v;
  const double m = disc_mass(r, rho);
  const double t_trip =
      wedge_closed_form(m, v, dt, [&](const WedgeState& s) { return std::max(s.x, v * s.t - s.x) >= 0.5 * r; }).t;
  const std::int64_t half = std::llround(0.5 * t_trip / dt);
  const WedgeState mid = wedge_closed_form(m, v, dt, [&](const WedgeState& s) { return s.t >= half * dt - 1e-12 * dt; });
  const double fb_half = kKnBoundary * mid.x + kCnBoundary * mid.xd;
  prepare(t.w);
  advance(t.w, half);
  double fb = 0;  // the boundary's force on the grain, from the element–element contact between them
  for (std::size_t k = 0; k < t.w.n_cc; ++k)
    if (body_id_of_element(t.w, t.w.contacts[k].b) == bnd || body_id_of_element(t.w, t.w.contacts[k].a) == bnd)
      fb = std::fabs(t.w.cforce[k].fy);
  EXPECT_NEAR(fb / fb_half, 1.0, 5e-3) << "at step " << half;
  try {
    advance(t.w, 10 * half);
    ADD_FAILURE() << "the squeeze was not stopped";
  } catch (const SimulationError& e) {
    const std::string m = e.what();
    EXPECT_TRUE(contains(m, "explosive overlap")) << m;
    EXPECT_EQ(e.body(), grain) << m;
    EXPECT_TRUE(contains(m, "an element of radius 0.125 m of body " + std::to_string(bnd))) << m;
    EXPECT_TRUE(contains(m, "limit 0.5")) << m;
    EXPECT_NEAR(static_cast<double>(e.step()), t_trip / dt, 2.0) << m;
    const double travel = v * e.step() * dt;
    RecordProperty("trip", std::to_string(e.step()) + " vs " + num(t_trip / dt) + ", travel " + num(travel) +
                               ", fb/cf " + num(fb / fb_half) + ", fb " + num(fb));
    RecordProperty("msg", m);
    EXPECT_NEAR(travel, 0.5 * r * (kKnPile + kKnBoundary) / kKnPile, 0.002) << m;
  }
}

INSTANTIATE_TEST_SUITE_P(DensityAndSpeed, WedgedGrain,
                         ::testing::Combine(::testing::Bool(), ::testing::Values(3.5, 0.35)));

// ---- 4. the particle-size bounds ---------------------------------------------------------------------

namespace {

std::string tiny_path() { return std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/tiny.json"; }

std::string g17(double v) { return num(v, "%.17g"); }

// Two templates of longest extent 1 whose discs just touch (so the union is the plain sum, in closed
// form): two equal discs of radius 0.25, and discs of 0.3 and 0.2 with centres 0.5 apart.
std::vector<TwoDiscTemplate> touching_templates() {
  std::vector<TwoDiscTemplate> t(2);
  t[0].offset = {Eigen::Vector2d(-0.25, 0), Eigen::Vector2d(0.25, 0)};
  t[0].radius = {0.25, 0.25};
  t[1].offset = {Eigen::Vector2d(-0.2, 0), Eigen::Vector2d(0.3, 0)};
  t[1].radius = {0.3, 0.2};
  return t;
}

// The critical step per metre of size of the lightest particle these templates give: for a template of
// area A, polar moment J about its centroid and reach b (centroid to the farthest element surface), at
// size s and density ρ: m = ρ s² A, I = ρ s⁴ J, ω² = 2k(1/m + (s b)²/I) = (2k/(ρ s²))(1/A + b²/J), so
// dt_crit = s · 2/√((2k/ρ)(1/A + b²/J)). The lighter layer (ρ = 2640) and the stiffest pair of Table 1
// (6.9e8 N/m) set it.
double dt_crit_per_size() {
  double worst = 0;
  for (const TwoDiscTemplate& q : touching_templates()) {
    double A = 0, cx = 0;
    for (int e = 0; e < 2; ++e) {
      A += M_PI * q.radius[e] * q.radius[e];
      cx += M_PI * q.radius[e] * q.radius[e] * q.offset[e].x();
    }
    cx /= A;
    double J = 0, b = 0;
    for (int e = 0; e < 2; ++e) {
      const double a = M_PI * q.radius[e] * q.radius[e], d = q.offset[e].x() - cx;
      J += 0.5 * a * q.radius[e] * q.radius[e] + a * d * d;
      b = std::max(b, std::fabs(d) + q.radius[e]);
    }
    worst = std::max(worst, 1 / A + b * b / J);
  }
  return 2 / std::sqrt(2 * kKnBearing / 2640 * worst);
}

template <class F>
void expect_input_error(F f, const std::string& file, const std::string& field, const std::string& more = "") {
  try {
    f();
    ADD_FAILURE() << "no InputError for " << field;
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), file) << e.what();
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_TRUE(contains(e.what(), file + ": " + field + ": expected")) << e.what();
    if (!more.empty()) {
      EXPECT_TRUE(contains(e.what(), more)) << e.what();
    }
  }
}

}  // namespace

// The smallest size ratio, size_max / size_min = 1, is accepted by the scene reader and by deposition;
// anything below it is refused by the reader naming the file and particles.size_max. size_min must be
// positive (reader), size_max at most a quarter of the chamber width (deposition): both sides of each.
TEST(ExtremeSizes, RatioOneAndTheQuarterWidthAreAcceptedAndAnythingBeyondIsRefused) {
  const std::string p = tiny_path();
  const auto tmpl = touching_templates();
  const double s = 0.3;
  Scene one = load_scene(p, {"particles.size_min=" + g17(s), "particles.size_max=" + g17(s)});
  EXPECT_NO_THROW(validate_deposit(one, tmpl));
  expect_input_error([&] { load_scene(p, {"particles.size_min=" + g17(s), "particles.size_max=" + g17(std::nextafter(s, 0.0))}); },
                     p, "particles.size_max", "at least particles.size_min");
  expect_input_error([&] { load_scene(p, {"particles.size_min=0"}); }, p, "particles.size_min");
  expect_input_error([&] { load_scene(p, {"particles.size_min=-0.25"}); }, p, "particles.size_min");
  // size_max: tiny's chamber is 8 m wide, so at most 2 m. The lift thickness must hold one particle.
  const double q = 8.0 / 4;
  // deposit.dt is lowered so that the size bound, not the step, is what is tested (the default settling
  // damping at this ratio, 8, lowers the step limit: see the next test).
  Scene at = load_scene(p, {"particles.size_max=" + g17(q), "deposit.lift_thickness=2.5", "deposit.dt=1e-5"});
  EXPECT_NO_THROW(validate_deposit(at, tmpl));
  Scene over = load_scene(p, {"particles.size_max=" + g17(std::nextafter(q, 3.0)), "deposit.lift_thickness=2.5", "deposit.dt=1e-5"});
  expect_input_error([&] { validate_deposit(over, tmpl); }, p, "particles.size_max", "at most a quarter of chamber.width (2 m)");
}

// The smallest size_min deposition accepts is where the critical step of the lightest particle it can draw
// (the closed form above, linear in the size) times the safety 0.25 reaches deposit.dt; below it the
// refusal names deposit.dt (the field to change; the message says "at size_min"). With settling damping
// off, Table 1's own dashpots give a damping ratio of at most 0.09 here, far below the 0.75 at which the
// damped-contact bound would take over from the safety fraction. There is no bound on the ratio as such:
// the largest accepted, size_max = a quarter of the width over that size_min, is 20 here (both sides).
TEST(ExtremeSizes, SmallestSizeMinIsSetByTheCriticalStepOfTheLightestParticle) {
  const std::string p = tiny_path();
  const auto tmpl = touching_templates();
  const double s_star = 0.1, dt = 0.25 * dt_crit_per_size() * s_star;
  EXPECT_NEAR(dt, 2.133e-5, 0.001e-5);  // the closed form by hand: 0.25 · 0.1 · 2/√(2·6.9e8/2640 · 10.515)
  const std::vector<std::string> base{"deposit.dt=" + g17(dt), "deposit.settle_damping_ratio=0",
                                      "particles.size_max=2", "deposit.lift_thickness=2.5"};
  auto with_min = [&](double smin) {
    std::vector<std::string> o = base;
    o.push_back("particles.size_min=" + g17(smin));
    return load_scene(p, o);
  };
  const Scene ok = with_min(s_star * (1 + 1e-6));
  EXPECT_NO_THROW(validate_deposit(ok, tmpl));
  EXPECT_NEAR(ok.particles.size_max / ok.particles.size_min, 20.0, 1e-4);
  const Scene small = with_min(s_star * (1 - 1e-6));
  expect_input_error([&] { validate_deposit(small, tmpl); }, p, "deposit.dt", "critical step");
  try {
    validate_deposit(small, tmpl);
  } catch (const InputError& e) {
    // The limit it names is the closed form's, 0.25 · dt_crit(size_min).
    EXPECT_TRUE(contains(e.what(), "at most " + num(0.25 * dt_crit_per_size() * s_star * (1 - 1e-6), "%.4g") + " s")) << e.what();
    EXPECT_TRUE(contains(e.what(), "safety 0.25")) << e.what();
  }
}

// With the default settling damping (h = 0.3) the size ratio R = size_max / size_min has an upper bound of
// its own: deposition gives every soil pair c = 2h√(k m_rep), m_rep the layer's mean element mass, which
// grows with E[s²] = size_min²(1 + R + R²)/3, while the lightest pair's reduced mass stays m_light/2 at
// size_min; the damping ratio ζ = h√(2 m_rep / m_light) = h√(2 ē (1 + R + R²) / (3 A_min)) (ē the mean
// element area, A_min the smallest template area, both at size 1) rises with R, and past ζ = 0.75 the
// damped-contact bound 0.5(√(1 + ζ²) − ζ) · dt_crit takes over from 0.25 · dt_crit. At tiny's
// deposit.dt = 5e-5 s and size_min = 0.25 m the largest accepted ratio is where that bound meets dt:
// R* = 4.177 (ζ* = 0.832); both sides of it, the refusal naming deposit.dt and the damped-contact bound.
TEST(ExtremeSizes, LargestRatioIsSetByTheSettlingDampingOfTheLightestPair) {
  const std::string p = tiny_path();
  const auto tmpl = touching_templates();
  const Scene base = load_scene(p);
  const double smin = base.particles.size_min, dt = base.deposit.dt, h = base.deposit.settle_damping_ratio;
  ASSERT_EQ(smin, 0.25);
  ASSERT_EQ(dt, 5e-5);
  ASSERT_EQ(h, 0.3);
  double e_mean = 0, a_min = 1e300;
  for (const TwoDiscTemplate& q : tmpl) {
    const double a = M_PI * (q.radius[0] * q.radius[0] + q.radius[1] * q.radius[1]);  // touching: union = sum
    e_mean += 0.5 * a / static_cast<double>(tmpl.size());
    a_min = std::min(a_min, a);
  }
  const double qd = 2 * dt / (dt_crit_per_size() * smin);  // √(1 + ζ²) − ζ at the limit
  const double zeta = (1 - qd * qd) / (2 * qd);
  const double S = 3 * a_min * zeta * zeta / (2 * e_mean * h * h);  // 1 + R + R²
  const double R = (-1 + std::sqrt(4 * S - 3)) / 2;
  EXPECT_NEAR(zeta, 0.832, 1e-3);
  EXPECT_NEAR(R, 4.177, 1e-3);
  const Scene in = load_scene(p, {"particles.size_max=" + g17(R * smin * (1 - 1e-6))});
  EXPECT_NO_THROW(validate_deposit(in, tmpl));
  const Scene out = load_scene(p, {"particles.size_max=" + g17(R * smin * (1 + 1e-6))});
  expect_input_error([&] { validate_deposit(out, tmpl); }, p, "deposit.dt", "damped-contact bound");
}
