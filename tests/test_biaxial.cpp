// The virtual biaxial test (core/phases/biaxial.hpp): a regular packing against its closed form, the walls'
// stresses against the contacts' (Love–Weber), the servo, the ledger, the trend with interparticle friction
// and with strain rate, and the refusals of bad input.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <random>
#include <string>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/measure/biaxial_measure.hpp"
#include "core/model/biaxial_sample.hpp"
#include "core/phases/biaxial.hpp"
#include "core/io/shapes_io.hpp"
#include "core/measure/pile_forces.hpp"
#include "core/model/deposit.hpp"
#include "tests/scenes.hpp"

namespace {

using namespace pilebed;
using namespace pilebed::testing;

constexpr double kRho = 2650;
constexpr double kDeg = 180.0 / std::numbers::pi;

// The contact law of the tests: k_n chosen so that sigma3 = 100 kPa presses a contact about 0.1% of a radius,
// k_s = k_n / 4, dashpots at a damping ratio of about 0.3 for the disc pair.
ContactParams test_law(double r, double mu) {
  const double kn = 1e8, m = disc_mass(r, kRho);
  const double cn = 2 * 0.3 * std::sqrt(0.5 * m * kn);
  return law(kn, 0.25 * kn, cn, 0.25 * cn, mu);
}

struct Trial {
  World w;
  BiaxialWalls walls;
  BiaxialSpec spec;
  BiaxialPlan plan;
  StageState st;
  double d50 = 0;
};

// Runs the phase as the run loop does: the hook after every servo_every steps. On one thread: the answer
// does not depend on the count (the engine's tests hold that), and a few hundred discs on two threads of a
// shared machine spend their time at the barriers.
void run_test(Trial& t) {
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const Phase ph = begin_biaxial(t.w, t.st, t.walls, t.spec, t.plan, t.d50, kRho);
  const std::int64_t k = t.plan.servo_every;
  for (std::int64_t done = 0; done < ph.steps; done += k) {
    advance(t.w, k);
    ph.after_step(t.w, t.st);
  }
  omp_set_num_threads(threads);
}

void set_up(Trial& t, double mu_wall, double dt) {
  const int wm = add_wall_material(t.w, 0, mu_wall);
  double rmin = 1e300;
  for (const ElemHot& e : t.w.el) rmin = std::min(rmin, e.r);
  t.walls = enclose_sample(t.w, wm, 0.5 * rmin);
  t.plan = plan_biaxial(t.w, t.walls, t.spec, t.d50, kRho, dt, "test scene");
}

// A lattice of clumps is far looser than a bed: it is first pressed to sigma3 by walls forty times faster
// than the test's (a consolidation alone), then tested as a bed's sample would be, from rest.
void precompact(Trial& t, double dt) {
  Trial fast = t;
  fast.spec.strain_rate = 40 * t.plan.strain_rate;
  fast.spec.allow_fast = true;
  fast.spec.consolidation_time = 0.5;
  fast.spec.axial_strain = 2 * fast.spec.ramp_strain;
  fast.plan = plan_biaxial(fast.w, fast.walls, fast.spec, fast.d50, kRho, dt, "test scene");
  fast.plan.shear_steps = 0;
  const Phase ph = begin_biaxial(fast.w, fast.st, fast.walls, fast.spec, fast.plan, fast.d50, kRho);
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  for (std::int64_t done = 0; done + fast.plan.servo_every < ph.steps; done += fast.plan.servo_every) {
    advance(fast.w, fast.plan.servo_every);
    ph.after_step(fast.w, fast.st);
  }
  omp_set_num_threads(threads);
  for (std::size_t b = 0; b < fast.w.n_bodies(); ++b) fast.w.bvx[b] = fast.w.bvy[b] = fast.w.bw[b] = 0;
  t.w = std::move(fast.w);
  t.plan = plan_biaxial(t.w, t.walls, t.spec, t.d50, kRho, dt, "test scene");
}

// A hexagonal packing of equal discs in horizontal rows (contacts at 0° and ±60°), touching.
Trial hexagonal(int nx, int ny, double r, double mu) {
  Trial t;
  t.w = one_material(test_law(r, mu), 1e-5);
  t.w.params.gy = 0;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) add_disc(t.w, r + 2 * r * i + (j % 2 ? r : 0), r + std::sqrt(3.0) * r * j, r, kRho);
  t.w.sync_elements();
  t.d50 = 2 * r;
  return t;
}

// A random packing of two-disc clumps (as the beds are made of): each lattice site of a hexagonal lattice of
// spacing 2r holds a clump of two equal discs of radius 0.5–0.6 r whose centres are 0.8 of a radius apart
// (at most 1.68 r long: no two sites overlap), turned at random.
Trial random_packing(int nx, int ny, double r, double mu, unsigned seed = 3) {
  Trial t;
  t.w = one_material(test_law(0.55 * r, mu), 1e-4);
  t.w.params.gy = 0;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ur(0.5 * r, 0.6 * r), ang(0, std::numbers::pi);
  double sum = 0;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double re = ur(rng);
      add_pair_clump(t.w, r + 2 * r * i + (j % 2 ? r : 0), r + std::sqrt(3.0) * r * j, ang(rng), re, 0.8 * re, kRho);
      sum += 2.8 * re;
    }
  t.w.sync_elements();
  t.d50 = sum / (nx * ny);
  return t;
}

double peak_ratio(const StageState& st) {
  const auto& s1 = st.series.at("s1");
  const auto& s3 = st.series.at("s3");
  double best = 0;
  for (std::size_t i = 0; i < s1.size(); ++i) best = std::max(best, s1[i] / s3[i]);
  return best;
}

// Rowe's regular packing: discs in horizontal rows slide at the ±60° contacts when the horizontal ones have
// let go, at σ1/σ3 = tan θ tan(θ + φ_μ), θ = 60°, tan φ_μ = μ (3 when frictionless). The walls see it.
TEST(Biaxial, AHexagonalPackingSlipsAtTheClosedFormStressRatio) {
  for (double mu : {0.0, 0.2}) {
    Trial t = hexagonal(24, 24, 0.05, mu);
    t.spec.sigma3 = 1e5;
    t.spec.axial_strain = 0.006;
    t.spec.record_every = 1e-4;
    t.spec.consolidation_time = 0.3;
    t.spec.inertial_number = 1e-4;  // a lattice collapses at once when it slips: slowly, or the walls read its inertia
    set_up(t, 0.0, 5e-5);
    run_test(t);
    const double theta = std::numbers::pi / 3, expected = std::tan(theta) * std::tan(theta + std::atan(mu));
    EXPECT_NEAR(peak_ratio(t.st), expected, 0.05 * expected) << "mu " << mu;
    if (std::getenv("PILEBED_BIAXIAL_DUMP")) std::printf("hex mu %g peak %g closed form %g\n", mu, peak_ratio(t.st), expected);
  }
}

// One test on a random packing, shared by the checks below.
const Trial& random_test() {
  static const Trial t = [] {
    Trial x = random_packing(20, 40, 0.05, 0.5);
    x.spec.sigma3 = 1e5;
    x.spec.axial_strain = 0.08;
    x.spec.record_every = 0.002;
    x.spec.consolidation_time = 1.0;
    set_up(x, 0.0, 5e-5);
    precompact(x, 5e-5);
    run_test(x);
    return x;
  }();
  return t;
}

// In a quasi-static test the two measures of the stress agree (they differ by the sample's inertia), at
// every record; the side walls' servo holds sigma3; the ledger closes as in every stage.
TEST(Biaxial, WallStressesEqualTheLoveWeberAverageAtEveryRecord) {
  const Trial& t = random_test();
  const auto& d = t.st.series.at("stress_diff");
  if (std::getenv("PILEBED_BIAXIAL_DUMP"))
    for (std::size_t i = 0; i < d.size(); ++i)
      std::printf("%zu ea %.4f ev %.4f s1 %.4g s3 %.4g servo %.4f diff %.4f unb %.3g I %.2g\n", i, t.st.series.at("eps_a")[i],
                  t.st.series.at("eps_v")[i], t.st.series.at("s1")[i], t.st.series.at("s3")[i], t.st.series.at("servo_err")[i], d[i],
                  t.st.series.at("unbalanced")[i], t.st.series.at("inertial_number")[i]);
  ASSERT_GT(d.size(), 20u);
  for (std::size_t i = 0; i < d.size(); ++i) EXPECT_LT(d[i], 0.02) << "record " << i;
  const auto& ii = t.st.series.at("inertial_number");
  for (double v : ii) EXPECT_LE(v, t.spec.max_inertial_number);
}

// The interval means of σ3 on this sample of 800 clumps: within 1% on average over the shear, within 2% at
// every record (measured 0.34% and 1.27%: a small sample's slips move the side walls' stress by about 1%).
TEST(Biaxial, TheServoHoldsSigma3WhileShearing) {
  const Trial& t = random_test();
  const auto& e = t.st.series.at("servo_err");
  double sum = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    EXPECT_LT(std::fabs(e[i]), 0.02) << "record " << i;
    sum += std::fabs(e[i]);
  }
  EXPECT_LT(sum / static_cast<double>(e.size()), 0.01);
  // ... while the platens' stress rises well above it: the test sheared.
  const auto& s1 = t.st.series.at("s1");
  EXPECT_GT(*std::max_element(s1.begin(), s1.end()), 1.5 * t.spec.sigma3);
}

TEST(Biaxial, TheLedgerClosesOverTheTest) {
  Trial t = random_test();
  const Ledger& L = evaluate_ledger(t.w);
  const double turnover = std::fabs(L.w_bnd) + L.d_visc + L.d_fric;
  ASSERT_GT(turnover, 0);
  EXPECT_LT(std::fabs(L.err_abs) / turnover, 1e-3) << "error " << L.err_abs << " J of " << turnover << " J";
}

double phi_peak(double mu, double rate_factor = 1.0) {
  Trial t = random_packing(16, 32, 0.05, mu);
  t.spec.sigma3 = 1e5;
  t.spec.axial_strain = 0.06;
  t.spec.record_every = 0.002;
  t.spec.consolidation_time = 1.0;
  t.spec.inertial_number = 5e-4 * rate_factor;
  set_up(t, 0.0, 5e-5);
  precompact(t, 5e-5);
  run_test(t);
  const StageState& s = t.st;
  return analyse_biaxial(s.series.at("eps_a"), s.series.at("eps_v"), s.series.at("s1"), s.series.at("s3")).phi_peak_deg;
}

// From μ = 0.1 to 0.3 and to 0.5 φ_peak rises by several degrees; between 0.3 and 0.5 it saturates (measured on
// this sample of 512 clumps: 17.6°, 26.5°, 24.2°; one small sample's φ_peak scatters by a few degrees), as
// 2D assemblies of round-element clumps do once sliding gives way to rolling.
TEST(Biaxial, FrictionAngleRisesWithInterparticleFriction) {
  const double a = phi_peak(0.1), b = phi_peak(0.3), c = phi_peak(0.5);
  if (std::getenv("PILEBED_BIAXIAL_DUMP")) std::printf("phi_peak at mu 0.1, 0.3, 0.5: %g %g %g\n", a, b, c);
  EXPECT_LT(a + 4, b) << a << " " << b;
  EXPECT_LT(a + 4, c) << a << " " << c;
  EXPECT_LT(std::fabs(c - b), 4.0) << b << " " << c;
}

// Halving the strain rate (I 5e-4 → 2.5e-4) moves φ_peak by less than the bound the measurement supports
// (results_schema/biaxial.md).
TEST(Biaxial, HalvingTheStrainRateMovesPhiPeakLittle) {
  const double a = phi_peak(0.3), b = phi_peak(0.3, 0.5);
  if (std::getenv("PILEBED_BIAXIAL_DUMP")) std::printf("phi_peak at mu 0.3, I 5e-4 and 2.5e-4: %g %g\n", a, b);
  EXPECT_LT(std::fabs(a - b), 1.0) << a << " " << b;
}

// Closed forms of the analysis itself: a curve with a known peak, dilatancy and secant modulus.
TEST(Biaxial, AnalysisOfAKnownCurve) {
  std::vector<double> ea, ev, s1, s3;
  const double phi = 35 / kDeg, R = (1 + std::sin(phi)) / (1 - std::sin(phi)), E = 50e6, s30 = 1e5;
  for (int i = 0; i <= 150; ++i) {
    const double e = 0.001 * i;
    ea.push_back(e);
    s3.push_back(s30);
    // linear to the peak ratio at 1% strain, then a drop to the ratio of 30°
    const double q = std::min(E * e, (R - 1) * s30);
    const double Rcv = (1 + std::sin(30 / kDeg)) / (1 - std::sin(30 / kDeg));
    s1.push_back(e <= 0.02 ? s30 + q : s30 * (Rcv + (R - Rcv) * std::exp(-(e - 0.02) / 0.01)));
    ev.push_back(e < 0.01 ? 0.2 * e : 0.2 * 0.01 - 0.4 * (e - 0.01));  // contraction, then dilation at slope -0.4
  }
  const BiaxialResult r = analyse_biaxial(ea, ev, s1, s3);
  EXPECT_NEAR(r.phi_peak_deg, 35.0, 1e-9);
  EXPECT_NEAR(r.phi_cv_deg, 30.0, 0.1);
  EXPECT_NEAR(r.psi_max_deg, std::asin(0.4 / 2.4) * kDeg, 1e-6);
  EXPECT_NEAR(r.e50, E, 1e-6 * E);
  const MohrCoulomb m = fit_mohr_coulomb({100e3, 375e3, 800e3}, {100e3 * 0.5 + 20e3, 375e3 * 0.5 + 20e3, 800e3 * 0.5 + 20e3});
  EXPECT_NEAR(m.phi_deg, 30.0, 1e-9);
  EXPECT_NEAR(m.c, 20e3 / std::cos(30 / kDeg), 1e-6);
}

// A strain rate whose inertial number at sigma3 exceeds the criterion is refused, naming the key, unless
// biaxial.allow_fast; so is an inertial number asked for above it.
TEST(Biaxial, ATooFastStrainRateIsRefusedUnlessAllowed) {
  Trial t = random_packing(8, 8, 0.05, 0.3);
  t.spec.strain_rate = 10.0;
  try {
    set_up(t, 0.0, 2e-5);
    FAIL() << "expected an input error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("biaxial.strain_rate"), std::string::npos) << e.what();
  }
  Trial u = random_packing(8, 8, 0.05, 0.3);
  u.spec.strain_rate = 10.0;
  u.spec.allow_fast = true;
  EXPECT_NO_THROW(set_up(u, 0.0, 2e-5));
  Trial v = random_packing(8, 8, 0.05, 0.3);
  v.spec.inertial_number = 2e-3;
  EXPECT_THROW(set_up(v, 0.0, 2e-5), InputError);
}

// A small bed (tiny's grains in a 3 m chamber: 2.4 m of bearing layer, 0.5 m of surface layer), deposited once.
struct SmallBed {
  Scene scene;
  World world;
  nlohmann::json meta;
  double d50 = 0;
};
const SmallBed& small_bed() {
  static const SmallBed b = [] {
    SmallBed x;
    x.scene = load_scene(std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/tiny.json",
                         {"chamber.width=3.0", "chamber.bearing_thickness=2.4", "chamber.surface_thickness=0.5",
                          "deposit.lift_thickness=1.2"});
    const int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    BedReport r;
    x.world = deposit_bed(x.scene, deposit_templates(""), x.scene.seed, &r);
    omp_set_num_threads(threads);
    x.meta = to_json(r);
    x.d50 = median_particle_size(x.world);
    return x;
  }();
  return b;
}

void expect_refused(const Scene& sc, const nlohmann::json& meta, const std::string& key) {
  const SmallBed& b = small_bed();
  try {
    cut_biaxial_sample(b.world, meta, sc, b.d50, "bed.h5", "scene.json");
    ADD_FAILURE() << "expected an input error naming " << key;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(key), std::string::npos) << e.what();
  }
}

// The cut keeps the layer's clumps inside the window, bit for bit; a sample larger than the layer, a depth
// outside it and a bed without the layer are refused naming the key.
TEST(Biaxial, TheCutKeepsTheBedsClumpsAndRefusesWhatDoesNotFit) {
  const SmallBed& b = small_bed();
  const Scene ok = scene_from_json(b.scene.canonical, "scene.json", {"biaxial.width_grains=4", "biaxial.height_grains=4"});
  const BiaxialSample s = cut_biaxial_sample(b.world, b.meta, ok, b.d50, "bed.h5", "scene.json");
  EXPECT_GE(s.grains, 16);
  // Every clump of the sample is a bed clump of the layer with the same pose, and inside the window.
  int matched = 0;
  for (std::size_t k = 0; k < s.world.n_bodies(); ++k) {
    if (s.world.bkind[k] != BodyKind::Dynamic) continue;
    EXPECT_GE(s.world.bx[k], s.window_x0);
    EXPECT_LT(s.world.bx[k], s.window_x1);
    for (std::size_t j = 0; j < b.world.n_bodies(); ++j)
      if (b.world.bx[j] == s.world.bx[k] && b.world.by[j] == s.world.by[k] && b.world.bth[j] == s.world.bth[k]) {
        EXPECT_EQ(b.world.el[b.world.belem0[j]].mat, s.material);
        ++matched;
        break;
      }
  }
  EXPECT_EQ(matched, s.grains);
  // The walls touch the outermost elements and press none.
  const PlatenForces f = measure_walls(s.world, s.walls);
  EXPECT_GT(f.width, 4 * 0.8 * b.d50);
  EXPECT_GT(f.height, 4 * 0.8 * b.d50);
  expect_refused(scene_from_json(b.scene.canonical, "scene.json", {"biaxial.width_grains=4", "biaxial.height_grains=60"}),
                 b.meta, "scene.json: biaxial.height_grains");
  expect_refused(scene_from_json(b.scene.canonical, "scene.json", {"biaxial.width_grains=60", "biaxial.height_grains=4"}),
                 b.meta, "scene.json: biaxial.width_grains");
  expect_refused(scene_from_json(b.scene.canonical, "scene.json",
                                 {"biaxial.width_grains=4", "biaxial.height_grains=4", "biaxial.depth=0.1"}),
                 b.meta, "scene.json: biaxial.depth");
  nlohmann::json no_surface = b.meta;
  no_surface["surface"]["particles"] = 0;
  expect_refused(scene_from_json(b.scene.canonical, "scene.json",
                                 {"biaxial.layer=surface", "biaxial.width_grains=4", "biaxial.height_grains=4"}),
                 no_surface, "bed.h5: /pilebed/stage/meta: bed.surface.particles");
  EXPECT_THROW(scene_from_json(b.scene.canonical, "scene.json", {"biaxial.sigma3=0"}), InputError);
  EXPECT_THROW(scene_from_json(b.scene.canonical, "scene.json", {"biaxial.sigma3=-1e5"}), InputError);
}

}  // namespace
