// Deposition (core/model/deposit.hpp) on the tiny scale: the bed is settled by the stated criterion, its
// porosity, thicknesses, top and materials are what the scene asks for, nothing escaped the chamber, and
// the bed is the same bits on 1 and 2 threads and after a resume from the state left by a lift.
// One bed is built once for the suite (about 5 s on one core) and compared against two more builds.
#include <gtest/gtest.h>
#include <omp.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "core/io/checkpoint.hpp"
#include "core/model/deposit.hpp"
#include "core/io/shapes_io.hpp"
#include "core/engine/engine.hpp"
#include "core/base/error.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

namespace pilebed {
namespace {

std::string scale_path(const std::string& name) {
  return std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/" + name + ".json";
}

std::filesystem::path scratch_dir() {
  static const std::filesystem::path d = [] {
    auto p = std::filesystem::temp_directory_path() / ("pilebed_test_deposit_" + std::to_string(::getpid()));
    std::filesystem::create_directories(p);
    return p;
  }();
  return d;
}

// Removes the scratch folder when the test program ends.
class ScratchCleanup : public ::testing::Environment {
 public:
  void TearDown() override {
    std::error_code ec;
    std::filesystem::remove_all(scratch_dir(), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kScratchCleanup = ::testing::AddGlobalTestEnvironment(new ScratchCleanup);

template <class T>
bool same_bits(const T& a, const T& b) {
  return std::memcmp(&a, &b, sizeof(T)) == 0;
}

// Bit-for-bit equality of two worlds in stable-id order (slots may differ: a restored world starts in
// id order, a running one in its last re-sort's order).
void expect_same_world(const World& a, const World& b) {
  ASSERT_EQ(a.n_bodies(), b.n_bodies());
  ASSERT_EQ(a.n_elements(), b.n_elements());
  EXPECT_EQ(a.step, b.step);
  EXPECT_TRUE(same_bits(a.time, b.time));
  int bad = 0;
  std::string first;
  auto check = [&](bool ok, const std::string& what) {
    if (!ok && bad++ == 0) first = what;
  };
  for (std::size_t id = 0; id < a.body_slot.size(); ++id) {
    const int sa = a.body_slot[id], sb = b.body_slot[id];
    const std::string at = " of body " + std::to_string(id);
    check(same_bits(a.bx[sa], b.bx[sb]) && same_bits(a.by[sa], b.by[sb]), "position" + at);
    check(same_bits(a.bth[sa], b.bth[sb]) && same_bits(a.bc[sa], b.bc[sb]) && same_bits(a.bs[sa], b.bs[sb]), "angle" + at);
    check(same_bits(a.bvx[sa], b.bvx[sb]) && same_bits(a.bvy[sa], b.bvy[sb]) && same_bits(a.bw[sa], b.bw[sb]),
          "velocity" + at);
    check(same_bits(a.bfx[sa], b.bfx[sb]) && same_bits(a.bfy[sa], b.bfy[sb]) && same_bits(a.btq[sa], b.btq[sb]),
          "force" + at);
    check(same_bits(a.bm[sa], b.bm[sb]) && same_bits(a.bI[sa], b.bI[sb]) && a.bkind[sa] == b.bkind[sb], "mass" + at);
  }
  const std::vector<ContactRecord> ca = a.contact_records(), cb = b.contact_records();
  ASSERT_EQ(ca.size(), cb.size());
  for (std::size_t k = 0; k < ca.size(); ++k) {
    const ContactRecord &x = ca[k], &y = cb[k];
    check(x.key == y.key && same_bits(x.fs, y.fs) && same_bits(x.fx, y.fx) && same_bits(x.fy, y.fy) &&
              same_bits(x.d_visc, y.d_visc) && same_bits(x.d_fric, y.d_fric),
          "contact " + std::to_string(x.key));
  }
  check(same_bits(a.ledger.e_pot, b.ledger.e_pot) && same_bits(a.ledger.e_pot0, b.ledger.e_pot0) &&
            same_bits(a.ledger.d_visc, b.ledger.d_visc) && same_bits(a.ledger.err_abs, b.ledger.err_abs),
        "ledger");
  check(a.pair_table.size() == b.pair_table.size() &&
            std::memcmp(a.pair_table.data(), b.pair_table.data(), a.pair_table.size() * sizeof(ContactParams)) == 0,
        "pair table");
  EXPECT_EQ(bad, 0) << bad << " differences, the first in the " << first;
}

// The suite's bed: tiny scale, one thread, the state after lift 1 kept as a rolling checkpoint.
struct TinyBed {
  Scene scene;
  std::vector<TwoDiscTemplate> templates;
  BedReport report;
  World world;
  std::string after_lift1;  // checkpoint path
  std::vector<std::string> log;
  double wall_s = 0;  // wall time of deposit_bed
};

const TinyBed& tiny_bed() {
  static const TinyBed bed = [] {
    TinyBed t;
    t.scene = load_scene(scale_path("tiny"));
    t.templates = deposit_templates("");
    t.after_lift1 = (scratch_dir() / "bed.partial.h5").string();
    const int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    DepositHooks h;
    h.log = [&t](const std::string& l) { t.log.push_back(l); };
    h.lift_done = [&t](const World& w, const nlohmann::json& state) {
      if (state.at("lifts_done").get<int>() != 1) return;
      Provenance p = make_provenance("deposit", t.scene.digest, "", t.scene.seed);
      p.partial = true;
      StageState st;
      st.meta["deposit"] = state;
      write_checkpoint(t.after_lift1, w, p, st);
    };
    const auto t0 = std::chrono::steady_clock::now();
    t.world = deposit_bed(t.scene, t.templates, t.scene.seed, &t.report, h);
    t.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    omp_set_num_threads(threads);
    return t;
  }();
  return bed;
}

TEST(DepositTiny, SettledByTheStatedCriterion) {
  const TinyBed& t = tiny_bed();
  const DepositSpec& dp = t.scene.deposit;
  ASSERT_GE(t.report.lifts.size(), 3u);  // two bearing lifts, one surface lift, the final settle
  for (const LiftReport& l : t.report.lifts) {
    EXPECT_LT(l.settled.unbalanced, dp.max_unbalanced) << "lift " << l.index;
    EXPECT_LT(l.settled.mean_speed, dp.max_mean_speed) << "lift " << l.index;
    EXPECT_GE(l.time_s, l.min_time_s) << "lift " << l.index;
    EXPECT_LE(l.time_s, dp.max_time_per_lift + 0.01) << "lift " << l.index;
  }
  EXPECT_EQ(t.report.lifts.back().layer, "final");
  EXPECT_GE(t.report.lifts.back().time_s, dp.final_settle_time);
  // The returned state itself meets the criterion (its forces re-evaluated with the scene's dashpots:
  // they differ from the settling ones by c·v, negligible at these speeds).
  const SettleMeasure m = measure_settle(t.world, static_cast<std::int64_t>(t.world.n_bodies()));
  EXPECT_LT(m.unbalanced, dp.max_unbalanced);
  EXPECT_LT(m.mean_speed, dp.max_mean_speed);
  EXPECT_GT(m.force_contacts, 0);
  // And the bed leaves with the scene's own pair table.
  const MaterialTable table = scene_material_table(t.scene);
  ASSERT_EQ(t.world.pair_table.size(), table.pair_array().size());
  for (std::size_t k = 0; k < table.pair_array().size(); ++k) {
    EXPECT_EQ(t.world.pair_table[k].cn, table.pair_array()[k].cn);
    EXPECT_EQ(t.world.pair_table[k].kn, table.pair_array()[k].kn);
  }
  EXPECT_TRUE(t.world.ledger_set);
  // The deposition's ledger (lifts rebased, the trim, kinetic damping, the settling dashpots) closes to
  // second order in dt: 0.046% here, 0.012% at dt/2 (workflows/validation/deposit_ledger/); the bound
  // keeps a factor two. Dashpots booked at one end of each drift gave 1.2%.
  EXPECT_LT(t.world.ledger.err_rel, 1e-3);
}

// The world's phase timers cover the whole deposition, lift trims included (a trim builds a new World:
// were its timers not carried over, only the last lift's steps would be counted). The steps are most of
// a deposition's wall time; placing, trimming and measuring are the rest.
TEST(DepositTiny, PhaseTimersCoverEveryLift) {
  const TinyBed& t = tiny_bed();
  const StepTimes& s = t.world.times;
  const double stepped = s.neighbour + s.forces + s.integrate + s.guards;
  EXPECT_GT(stepped, 0.6 * t.wall_s) << "phases " << stepped << " s of " << t.wall_s << " s";
  EXPECT_LE(stepped, t.wall_s);
}

TEST(DepositTiny, PorosityInA2DClumpRange) {
  const BedReport& r = tiny_bed().report;
  for (const LayerReport* L : {&r.bearing, &r.surface}) {
    EXPECT_GT(L->porosity, 0.12) << L->layer;
    EXPECT_LT(L->porosity, 0.30) << L->layer;
    EXPECT_GT(L->coordination, 2.5) << L->layer;  // a jammed frictional 2D packing: between 3 and 4
    EXPECT_LT(L->coordination, 6.0) << L->layer;
  }
  ASSERT_TRUE(std::isfinite(r.bearing.porosity_interior));
  EXPECT_GT(r.bearing.porosity_interior, 0.12);
  EXPECT_LT(r.bearing.porosity_interior, 0.30);
}

TEST(DepositTiny, ThicknessesAndTrimmedTopWithinAParticle) {
  const TinyBed& t = tiny_bed();
  const BedReport& r = t.report;
  const double s = t.scene.particles.size_max;
  EXPECT_NEAR(r.bearing.thickness_m, t.scene.chamber.bearing_thickness, s);
  EXPECT_NEAR(r.surface.thickness_m, t.scene.chamber.surface_thickness, s);
  EXPECT_NEAR(r.surface_mean_y_m, r.surface_nominal_y_m, s);
  EXPECT_NEAR(r.interface_y_m, r.interface_nominal_y_m, s);
  EXPECT_GT(r.trimmed, 0);
  EXPECT_DOUBLE_EQ(r.surface_nominal_y_m,
                   t.scene.chamber.boundary_radius + t.scene.chamber.bearing_thickness + t.scene.chamber.surface_thickness);
  // Trimmed: no centroid above the nominal surface (the final settle only lets the bed sink).
  const World& w = t.world;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    EXPECT_LE(w.by[b], r.surface_nominal_y_m + 0.01) << "body " << w.bid[b];
  }
}

TEST(DepositTiny, LayersCarryTheirMaterialsAndDensities) {
  const TinyBed& t = tiny_bed();
  const BedReport& r = t.report;
  const World& w = t.world;
  const MaterialTable table = scene_material_table(t.scene);
  EXPECT_EQ(r.material_bearing, table.id("bearing_layer"));
  EXPECT_EQ(r.material_surface, table.id("surface_layer"));
  EXPECT_EQ(r.bearing.density_kg_m3, 2640);
  EXPECT_EQ(r.surface.density_kg_m3, 8000);
  std::int64_t nb = 0, ns = 0;
  double ymax_bearing = -1e9, ymin_surface = 1e9;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    const int k0 = w.belem0[b];
    if (w.bkind[b] != BodyKind::Dynamic) {
      EXPECT_EQ(w.bkind[b], BodyKind::Fixed);
      EXPECT_EQ(w.el[k0].mat, r.material_boundary);
      EXPECT_EQ(w.el[k0].r, t.scene.chamber.boundary_radius);
      continue;
    }
    ASSERT_EQ(w.belemn[b], 2);
    const int mat = w.el[k0].mat;
    EXPECT_EQ(w.el[k0 + 1].mat, mat);
    // Union mass convention: mass = density × union area of the two discs.
    const double area = two_disc_union(Eigen::Vector2d(w.el[k0].x, w.el[k0].y), w.el[k0].r,
                                       Eigen::Vector2d(w.el[k0 + 1].x, w.el[k0 + 1].y), w.el[k0 + 1].r).area;
    const double rho = mat == r.material_bearing ? 2640.0 : 8000.0;
    EXPECT_NEAR(w.bm[b] / area, rho, 1e-9 * rho) << "body " << w.bid[b];
    if (mat == r.material_bearing) {
      ++nb;
      ymax_bearing = std::max(ymax_bearing, w.by[b]);
    } else {
      EXPECT_EQ(mat, r.material_surface);
      ++ns;
      ymin_surface = std::min(ymin_surface, w.by[b]);
    }
  }
  EXPECT_EQ(nb, r.bearing.particles);
  EXPECT_EQ(ns, r.surface.particles);
  // Bearing below, surface above: the two meet within a particle size of the interface.
  const double s = t.scene.particles.size_max;
  EXPECT_LT(ymax_bearing, r.interface_nominal_y_m + s);
  EXPECT_GT(ymin_surface, r.interface_nominal_y_m - 2 * s);
  // The report a later stage reads.
  const nlohmann::json j = to_json(r);
  EXPECT_EQ(j["chamber"]["width_m"].get<double>(), t.scene.chamber.width);
  EXPECT_EQ(j["material_ids"]["bearing_layer"].get<int>(), r.material_bearing);
  EXPECT_EQ(j["surface_nominal_y_m"].get<double>(), r.surface_nominal_y_m);
  EXPECT_EQ(j["bearing"]["particles"].get<std::int64_t>() + j["surface"]["particles"].get<std::int64_t>(), r.particles);
}

TEST(DepositTiny, NoParticleOutsideTheChamber) {
  const TinyBed& t = tiny_bed();
  const World& w = t.world;
  const double W = t.scene.chamber.width, rb = t.scene.chamber.boundary_radius;
  std::vector<int> boundary;
  for (std::size_t k = 0; k < w.n_elements(); ++k)
    if (w.bkind[w.ebody[k]] != BodyKind::Dynamic) boundary.push_back(static_cast<int>(k));
  for (std::size_t k = 0; k < w.n_elements(); ++k) {
    if (w.bkind[w.ebody[k]] != BodyKind::Dynamic) continue;
    const ElemHot& e = w.el[k];
    // Inside the lines of boundary-circle centres (a small element may sit in the cusp between two
    // circles, its edge past x = 0, its centre never past x = -r_b) ...
    EXPECT_GT(e.x, -rb) << "element " << w.eid[k];
    EXPECT_LT(e.x, W + rb) << "element " << w.eid[k];
    EXPECT_GT(e.y, 0) << "element " << w.eid[k];
    EXPECT_LT(e.y, t.report.wall_top_y_m) << "element " << w.eid[k];
    // ... and pressed into no boundary circle by more than a contact overlap: under the full bed the
    // soft boundary springs (k/10) take ~3 mm, 2% of the smaller radius; 10% would be a particle on
    // its way through (the engine stops a run at 20%).
    for (int q : boundary) {
      const double d = std::hypot(w.el[q].x - e.x, w.el[q].y - e.y);
      EXPECT_GT(d, w.el[q].r + e.r - 0.1 * std::min(e.r, w.el[q].r))
          << "element " << w.eid[k] << " in boundary element " << w.eid[q];
    }
  }
}

// A smaller chamber than tiny (two bearing lifts, one surface lift, trim and final settle all the same):
// two threads on two shared cores can be several times slower than one when the machine is busy.
Scene mini_scene(const Scene& tiny) {
  return scene_from_json(tiny.canonical, "tiny (mini)",
                         {"chamber.width=3.0", "chamber.bearing_thickness=1.5", "chamber.surface_thickness=0.5",
                          "deposit.lift_thickness=0.75"});
}

TEST(DepositTiny, SameBitsOnOneAndTwoThreads) {
  const TinyBed& t = tiny_bed();
  const Scene s = mini_scene(t.scene);
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  BedReport r1, r2;
  const World w1 = deposit_bed(s, t.templates, s.seed, &r1);
  omp_set_num_threads(2);
  const World w2 = deposit_bed(s, t.templates, s.seed, &r2);
  omp_set_num_threads(threads);
  ASSERT_GE(r1.lifts.size(), 4u);
  expect_same_world(w1, w2);
}

TEST(DepositTiny, ResumeAfterALiftGivesTheSameBits) {
  const TinyBed& t = tiny_bed();
  ASSERT_TRUE(std::filesystem::exists(t.after_lift1));
  Checkpoint c = read_checkpoint(t.after_lift1, "deposit", /*allow_partial=*/true);
  ASSERT_TRUE(c.state.meta.contains("deposit"));
  EXPECT_EQ(c.state.meta["deposit"]["lifts_done"].get<int>(), 1);
  DepositResume from{std::move(c.world), c.state.meta["deposit"]};
  BedReport r;
  const World w = deposit_bed(t.scene, t.templates, t.scene.seed, &r, DepositHooks{}, &from);
  expect_same_world(t.world, w);
  EXPECT_EQ(r.steps, t.report.steps);
  EXPECT_EQ(to_json(r).dump(), to_json(t.report).dump());
}

TEST(DepositTiny, ADifferentSeedGivesADifferentBed) {
  const TinyBed& t = tiny_bed();
  // Only one lift: enough to see the draws change, and cheap.
  Scene s = scene_from_json(t.scene.canonical, "tiny", {"chamber.width=3.0", "chamber.bearing_thickness=0.75",
                                                        "chamber.surface_thickness=0", "deposit.lift_thickness=0.75"});
  const World a = deposit_bed(s, t.templates, 1), b = deposit_bed(s, t.templates, 2);
  EXPECT_FALSE(a.n_bodies() == b.n_bodies() && same_bits(a.bx.back(), b.bx.back()));
}

TEST(DepositTiny, ElementSumMassConvention) {
  const TinyBed& t = tiny_bed();
  const Scene s = scene_from_json(t.scene.canonical, "tiny", {"chamber.width=3.0", "chamber.bearing_thickness=0.75",
                                                              "chamber.surface_thickness=0", "deposit.lift_thickness=0.75",
                                                              "particles.mass_convention=element_sum"});
  BedReport r;
  const World w = deposit_bed(s, t.templates, s.seed, &r);
  EXPECT_EQ(r.mass_convention, "element_sum");
  int n = 0;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    const int k0 = w.belem0[b];
    const double a = std::numbers::pi * (w.el[k0].r * w.el[k0].r + w.el[k0 + 1].r * w.el[k0 + 1].r);
    EXPECT_NEAR(w.bm[b], 2640 * a, 1e-9 * w.bm[b]);
    // The body's centroid is the element-sum centroid: the area-weighted mean of the element centres.
    const double gx = (w.el[k0].r * w.el[k0].r * w.el[k0].x + w.el[k0 + 1].r * w.el[k0 + 1].r * w.el[k0 + 1].x) /
                      (w.el[k0].r * w.el[k0].r + w.el[k0 + 1].r * w.el[k0 + 1].r);
    EXPECT_NEAR(w.bx[b], gx, 1e-9);
    ++n;
  }
  EXPECT_GT(n, 10);
}

// ---- bad input ------------------------------------------------------------------------------------------

std::string write_file(const std::string& name, const std::string& text) {
  const std::string p = (scratch_dir() / name).string();
  std::ofstream(p) << text;
  return p;
}

// Runs f, expects an InputError whose message names every string in `names`.
template <class F>
void expect_input_error(F f, std::initializer_list<std::string> names) {
  try {
    f();
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    for (const std::string& n : names) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  }
}

TEST(DepositInput, NegativeSizeIsRefused) {
  const std::string p = write_file("neg.json", R"({"particles": {"size_min": -0.1, "size_max": 0.2}})");
  expect_input_error([&] { load_scene(p); }, {p, "particles.size_min"});
}

TEST(DepositInput, SizeMaxBelowSizeMinIsRefused) {
  const std::string p = write_file("inverted.json", R"({"particles": {"size_min": 0.3, "size_max": 0.2}})");
  expect_input_error([&] { load_scene(p); }, {p, "particles.size_max"});
}

TEST(DepositInput, UnknownSceneKeyIsRefused) {
  const std::string p = write_file("typo.json", R"({"deposit": {"lift_thicknes": 2.0}})");
  expect_input_error([&] { load_scene(p); }, {p, "deposit.lift_thicknes"});
}

TEST(DepositInput, AShapesFileThatIsNotOneIsRefused) {
  const std::string text = write_file("shapes.h5", "grain,x,y\n0,0,0\n");
  expect_input_error([&] { deposit_templates(text); }, {text, "file"});
  // An HDF5 file of the wrong kind: a checkpoint.
  const TinyBed& t = tiny_bed();
  expect_input_error([&] { deposit_templates(t.after_lift1); }, {t.after_lift1, "file_type"});
  const std::string missing = (scratch_dir() / "no_such_shapes.h5").string();
  expect_input_error([&] { deposit_templates(missing); }, {missing});
}

TEST(DepositInput, BadTemplatesAreRefusedByField) {
  std::vector<TwoDiscTemplate> t(2);
  t[0].offset = {Eigen::Vector2d(-0.2, 0), Eigen::Vector2d(0.3, 0)};
  t[0].radius = {0.3, 0.2};  // extent 0.5 + 0.5 = 1
  t[1] = t[0];
  EXPECT_NO_THROW(check_templates(t, "shapes.h5"));
  t[1].radius[1] = 0;
  expect_input_error([&] { check_templates(t, "shapes.h5"); }, {"shapes.h5", "templates[1].radius[1]"});
  t[1] = t[0];
  t[1].offset[1].x() = 0.5;  // extent 1.2
  expect_input_error([&] { check_templates(t, "shapes.h5"); }, {"shapes.h5", "templates[1]", "extent"});
  expect_input_error([&] { check_templates({}, "shapes.h5"); }, {"shapes.h5", "templates"});
}

TEST(DepositInput, TimeStepAboveCriticalIsRefusedBeforeAnyWork) {
  const TinyBed& t = tiny_bed();
  const std::string p = write_file("bigdt.json", R"({"particles": {"size_min": 0.25, "size_max": 0.4},
      "chamber": {"width": 6, "bearing_thickness": 3, "surface_thickness": 1}, "deposit": {"dt": 1e-3}})");
  const Scene s = load_scene(p);
  expect_input_error([&] { validate_deposit(s, t.templates); }, {p, "deposit.dt", "critical step"});
  expect_input_error([&] { deposit_bed(s, t.templates, 1); }, {p, "deposit.dt"});
}

TEST(DepositInput, EmptyMaterialsMeanTable1AsPublished) {
  const Scene s = default_scene();
  ASSERT_TRUE(s.materials.is_object() && s.materials.empty());
  const MaterialTable a = scene_material_table(s), b = make_table1(MaterialSource::AsPublished);
  ASSERT_EQ(a.size(), b.size());
  for (int m = 0; m < a.size(); ++m) EXPECT_EQ(a.material(m).name, b.material(m).name);
  EXPECT_EQ(0, std::memcmp(a.pair_array().data(), b.pair_array().data(), a.pair_array().size() * sizeof(ContactParams)));
  const Scene d = scene_from_json(nlohmann::json{{"materials", {{"source", "derived"}}}}, "derived.json");
  EXPECT_EQ(scene_material_table(d).material("bearing_layer").name, "bearing_layer");
  const Scene bad = scene_from_json(nlohmann::json{{"materials", {{"source", "published"}}}}, "bad.json");
  expect_input_error([&] { scene_material_table(bad); }, {"bad.json", "materials.source"});
}

// What installation reads from a bed: one documented key each, and the materials it runs with.
TEST(BedForPiles, SurfaceAndPileMaterialFromTheirKeys) {
  const nlohmann::json bed = {{"surface_y", 20.12}, {"material_ids", {{"pile", 3}}}, {"surface_height", 99.0}};
  EXPECT_EQ(bed_surface_y(bed, "bed.h5"), 20.12);
  EXPECT_EQ(bed_pile_material(bed, "bed.h5"), 3);
  expect_input_error([&] { bed_surface_y(nlohmann::json{{"surface_height", 20.0}}, "bed.h5"); },
                     {"bed.h5", "bed.surface_y"});
  expect_input_error([&] { bed_pile_material(nlohmann::json{{"materials", {{"pile", 3}}}}, "bed.h5"); },
                     {"bed.h5", "bed.material_ids.pile"});
}

TEST(BedForPiles, TheSceneGovernsDashpotsAndPilePairsNotTheBedsSoil) {
  const Scene sc = default_scene();
  const MaterialTable t = scene_material_table(sc);
  const int pile = t.id("pile"), bearing = t.id("bearing_layer");
  const nlohmann::json bed = {{"surface_y", 1.0}, {"material_ids", {{"pile", pile}}}};
  auto world_with = [&](auto edit) {
    World w;
    std::vector<ContactParams> p = t.pair_array();
    edit(p);
    w.set_materials(t.size(), p);
    return w;
  };
  auto at = [&](int a, int b) { return static_cast<std::size_t>(a * t.size() + b); };
  std::vector<std::string> notes;
  // Settling dashpots (10x) and a different pile friction in the bed: the scene's table is taken whole.
  World w = world_with([&](std::vector<ContactParams>& p) {
    for (ContactParams& c : p) c.cn *= 10;
    p[at(bearing, pile)].mu = p[at(pile, bearing)].mu = 0.1;
  });
  EXPECT_EQ(resolve_pile_materials(w, sc, bed, "bed.h5", notes), pile);
  EXPECT_EQ(w.pair(bearing, pile).mu, t.pair(bearing, pile).mu);
  EXPECT_EQ(w.pair(bearing, bearing).cn, t.pair(bearing, bearing).cn);
  EXPECT_EQ(notes.size(), 2u);
  // Soil springs that are not the scene's: the bed's table is kept, with a warning.
  notes.clear();
  World v = world_with([&](std::vector<ContactParams>& p) { p[at(bearing, bearing)].kn *= 2; });
  const double kept = v.pair(bearing, bearing).kn;
  EXPECT_EQ(resolve_pile_materials(v, sc, bed, "bed.h5", notes), pile);
  EXPECT_EQ(v.pair(bearing, bearing).kn, kept);
  ASSERT_EQ(notes.size(), 1u);
  EXPECT_NE(notes[0].find("warning"), std::string::npos);
  // A pile id outside the bed's table is an input error naming the key.
  World u = world_with([](std::vector<ContactParams>&) {});
  expect_input_error([&] { resolve_pile_materials(u, sc, {{"surface_y", 1.0}, {"material_ids", {{"pile", 9}}}}, "bed.h5", notes); },
                     {"bed.h5", "bed.material_ids.pile"});
}

}  // namespace
}  // namespace pilebed
