// Piles: layout geometry, wall roles, the tip-resistance decomposition on configurations with known
// answers, the frozen plug, and a short install → cure → load on a small bed (core/phases/piles.hpp).
#include <gtest/gtest.h>
#include <omp.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <tuple>

#include "core/io/checkpoint.hpp"
#include "core/engine/engine.hpp"
#include "core/base/error.hpp"
#include "core/phases/piles.hpp"
#include "core/phases/run_loop.hpp"

namespace pilebed {
namespace {

constexpr int kSoil = 0, kBoundary = 1, kPile = 2;

// These worlds hold tens to hundreds of bodies: one thread steps them fastest, and on shared cores
// a second thread mostly waits at barriers. Results do not depend on it (SameNumbersOnOneAndTwoThreads).
struct Threads {
  int prev;
  explicit Threads(int n) : prev(omp_get_max_threads()) { omp_set_num_threads(n); }
  ~Threads() { omp_set_num_threads(prev); }
};
constexpr double kRho = 2640;
// Normal stiffness of every pair, N/m, and the time step: the lightest clump (two 22 mm discs) has a
// critical step of 2.0e-4 s at this stiffness, so 4e-5 s keeps the engine's safety factor 0.25.
constexpr double kKn = 1e8, kDt = 4e-5;

// Three materials with the study's structure (wall governs against soil, boundary against all) at a
// stiffness that lets a test step at 4e-5 s. h ≈ 0.1 damping: the statics do not depend on it, and
// the tests reach them sooner.
World three_materials(double mu_soil = std::tan(23 * M_PI / 180), double mu_pile = std::tan(23 * M_PI / 180),
                      double cn = 5.5e3, double cs = 2.7e3) {
  World w;
  const ContactParams soil{kKn, kKn / 4, cn, cs, mu_soil};
  const ContactParams bnd{kKn, kKn / 4, cn, cs, std::tan(5 * M_PI / 180)};
  const ContactParams pile{kKn, kKn / 4, cn, cs, mu_pile};
  // rows: soil, boundary, pile
  w.set_materials(3, {soil, bnd, pile, bnd, bnd, bnd, pile, bnd, pile});
  w.params.dt = kDt;
  w.params.skin = 0.01;
  return w;
}

int add_disc(World& w, double x, double y, double r, BodyKind kind = BodyKind::Dynamic, int mat = kSoil) {
  const double m = kRho * M_PI * r * r;
  return w.add_body(kind, x, y, 0.0, m, 0.5 * m * r * r, {0.0}, {0.0}, {r}, {mat});
}

// Two equal discs s apart (element-sum mass properties: enough for a test bed).
int add_clump(World& w, double x, double y, double th, double r, double s) {
  const double m1 = kRho * M_PI * r * r;
  const double I = 2 * (0.5 * m1 * r * r + m1 * 0.25 * s * s);
  return w.add_body(BodyKind::Dynamic, x, y, th, 2 * m1, I, {-s / 2, s / 2}, {0.0, 0.0}, {r, r}, {kSoil, kSoil});
}

// Fixed circles of radius rb along the bottom and both sides of a chamber whose inside is
// [0, width] × [0, height].
void add_box(World& w, double width, double height, double rb = 0.05) {
  for (double x = -rb; x <= width + rb + 1e-9; x += 2 * rb) add_disc(w, x, -rb, rb, BodyKind::Fixed, kBoundary);
  for (double y = rb; y <= height; y += 2 * rb) {
    add_disc(w, -rb, y, rb, BodyKind::Fixed, kBoundary);
    add_disc(w, width + rb, y, rb, BodyKind::Fixed, kBoundary);
  }
}

// The bed's pile: walls 40 mm thick, so that a tip cap (radius 20 mm) meets the 60–80 mm particles
// at more than a point or two and R_p is not left to the chance of one contact.
PileSpec small_pile(double D = 0.3, double t = 0.04) {
  PileSpec s;
  s.layout = "single";
  s.diameter = D;
  s.wall_thickness = t;
  s.length = 1.2;
  s.install_depth = 0.45;  // 1.5 D
  s.install_speed = 1.0;
  s.dt = kDt;
  s.record_every = 0.015;
  s.gap = 0.1;
  s.joint_diameter = 0.08;
  s.joint_thickness = 0.01;
  s.wall_model = "capsule";
  return s;
}

void zero_velocities(World& w) {
  for (std::size_t b = 0; b < w.n_bodies(); ++b)
    if (w.bkind[b] == BodyKind::Dynamic) w.bvx[b] = w.bvy[b] = w.bw[b] = 0;
}

double kinetic(const World& w) {
  double e = 0;
  for (std::size_t b = 0; b < w.n_bodies(); ++b)
    if (w.bkind[b] == BodyKind::Dynamic)
      e += 0.5 * w.bm[b] * (w.bvx[b] * w.bvx[b] + w.bvy[b] * w.bvy[b]) + 0.5 * w.bI[b] * w.bw[b] * w.bw[b];
  return e;
}

// Statics by kinetic damping: the contact dashpots barely touch the slow modes of a packing (their
// damping ratio scales with the mode's frequency), so every motion is stopped at its kinetic-energy
// peak instead. Free fall is left alone (its kinetic energy only grows).
void settle(World& w, int chunks, int chunk = 10) {
  double prev = 0;
  for (int i = 0; i < chunks; ++i) {
    advance(w, chunk);
    const double e = kinetic(w);
    if (e < prev) {
      zero_velocities(w);
      reset_ledger(w);  // the energy taken out is not a physical loss: start the books again
      prev = 0;
    } else {
      prev = e;
    }
  }
}

// A small two-disc/disc bed in a box of fixed circles: a lattice with gaps, settled under gravity.
// Built once (about a second) and copied by the tests that need it.
const World& small_bed() {
  static const World bed = [] {
    const Threads one(1);
    // At 5 g, as in a geotechnical centrifuge: the bed, less than 1 m deep, then has the confinement
    // under which a pile driven at 1 m/s meets mostly static resistance (an impact at speed v on a
    // contact costs v·sqrt(k_n m) ≈ 30 kN/m here, against tip forces that grow with g), while the
    // force on a single contact at a 20 mm tip cap stays well inside the engine's overlap limit.
    World w = three_materials();
    w.params.gy = -5 * 9.81;
    const double width = 1.6;
    add_box(w, width, 1.5);
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> ur(0.03, 0.04), ang(0, M_PI);
    // A hexagonal lattice of spacing 0.08 (the largest diameter): nothing overlaps, little falls.
    const double h = 0.08;
    int n = 0;
    for (int j = 0; j < 15; ++j)
      for (double x = h / 2 + (j & 1) * h / 2; x < width - h / 2 + 1e-9; x += h, ++n) {
        const double y = h / 2 + j * h * 0.8660254;
        if (n % 3 == 0) add_clump(w, x, y, ang(rng), 0.022, 0.03);
        else add_disc(w, x, y, ur(rng));
      }
    settle(w, 800);
    zero_velocities(w);
    reset_ledger(w);
    return w;
  }();
  return bed;
}

RunResult run_quietly(World& w, const Phase& ph, StageState& st, const std::string& stage) {
  RunOptions o;
  o.total_steps = ph.steps;
  attach(ph, o);
  o.progress = [](const RunProgress&) {};
  return run_steps(w, o, st, make_provenance(stage));
}

// ---- geometry -----------------------------------------------------------------------------------

TEST(PileLayout, ChamberFromTheBoundaryCircles) {
  World w = three_materials();
  add_box(w, 3.0, 2.0);
  const Chamber c = measure_chamber(w);
  EXPECT_EQ(c.source, "boundary circles");
  EXPECT_NEAR(c.left, 0.0, 1e-12);
  EXPECT_NEAR(c.right, 3.0, 1e-9);
  EXPECT_NEAR(c.bottom, 0.0, 1e-12);
}

TEST(PileLayout, SinglePipeWallsAndIds) {
  World w = three_materials();
  add_box(w, 3.0, 2.0);
  PileSpec s = small_pile();
  PileLayout L = make_layout(s, measure_chamber(w), kPile);
  ASSERT_EQ(L.pipes.size(), 1u);
  EXPECT_EQ(L.pipes[0].role, PipeRole::Single);
  EXPECT_NEAR(L.pipes[0].x, 1.5, 1e-12);
  add_piles(w, L, 1.0);
  const Pipe& p = L.pipes[0];
  const int slot = w.body_slot[p.body];
  EXPECT_EQ(w.bkind[slot], BodyKind::Kinematic);
  EXPECT_EQ(w.bpile[slot], 0);
  const Segment& l = w.segs[p.seg_left];
  const Segment& r = w.segs[p.seg_right];
  // Outer faces D apart, inner faces D − 2t apart; cap bottoms at the tip level, cap tops at the top.
  EXPECT_NEAR((r.world_ax + r.half_t) - (l.world_ax - l.half_t), s.diameter, 1e-12);
  EXPECT_NEAR((r.world_ax - r.half_t) - (l.world_ax + l.half_t), s.diameter - 2 * s.wall_thickness, 1e-12);
  EXPECT_NEAR(l.world_by - l.half_t, 1.0, 1e-12);
  EXPECT_NEAR(l.world_ay + l.half_t, 1.0 + s.length, 1e-12);
  EXPECT_NEAR(l.half_t, 0.5 * s.wall_thickness, 0);
  EXPECT_TRUE(l.inner_left);
  EXPECT_FALSE(r.inner_left);
  EXPECT_TRUE(l.tip_at_b && r.tip_at_b);
  EXPECT_EQ(l.mat, kPile);
  EXPECT_EQ(l.pile, 0);
  EXPECT_DOUBLE_EQ(tip_level(w, p), 1.0);
  // The layout survives its JSON form.
  const PileLayout back = layout_from_json(layout_to_json(L), w, "test");
  EXPECT_EQ(back.pipes[0].body, p.body);
  EXPECT_EQ(back.pipes[0].seg_right, p.seg_right);
  EXPECT_EQ(back.reported, 0u);
}

TEST(PileLayout, ThreePileRowWithJoints) {
  World w = three_materials();
  add_box(w, 6.0, 2.0);
  PileSpec s = small_pile();
  s.layout = "three";
  s.gap = 0.12;
  s.joint_diameter = 0.08;
  s.joint_thickness = 0.01;
  PileLayout L = make_layout(s, measure_chamber(w), kPile);
  ASSERT_EQ(L.pipes.size(), 5u);
  EXPECT_EQ(L.reported, 1u);
  const double sp = s.diameter + s.gap;
  // To the bit: the axes the three-pile row was placed at before rows were general (xc - sp, xc, xc + sp,
  // joints at xc -/+ 0.5 sp), so that the study's cases keep their numbers.
  const double xc = measure_chamber(w).centre();
  const double xs[] = {xc - sp, xc, xc + sp, xc - 0.5 * sp, xc + 0.5 * sp};
  const double near[] = {2.58, 3.0, 3.42, 2.79, 3.21};  // 0.42 m axis to axis
  const PipeRole roles[] = {PipeRole::Left, PipeRole::Centre, PipeRole::Right, PipeRole::Joint, PipeRole::Joint};
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(L.pipes[i].x, near[i], 1e-12);
    EXPECT_EQ(L.pipes[i].x, xs[i]);
    EXPECT_EQ(L.pipes[i].role, roles[i]);
    EXPECT_EQ(L.pipes[i].pile, i);
  }
  add_piles(w, L, 0.8);
  // Clear gap between the left and centre pipes' outer faces, joint centred in it.
  const Segment& lr = w.segs[L.pipes[0].seg_right];
  const Segment& cl = w.segs[L.pipes[1].seg_left];
  EXPECT_NEAR((cl.world_ax - cl.half_t) - (lr.world_ax + lr.half_t), s.gap, 1e-12);
  const Segment& jl = w.segs[L.pipes[3].seg_left];
  const Segment& jr = w.segs[L.pipes[3].seg_right];
  EXPECT_NEAR((jr.world_ax + jr.half_t) - (jl.world_ax - jl.half_t), s.joint_diameter, 1e-12);
  EXPECT_NEAR(0.5 * (jl.world_ax + jr.world_ax), 0.5 * (lr.world_ax + cl.world_ax), 1e-12);
  for (const Pipe& p : L.pipes) EXPECT_DOUBLE_EQ(tip_level(w, p), 0.8);
}

// A row of five: axes D + gap = 0.42 m apart centred on the chamber's x = 5, a joint in each of the
// four gaps, main pipes piles 0..4 left to right, then joints 5..8; the middle pipe is reported.
TEST(PileLayout, FivePileRowWithJoints) {
  World w = three_materials();
  add_box(w, 10.0, 2.0);
  PileSpec s = small_pile();
  s.layout = "row5";
  s.gap = 0.12;
  PileLayout L = make_layout(s, measure_chamber(w), kPile);
  ASSERT_EQ(L.pipes.size(), 9u);
  EXPECT_EQ(L.kind, "row5");
  EXPECT_TRUE(L.joints);
  EXPECT_EQ(L.reported, 2u);
  EXPECT_EQ(L.pipes[L.reported].pile, 2);
  const double xs[] = {4.16, 4.58, 5.0, 5.42, 5.84, 4.37, 4.79, 5.21, 5.63};
  const PipeRole roles[] = {PipeRole::Left,  PipeRole::Other, PipeRole::Centre, PipeRole::Other, PipeRole::Right,
                            PipeRole::Joint, PipeRole::Joint, PipeRole::Joint,  PipeRole::Joint};
  for (int i = 0; i < 9; ++i) {
    EXPECT_NEAR(L.pipes[i].x, xs[i], 1e-12) << i;
    EXPECT_EQ(L.pipes[i].role, roles[i]) << i;
    EXPECT_EQ(L.pipes[i].pile, i) << i;
    EXPECT_DOUBLE_EQ(L.pipes[i].diameter, i < 5 ? 0.3 : 0.08) << i;
    EXPECT_DOUBLE_EQ(L.pipes[i].thickness, i < 5 ? 0.04 : 0.01) << i;
  }
  EXPECT_STREQ(to_string(L.pipes[1].role), "other");
  add_piles(w, L, 0.8);
  for (int i = 0; i < 4; ++i) {
    // The clear gap between neighbours' outer faces, and the joint pipe centred in it.
    const Segment& a = w.segs[L.pipes[i].seg_right];
    const Segment& b = w.segs[L.pipes[i + 1].seg_left];
    EXPECT_NEAR((b.world_ax - b.half_t) - (a.world_ax + a.half_t), 0.12, 1e-12) << i;
    const Segment& jl = w.segs[L.pipes[5 + i].seg_left];
    const Segment& jr = w.segs[L.pipes[5 + i].seg_right];
    EXPECT_NEAR(0.5 * (jl.world_ax + jr.world_ax), 0.5 * (a.world_ax + b.world_ax), 1e-12) << i;
    EXPECT_EQ(w.bpile[w.body_slot[L.pipes[5 + i].body]], 5 + i);
  }
  for (const Pipe& p : L.pipes) EXPECT_DOUBLE_EQ(tip_level(w, p), 0.8);

  // The layout as pilebed-install writes it into the checkpoint, as text, read back the same.
  const PileLayout back = layout_from_json(nlohmann::json::parse(layout_to_json(L).dump()), w, "test");
  EXPECT_EQ(back.kind, "row5");
  EXPECT_EQ(back.reported, 2u);
  EXPECT_TRUE(back.joints);
  ASSERT_EQ(back.pipes.size(), 9u);
  for (int i = 0; i < 9; ++i) {
    EXPECT_EQ(back.pipes[i].pile, i);
    EXPECT_EQ(back.pipes[i].role, roles[i]);
    EXPECT_EQ(back.pipes[i].x, L.pipes[i].x);
    EXPECT_EQ(back.pipes[i].body, L.pipes[i].body);
    EXPECT_EQ(back.pipes[i].seg_left, L.pipes[i].seg_left);
    EXPECT_EQ(back.pipes[i].seg_right, L.pipes[i].seg_right);
  }
}

// Even rows report the left of the two middle pipes; "single" and "row1" are one pipe, "row3" the
// three-pile row.
TEST(PileLayout, RowsOfOneToFourPipes) {
  World w = three_materials();
  add_box(w, 10.0, 2.0);
  PileSpec s = small_pile();
  s.gap = 0.12;
  s.joints = false;
  struct Row {
    const char* layout;
    std::size_t reported;
    std::vector<double> xs;
    std::vector<PipeRole> roles;
  };
  const Row rows[] = {
      {"single", 0, {5.0}, {PipeRole::Single}},
      {"row1", 0, {5.0}, {PipeRole::Single}},
      {"row2", 0, {4.79, 5.21}, {PipeRole::Centre, PipeRole::Right}},
      {"row3", 1, {4.58, 5.0, 5.42}, {PipeRole::Left, PipeRole::Centre, PipeRole::Right}},
      {"row4", 1, {4.37, 4.79, 5.21, 5.63}, {PipeRole::Left, PipeRole::Centre, PipeRole::Other, PipeRole::Right}},
  };
  for (const Row& r : rows) {
    s.layout = r.layout;
    const PileLayout L = make_layout(s, measure_chamber(w), kPile);
    ASSERT_EQ(L.pipes.size(), r.xs.size()) << r.layout;
    EXPECT_EQ(L.reported, r.reported) << r.layout;
    EXPECT_FALSE(L.joints) << r.layout;
    for (std::size_t i = 0; i < r.xs.size(); ++i) {
      EXPECT_NEAR(L.pipes[i].x, r.xs[i], 1e-12) << r.layout << " " << i;
      EXPECT_EQ(L.pipes[i].role, r.roles[i]) << r.layout << " " << i;
    }
  }
  // Joints need two pipes: a single pipe with pile.joints has none.
  s.joints = true;
  s.layout = "row1";
  EXPECT_EQ(make_layout(s, measure_chamber(w), kPile).pipes.size(), 1u);
  s.layout = "row2";
  const PileLayout two = make_layout(s, measure_chamber(w), kPile);
  ASSERT_EQ(two.pipes.size(), 3u);
  EXPECT_NEAR(two.pipes[2].x, 5.0, 1e-12);
  EXPECT_EQ(two.pipes[2].pile, 2);
}

TEST(PileLayout, ALayoutValueThatNamesNoRowIsAnInputError) {
  World w = three_materials();
  add_box(w, 10.0, 2.0);
  PileSpec s = small_pile();
  for (const char* bad : {"four", "row", "row0", "row05", "row100", "Row5", "row5 ", "row-1", "rows", ""}) {
    s.layout = bad;
    try {
      make_layout(s, measure_chamber(w), kPile, "scene.json");
      ADD_FAILURE() << "pile.layout \"" << bad << "\" was accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), "scene.json");
      EXPECT_EQ(e.field(), "pile.layout");
      EXPECT_NE(std::string(e.what()).find("row<N>"), std::string::npos) << e.what();
    }
  }
  // The scene reader refuses it first, naming the file and the field, and keeps a row's name as given.
  try {
    scene_from_json(nlohmann::json::parse(R"({"pile": {"layout": "four"}})"), "scene.json");
    ADD_FAILURE() << "a scene with pile.layout \"four\" was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "scene.json");
    EXPECT_EQ(e.field(), "pile.layout");
    EXPECT_NE(std::string(e.what()).find("four"), std::string::npos) << e.what();
  }
  const Scene sc = scene_from_json(nlohmann::json::parse(R"({"pile": {"layout": "row5"}})"), "scene.json");
  EXPECT_EQ(sc.pile.layout, "row5");
  EXPECT_EQ(sc.canonical["pile"]["layout"], "row5");
  EXPECT_EQ(layout_pipe_count("row5"), 5);
  EXPECT_EQ(layout_pipe_count("row99"), 99);
  EXPECT_EQ(layout_pipe_count("three"), 3);
}

// Five 0.3 m pipes 0.12 m apart are 1.98 m wide and need 2 D = 0.6 m beside them: 3.18 m.
TEST(PileLayout, ARowTooWideForTheChamberIsRefused) {
  World w = three_materials();
  add_box(w, 3.1, 2.0);
  PileSpec s = small_pile();
  s.layout = "row5";
  s.gap = 0.12;
  try {
    make_layout(s, measure_chamber(w), kPile, "scene.json");
    FAIL() << "a 1.98 m row of five in a 3.1 m chamber was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "scene.json");
    EXPECT_EQ(e.field(), "pile.layout");
    EXPECT_NE(std::string(e.what()).find("3.18 m for the row5 layout (1.98 m of pipes)"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("chamber.width"), std::string::npos) << e.what();
  }
  World wide = three_materials();
  add_box(wide, 3.2, 2.0);
  EXPECT_NO_THROW(make_layout(s, measure_chamber(wide), kPile));
}

TEST(PileLayout, ALayoutThatDoesNotFitIsRefused) {
  World w = three_materials();
  add_box(w, 1.45, 2.0);  // a 0.3 m pile needs 0.3 + 2·2·0.3 = 1.5 m
  PileSpec s = small_pile();
  try {
    make_layout(s, measure_chamber(w), kPile, "scene.json");
    FAIL() << "a single pile 0.575 m from the sides of a 1.45 m chamber was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "scene.json");
    EXPECT_EQ(e.field(), "pile.layout");
    EXPECT_NE(std::string(e.what()).find("2 D = 0.6 m"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("chamber.width"), std::string::npos) << e.what();
  }
  World wide = three_materials();
  add_box(wide, 1.5, 2.0);
  EXPECT_NO_THROW(make_layout(s, measure_chamber(wide), kPile));
  s.layout = "three";
  EXPECT_THROW(make_layout(s, measure_chamber(wide), kPile), InputError);
}

TEST(PileLayout, AStateThatDoesNotMatchItsLayoutIsRefused) {
  World w = three_materials();
  add_box(w, 3.0, 2.0);
  PileLayout L = make_layout(small_pile(), measure_chamber(w), kPile);
  add_piles(w, L, 1.0);
  nlohmann::json j = layout_to_json(L);
  j["pipes"][0]["body"] = 0;  // a boundary circle, not the pipe
  try {
    layout_from_json(j, w, "installed.h5");
    FAIL() << "a layout naming a fixed body as its pipe was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "installed.h5");
    EXPECT_NE(e.field().find("pipes[0].body"), std::string::npos) << e.what();
  }
  nlohmann::json k = layout_to_json(L);
  k.erase("diameter");
  EXPECT_THROW(layout_from_json(k, w, "installed.h5"), InputError);
}

TEST(PileLayout, InstallationThatWouldReachTheBottomIsRefused) {
  const Threads one(1);
  World w = small_bed();
  const Chamber ch = measure_chamber(w);
  PileLayout L = make_layout(small_pile(), ch, kPile);
  PileSpec s = small_pile();
  s.install_depth = 0.9;
  StageState st;
  try {
    begin_install(w, L, st, s, measure_surface(w, ch), "scene.json");
    FAIL() << "a tip 0.9 m down a bed of about 0.8 m was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.install_depth");
  }
  EXPECT_EQ(w.segs.size(), 0u);  // refused before anything was added
}

// ---- roles and measurement ----------------------------------------------------------------------

struct OnePipe {
  World w;
  PileLayout L;
  double xl = 0, xr = 0;  // wall centre lines
  double tip = 1.0;
};

OnePipe one_pipe(World w) {
  OnePipe o{std::move(w), {}, 0, 0, 1.0};
  add_box(o.w, 3.0, 2.5);
  o.L = make_layout(small_pile(0.4, 0.02), measure_chamber(o.w), kPile);
  add_piles(o.w, o.L, o.tip);
  o.xl = o.L.pipes[0].x - 0.19;
  o.xr = o.L.pipes[0].x + 0.19;
  return o;
}

TEST(PileMeasure, RolesOfTipCapAndFaces) {
  OnePipe o = one_pipe(three_materials());
  World& w = o.w;
  const double r = 0.03, ov = 1e-4;
  const int tip = add_disc(w, o.xl, o.tip - r + ov, r);                    // under the left tip cap
  const int inner = add_disc(w, o.xl + 0.01 + r - ov, o.tip + 0.3, r);     // on the left inner face
  const int low = add_disc(w, o.xr + 0.01 + r - ov, o.tip + 0.2, r);       // right outer face, 0.2 m above the tip
  const int high = add_disc(w, o.xr + 0.01 + r - ov, o.tip + 0.9, r);      // right outer face, 0.9 m above (> D)
  // Moving up along the outer face: the wall's friction pushes the discs down, the discs the wall up.
  w.bvy[w.body_slot[low]] = 0.05;
  w.bvy[w.body_slot[high]] = 0.05;
  prepare(w);
  int seen = 0;
  for (std::size_t k = w.n_cc; k < w.n_cc + w.n_cs; ++k) {
    const ContactGeometry g = contact_geometry(w, k);
    if (!g.touching) continue;
    const int body = static_cast<int>(body_id_of_element(w, w.contacts[k].a));
    const WallFeature want = body == tip ? WallFeature::Tip : body == inner ? WallFeature::InnerFace : WallFeature::OuterFace;
    EXPECT_EQ(g.feature, want) << "body " << body;
    ++seen;
  }
  EXPECT_EQ(seen, 4);
  const PileForces f = measure(w, o.L, 0);
  // At rest the tip contact is the bare spring k_n δ, straight up on the wall.
  EXPECT_NEAR(f.r_p, kKn * ov, 1e-6 * kKn * ov);
  EXPECT_DOUBLE_EQ(f.r_p_left, f.r_p);
  EXPECT_EQ(f.r_p_inside, 0.0);  // the disc under the cap is below the tip level, not inside
  EXPECT_EQ(f.r_p_right, 0.0);
  EXPECT_NEAR(f.r_fi, 0.0, 1e-9);
  EXPECT_GT(f.r_fe, 0.0);
  EXPECT_GT(f.r_fo, f.r_fe);
  EXPECT_NEAR(f.r_fo, 2 * f.r_fe, 1e-9 * f.r_fe);  // the two sliding contacts carry the same μ k_n δ
  // The disc on the inner face is soil inside the pipe above the tip.
  EXPECT_EQ(f.n_inside, 1);
  EXPECT_DOUBLE_EQ(f.w, w.bm[w.body_slot[inner]] * 9.81);
  // The sums against the scene as built: R_t is the tip spring, the weight of the soil inside and the
  // one outer contact within D of the tip (not the one above it); the total wall force has both outer
  // contacts and no weight.
  const double weight = w.bm[w.body_slot[inner]] * 9.81, tip_spring = kKn * ov;
  EXPECT_NEAR(f.r_t, tip_spring + weight + f.r_fo / 2, 1e-9 * f.r_t);
  EXPECT_NEAR(f.total, tip_spring + f.r_fo, 1e-9 * f.total);
}

TEST(PileMeasure, DiscPressedOnATipCapCarriesItsWeight) {
  const Threads one(1);
  // Gravity reversed: the disc "rests" on the tip cap from below, the one place a tip can carry a
  // free body. Centred under the wall the contact normal is vertical and stays so.
  World w0 = three_materials();
  w0.params.gy = +9.81;
  OnePipe o = one_pipe(std::move(w0));
  const double r = 0.03;
  const int d = add_disc(o.w, o.xl, o.tip - r - 1e-4, r);
  advance(o.w, 4000);
  const double m = o.w.bm[o.w.body_slot[d]];
  const PileForces f = measure(o.w, o.L, 0);
  EXPECT_NEAR(f.r_p, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_EQ(f.r_fi, 0.0);
  EXPECT_EQ(f.r_fo, 0.0);
}

// A zig-zag column of discs (diameter 0.2 in a 0.36 m wide pipe) on a fixed support disc below the
// tip level: every disc leans on a wall and on the disc below.
struct Column {
  OnePipe o;
  std::vector<int> discs;
  double weight = 0;
};

Column zigzag(double mu) {
  Column c{one_pipe(three_materials(mu, mu, 3.9e4, 1.9e4)), {}, 0};
  World& w = c.o.w;
  const double xc = c.o.L.pipes[0].x;
  // Placed touching (10 µm gaps): centres 0.2 apart, 0.16 across, so 0.12 up; the first 0.08 across
  // from the support, so sqrt(0.04 - 0.0064) up from it.
  const double y0 = c.o.tip - 0.12 + std::sqrt(0.04 - 0.0064) + 1e-5;
  add_disc(w, xc, c.o.tip - 0.12, 0.1, BodyKind::Fixed, kBoundary);
  for (int j = 0; j < 6; ++j) {
    c.discs.push_back(add_disc(w, xc + (j % 2 ? 0.08 : -0.08), y0 + (0.12 + 1e-5) * j, 0.1));
    c.weight += w.bm[w.body_slot[c.discs.back()]] * 9.81;
  }
  settle(w, 1000);
  advance(w, 10);
  return c;
}

TEST(PileMeasure, FrictionlessColumnIsCarriedAcrossTheTipPlane) {
  const Threads one(1);
  Column c = zigzag(0.0);
  EXPECT_LT(kinetic(c.o.w), 1e-9);
  const PileForces f = measure(c.o.w, c.o.L, 0);
  EXPECT_EQ(f.n_inside, 6);
  EXPECT_NEAR(f.w, c.weight, 1e-12 * c.weight);
  // Frictionless walls push horizontally: nothing vertical on the inner faces, the whole weight
  // crosses the tip plane into the support.
  EXPECT_NEAR(f.r_fi, 0.0, 1e-9 * c.weight);
  EXPECT_NEAR(f.r_s_direct, c.weight, 1e-6 * c.weight);
  EXPECT_NEAR(f.r_s, f.r_s_direct, 1e-6 * c.weight);
  EXPECT_EQ(f.r_p, 0.0);
}

TEST(PileMeasure, WithWallFrictionTheBalanceHoldsOnceStatic) {
  const Threads one(1);
  Column c = zigzag(std::tan(23 * M_PI / 180));
  EXPECT_LT(kinetic(c.o.w), 1e-9);
  const PileForces f = measure(c.o.w, c.o.L, 0);
  EXPECT_EQ(f.n_inside, 6);
  // The discs settled down along the walls, so the walls hold them up: the soil pulls the inner faces
  // down (R_fi < 0) and less than the weight crosses the tip plane (Janssen).
  EXPECT_LT(f.r_fi, -1e-3 * c.weight);
  EXPECT_LT(f.r_s_direct, c.weight);
  EXPECT_NEAR(f.r_s_direct, f.r_fi + f.w, 1e-6 * c.weight);
}

// ---- frozen plug --------------------------------------------------------------------------------

TEST(FrozenPlug, FreezesExactlyTheSoilInsideAndDropsPilePlugContacts) {
  OnePipe o = one_pipe(three_materials());
  World& w = o.w;
  const double xc = o.L.pipes[0].x, r = 0.04;
  const std::vector<int> inside = {add_disc(w, xc - 0.1, o.tip + 0.06, r), add_disc(w, xc, o.tip + 0.06, r),
                                   add_disc(w, xc + 0.1, o.tip + 0.06, r),
                                   add_disc(w, xc - 0.18 + r - 1e-4, o.tip + 0.3, r)};  // on the inner face
  const int high = add_disc(w, xc + 0.05, o.tip + 0.6, r);                // inside, above a 0.5 m plug
  const int below = add_disc(w, xc, o.tip + 0.06 - 2 * r + 2e-4, r);      // under the plug, below the tip
  const int outside = add_disc(w, xc + 0.3, o.tip + 0.2, r);
  set_pile_velocity(w, o.L, 0.0, -0.3);
  prepare(w);
  auto touches_wall = [&](int body) {
    for (std::size_t k = w.n_cc; k < w.n_cc + w.n_cs; ++k)
      if (body_id_of_element(w, w.contacts[k].a) == body && contact_geometry(w, k).touching) return true;
    return false;
  };
  ASSERT_TRUE(touches_wall(inside[3]));

  // A 0.5 m plug: the high disc stays free.
  const FreezeResult fr = freeze_plug(w, o.L, 0.5);
  ASSERT_EQ(fr.bodies.size(), 1u);
  EXPECT_EQ(fr.bodies[0], inside);
  EXPECT_EQ(fr.total, 4);
  EXPECT_FALSE(w.list_valid);
  for (int id : inside) {
    const int b = w.body_slot[id];
    EXPECT_EQ(w.bkind[b], BodyKind::Kinematic);
    EXPECT_EQ(w.bpile[b], 0);
    EXPECT_EQ(w.bvy[b], -0.3);
    EXPECT_EQ(w.bw[b], 0.0);
    EXPECT_EQ(w.binvm[b], 0.0);
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) EXPECT_EQ(w.el[k].driven, 1);
  }
  for (int id : {high, below, outside}) EXPECT_EQ(w.bkind[w.body_slot[id]], BodyKind::Dynamic);
  prepare(w);
  for (int id : inside) EXPECT_FALSE(touches_wall(id)) << "body " << id;
  // The plug still meets the free soil: the disc below pushes it up, and that is pile resistance,
  // booked to R_s through R_plug, and it is what crosses the tip plane.
  bool plug_soil = false;
  for (std::size_t k = 0; k < w.n_cc; ++k) {
    const auto a = body_id_of_element(w, w.contacts[k].a), b = body_id_of_element(w, w.contacts[k].b);
    if ((a == inside[1] && b == below) || (a == below && b == inside[1]))
      plug_soil = plug_soil || contact_geometry(w, k).touching;
  }
  EXPECT_TRUE(plug_soil);
  const PileForces f = measure(w, o.L, 0);
  EXPECT_GT(f.r_plug, 0.0);
  EXPECT_DOUBLE_EQ(f.r_s_direct, f.r_plug);
  EXPECT_EQ(f.r_fi, 0.0);  // only the plug touched the inner face
  EXPECT_EQ(f.n_inside, 1);  // the high disc: free soil inside, above the plug
  EXPECT_DOUBLE_EQ(f.r_s, (f.r_fi + f.r_plug) + f.w);

  // Height 0: the whole trapped plug.
  const FreezeResult all = freeze_plug(w, o.L, 0.0);
  EXPECT_EQ(all.bodies[0], std::vector<int>{high});
}

// ---- install → cure → load ------------------------------------------------------------------------

struct Pipeline {
  StageState install, cure, load;
  std::vector<PileForces> installed;
  CureSummary cured;
  LoadSummary loaded;
  Ledger l_install, l_cure, l_load;
  std::vector<double> final_x;
  PileLayout layout;
  double wall_install = 0, wall_cure = 0, wall_load = 0;
};

std::filesystem::path temp_dir() {
  std::string tmpl = ::testing::TempDir() + "pilebed_piles_XXXXXX";
  if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
  return tmpl;
}

// The full run: 1.5 D of installation, a 0.3 s hold, 0.1 D of loading (about 24 000 steps). The short
// one (0.05 m into the bed at 2.5 m/s, 0.002 s, 0.002 m at 0.5 m/s: some 800 steps) is for the thread
// comparison: a second thread on shared cores waits at a barrier per phase per step, so the
// comparison runs every phase with soil on the pile and no more.
// The bed's pile drawn as elements: 30 mm discs every 20 mm on the 40 mm wall's centre lines.
PileSpec bed_pile(const std::string& model) {
  PileSpec s = small_pile();
  if (model == "elements") {
    s.wall_model = "elements";
    s.element_radius = 0.03;
    s.element_pitch = 0.02;
  }
  return s;
}

Pipeline run_pipeline(int threads, const std::string& plug = "open", bool short_run = false,
                      const std::string& model = "capsule") {
  const Threads use(threads);
  Pipeline out;
  World w = small_bed();
  const Chamber ch = measure_chamber(w);
  PileLayout L = make_layout(bed_pile(model), ch, kPile);
  const double surface = measure_surface(w, ch);

  PileSpec ps = bed_pile(model);
  if (short_run) {
    ps.install_depth = 0.05;
    ps.install_speed = 2.5;
  }
  Phase ph = begin_install(w, L, out.install, ps, surface);
  out.wall_install = run_quietly(w, ph, out.install, "install").wall_s;
  out.installed = end_install(w, L, out.install);
  out.l_install = evaluate_ledger(w);

  // Through a checkpoint, as the stages hand over: the layout comes back from the stage state.
  const std::filesystem::path dir = temp_dir();
  const std::string path = (dir / "installed.h5").string();
  write_checkpoint(path, w, make_provenance("install"), out.install);
  Checkpoint ck = read_checkpoint(path, "install");
  std::filesystem::remove_all(dir);
  w = std::move(ck.world);
  out.cure.meta = ck.state.meta;
  const PileLayout L2 = layout_from_json(ck.state.meta["piles"], w, path);

  CureSpec cs;
  cs.time = short_run ? 0.002 : 0.3;
  cs.dt = kDt;
  cs.record_every = short_run ? 4e-4 : 2e-3;
  cs.plug = plug;
  ph = begin_cure(w, L2, out.cure, cs);
  out.wall_cure = run_quietly(w, ph, out.cure, "cure").wall_s;
  out.cured = end_cure(w, L2, out.cure);
  out.l_cure = evaluate_ledger(w);

  LoadSpec ls;
  ls.settlement = short_run ? 0.002 : 0.03;  // 0.1 D
  ls.rate = short_run ? 0.5 : 0.2;
  ls.dt = kDt;
  ls.record_every = short_run ? 2e-4 : 2e-3;
  out.load.meta = out.cure.meta;
  ph = begin_load(w, L2, out.load, ls);
  out.wall_load = run_quietly(w, ph, out.load, "load").wall_s;
  out.loaded = end_load(w, L2, out.load);
  out.l_load = evaluate_ledger(w);
  for (std::size_t id = 0; id < w.n_bodies(); ++id) out.final_x.push_back(w.bx[w.body_slot[id]]);
  out.layout = L2;
  return out;
}

// Each variant runs once per test binary; the tests below read the same runs.
const Pipeline& pipeline(int threads, const std::string& plug = "open", bool short_run = false,
                         const std::string& model = "capsule") {
  static std::map<std::tuple<int, std::string, bool, std::string>, Pipeline> done;
  const auto key = std::tuple{threads, plug, short_run, model};
  auto it = done.find(key);
  if (it == done.end()) it = done.emplace(key, run_pipeline(threads, plug, short_run, model)).first;
  return it->second;
}

void print(const Pipeline& p, const char* label) {
  const PileForces& c = p.loaded.at_0_1D[0].f;
  std::printf("[%s] at 0.1D: R_p %.1f R_fi %.1f W %.1f R_plug %.1f R_s %.1f R_s_direct %.1f R_fe %.1f R_t %.1f "
              "R_p/R_t %.3f (N/m)\n", label, c.r_p, c.r_fi, c.w, c.r_plug, c.r_s, c.r_s_direct, c.r_fe, c.r_t,
              c.r_p / c.r_t);
  std::printf("[%s] cure: tip change %.3g range %.3g quasi-static %.3g (mean %.3g) frozen %d; ledger err install %.3g "
              "cure %.3g load %.3g; wall %.2f/%.2f/%.2f s\n", label, p.cured.tip_rel_change, p.cured.tip_rel_range,
              p.cured.quasi_static, p.cured.quasi_static_mean, p.cured.frozen, p.l_install.err_rel, p.l_cure.err_rel, p.l_load.err_rel,
              p.wall_install, p.wall_cure, p.wall_load);
}

TEST(PilePipeline, InstallCureLoadOnASmallBed) {
  const Threads one(1);
  const World& bed = small_bed();
  EXPECT_LT(kinetic(bed), 1.0);
  const Pipeline& a = pipeline(1);
  print(a, "open, 1 thread");

  // Installation reached the depth and the pile met resistance on the way.
  const std::vector<double>& depth = a.install.series.at("depth");
  EXPECT_NEAR(depth.back(), 0.45, 1e-9);
  EXPECT_LT(depth.front(), 0.0);  // placed above the surface
  double peak = 0;
  for (double v : a.install.series.at("p0_total")) peak = std::max(peak, v);
  EXPECT_GT(peak, 0.0);
  EXPECT_GT(a.install.series.at("p0_R_p").size(), 20u);

  // Curing: the piles held still, the plug at rest on the soil below.
  const PileForces& cf = a.cured.final[0];
  EXPECT_GT(cf.n_inside, 5);
  EXPECT_GT(cf.w, 0.0);
  // The quasi-static check, R_s_direct against R_fi + W (+ what the soil inside puts on the tip caps), on
  // the mean of the last 10% of the hold: the plug of so small a bed still rocks on the soil below, and
  // its inertia averages out.
  EXPECT_LT(std::fabs(a.cured.quasi_static_mean), 0.1);
  EXPECT_LT(std::fabs(a.cured.quasi_static), 0.5);

  // Loading: a positive capacity carried mostly, not only, by the tip.
  const PileForces& f = a.loaded.at_0_1D[0].f;
  EXPECT_TRUE(a.loaded.reached_0_1D);
  EXPECT_NEAR(a.loaded.at_0_1D[0].settlement, 0.03, 1e-9);
  EXPECT_GT(f.r_t, 0.0);
  EXPECT_GT(f.r_p / f.r_t, 0.0);
  EXPECT_LE(f.r_p / f.r_t, 1.0);
  // The "max" capacity is the record of largest R_t in the loading series, found here independently.
  const std::vector<double>& rt = a.load.series.at("p0_R_t");
  EXPECT_EQ(a.loaded.at_max[0].f.r_t, *std::max_element(rt.begin(), rt.end()));
  // R_s = R_fi + W (study eq. 7) checked against R_s measured across the tip plane (a second method):
  // after the hold the plug is close to static equilibrium.
  EXPECT_LT(std::fabs(f.r_s_direct - (f.r_s + f.r_p_inside)), 0.1 * std::fabs(f.r_s + f.r_p_inside) + 1e-6);
  EXPECT_GT(a.load.series.at("snap_f").size(), 10u);
  EXPECT_EQ(a.load.series.at("disp_dx").size(), a.final_x.size());

  // The ledger closes in every stage.
  EXPECT_LT(a.l_install.err_rel, 0.05);
  EXPECT_LT(a.l_cure.err_rel, 0.05);
  EXPECT_LT(a.l_load.err_rel, 0.05);

  // Capacities for the index: R_s generated there as R_fi + W must equal ours bit for bit.
  const std::vector<Capacity> caps = capacities(a.loaded, a.layout);
  ASSERT_EQ(caps.size(), 2u);
  EXPECT_EQ(caps[0].role, PipeRole::Single);
  EXPECT_EQ(caps[0].kind, CapacityKind::at_0_1D);
  EXPECT_EQ(caps[1].kind, CapacityKind::max);
  EXPECT_EQ(caps[0].r_fi + caps[0].w, f.r_s);
  EXPECT_EQ((caps[0].r_p + (caps[0].r_fi + caps[0].w)) + caps[0].r_fe, f.r_t);
}

TEST(PilePipeline, SameNumbersOnOneAndTwoThreads) {
  const Threads one(1);
  const Pipeline& a = pipeline(1, "open", true);
  const Pipeline& b = pipeline(2, "open", true);
  print(a, "open, short, 1 thread");
  print(b, "open, short, 2 threads");
  EXPECT_GT(a.load.series.at("p0_R_t").back(), 0.0);
  EXPECT_EQ(a.install.series, b.install.series);
  EXPECT_EQ(a.cure.series, b.cure.series);
  EXPECT_EQ(a.load.series, b.load.series);
  EXPECT_EQ(a.final_x, b.final_x);
  EXPECT_EQ(a.l_load.err_abs, b.l_load.err_abs);
}

TEST(PilePipeline, FrozenPlugIsPartOfThePile) {
  const Threads one(1);
  const Pipeline& c = pipeline(1, "frozen");
  print(c, "frozen, 1 thread");
  EXPECT_GT(c.cured.frozen, 5);
  const PileForces& f = c.loaded.at_0_1D[0].f;
  // The whole trapped plug is frozen: nothing on the inner faces but what squeezes past the plug during
  // loading; the plug's base carries the soil resistance and is what crosses the tip plane.
  EXPECT_LE(f.n_inside, 2);
  EXPECT_LT(f.w + std::fabs(f.r_fi), 0.01 * f.r_plug);
  EXPECT_GT(f.r_plug, 0.0);
  // R_s (inner faces + plug base + weight) against the force measured across the tip plane.
  EXPECT_NEAR(f.r_s_direct, f.r_s + f.r_p_inside, 0.02 * std::fabs(f.r_s + f.r_p_inside));
  EXPECT_GT(f.r_t, 0.0);
  EXPECT_LE(f.r_p / f.r_t, 1.0);
  EXPECT_LT(c.l_cure.err_rel, 0.05);
  EXPECT_LT(c.l_load.err_rel, 0.05);
  const std::vector<Capacity> caps = capacities(c.loaded, c.layout);
  EXPECT_EQ(caps[0].r_fi + caps[0].w, f.r_s);  // R_plug booked in the R_fi column
}


// ---- the element wall model (pile.wall_model = "elements") ---------------------------------------

PileSpec element_pile(double r = 0.03, double pitch = 0.02, int tip_elements = 1) {
  PileSpec s = small_pile(0.4, 0.02);
  s.wall_model = "elements";
  s.element_radius = r;
  s.element_pitch = pitch;
  s.tip_elements = tip_elements;
  s.joint_element_radius = 0.01;
  return s;
}

struct ElementPipe {
  World w;
  PileLayout L;
  double tip = 1.0, axis = 0, xl = 0, xr = 0, r = 0;  // wall centre lines at xl, xr
};

ElementPipe element_pipe(World w, PileSpec s = element_pile()) {
  ElementPipe o{std::move(w), {}, 1.0, 0, 0, 0, s.element_radius};
  add_box(o.w, 3.0, 2.5);
  o.L = make_layout(s, measure_chamber(o.w), kPile);
  add_piles(o.w, o.L, o.tip);
  o.axis = o.L.pipes[0].x;
  o.xl = o.axis - 0.5 * (s.diameter - s.wall_thickness);
  o.xr = o.axis + 0.5 * (s.diameter - s.wall_thickness);
  return o;
}

TEST(PileElements, RowsBuiltAsSpecified) {
  ElementPipe o = element_pipe(three_materials());
  const World& w = o.w;
  const Pipe& p = o.L.pipes[0];
  // 1.2 m walls of 30 mm elements every 20 mm, the lowest bottom at the tip: 1 + floor(1.14 / 0.02) = 58.
  ASSERT_EQ(p.n_wall, 58);
  EXPECT_TRUE(p.elements);
  const int slot = w.body_slot[p.body];
  EXPECT_EQ(w.bkind[slot], BodyKind::Kinematic);
  ASSERT_EQ(w.belemn[slot], 116);
  EXPECT_EQ(p.elem_right, p.elem_left + 58);
  for (int side = 0; side < 2; ++side)
    for (int i = 0; i < p.n_wall; ++i) {
      const int e = w.elem_slot[(side == 0 ? p.elem_left : p.elem_right) + i];
      EXPECT_EQ(w.ebody[e], slot);
      EXPECT_DOUBLE_EQ(w.el[e].r, 0.03);
      EXPECT_EQ(w.el[e].mat, kPile);
      EXPECT_NEAR(w.el_offset_x[e], side == 0 ? -0.19 : 0.19, 1e-15);
      EXPECT_NEAR(w.el_offset_y[e], 0.03 + 0.02 * i, 1e-12);
    }
  // Inside between the elements' inner sides; nothing above the pipe top.
  EXPECT_NEAR(p.inner_half_width(), 0.19 - 0.03, 1e-15);
  EXPECT_LE(0.03 + 0.02 * 57 + 0.03, 1.2 + 1e-12);
  const PileLayout back = layout_from_json(layout_to_json(o.L), w, "test");
  EXPECT_TRUE(back.pipes[0].elements);
  EXPECT_EQ(back.pipes[0].elem_left, p.elem_left);
  EXPECT_EQ(back.pipes[0].n_wall, 58);
  EXPECT_EQ(back.wall_model, "elements");
  nlohmann::json j = layout_to_json(o.L);
  j["pipes"][0]["n_wall"] = 57;  // does not match the body
  EXPECT_THROW(layout_from_json(j, w, "installed.h5"), InputError);
}

TEST(PileElements, BadElementSizesAreInputErrors) {
  World w = three_materials();
  add_box(w, 3.0, 2.5);
  PileSpec s = element_pile();
  s.element_pitch = 0.07;  // > 2 r: gaps the soil could pass
  EXPECT_THROW(make_layout(s, measure_chamber(w), kPile, "scene.json"), InputError);
  s = element_pile(0.2);  // no inside left: (0.4 − 0.02) / 2 = 0.19 < 0.2
  try {
    make_layout(s, measure_chamber(w), kPile, "scene.json");
    FAIL() << "elements that close the pipe were accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.element_radius");
  }
  s = element_pile();
  s.wall_model = "plates";
  EXPECT_THROW(make_layout(s, measure_chamber(w), kPile, "scene.json"), InputError);
  // The scene reader refuses the same, naming the key.
  try {
    default_scene({"pile.wall_model=plates"});
    FAIL() << "an unknown wall model was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.wall_model");
  }
}

// Discs at rest on the tip element at known overlaps: each force is the bare spring k_n δ along the
// line of centres, so its vertical part on the wall is −k_n δ sin θ for a disc at angle θ from the
// element's centre (θ < 0 below it). Every contact on the tip element is R_p; only those below its
// centre are R_p_cap; one on the second element is a face contact.
TEST(PileElements, TipElementContactsAndTheCapDefinition) {
  // Elements that just touch (pitch 2 r), so that each disc below touches one element only.
  ElementPipe o = element_pipe(three_materials(), element_pile(0.03, 0.06));
  World& w = o.w;
  const double rd = 0.03, dl = 1e-4, ce = o.tip + o.r;  // tip element centre height
  const double reach = o.r + rd - dl;
  auto at = [&](double x0, double y0, double deg) {
    const double t = deg * M_PI / 180;
    return add_disc(w, x0 + reach * std::cos(t), y0 + reach * std::sin(t), rd);
  };
  at(o.xl, ce, -90);       // straight under the left tip element
  at(o.xr, ce, -50);       // below the right one, outside
  at(o.xr, ce, 180 + 35);  // below the right one, inside
  at(o.xl, ce, 20);        // on the left tip element's inner side, above its centre: tip, not cap
  const int face = at(o.xl, ce + 0.12, 0);  // on the inner face (element 2): horizontal, no vertical force
  prepare(w);
  const PileForces f = measure(w, o.L, 0);
  const double k = kKn * dl;
  const double s90 = 1.0, s50 = std::sin(50 * M_PI / 180), s35 = std::sin(35 * M_PI / 180), s20 = std::sin(20 * M_PI / 180);
  EXPECT_NEAR(f.r_p_left, k * s90 - k * s20, 1e-6 * k);
  EXPECT_NEAR(f.r_p_right, k * s50 + k * s35, 1e-6 * k);
  EXPECT_NEAR(f.r_p, f.r_p_left + f.r_p_right, 1e-9 * k);
  EXPECT_NEAR(f.r_p_cap, k * (s90 + s50 + s35), 1e-6 * k);
  EXPECT_NEAR(f.r_fi, 0.0, 1e-6 * k);  // the face disc pushes horizontally
  EXPECT_EQ(f.r_fo, 0.0);
  // The face disc (centroid inside, above the tip) is the only soil inside.
  EXPECT_EQ(f.n_inside, 2);  // it and the disc at 20° above the left tip element's centre
  (void)face;
}

// Discs pushed up along a face faster than friction holds: the tangential force is capped at μ k_n δ
// (the normal is horizontal, so the normal force is the bare spring), and the wall is dragged up.
TEST(PileElements, SlidingOnTheFacesBooksToInnerAndOuterFriction) {
  ElementPipe o = element_pipe(three_materials());
  World& w = o.w;
  const double rd = 0.03, dl = 1e-4, reach = o.r + rd - dl;
  const double y5 = o.tip + o.r + 5 * 0.02, y40 = o.tip + o.r + 40 * 0.02;  // element centres 0.13 and 0.83 up
  const int inner = add_disc(w, o.xl + reach, y5 + 0.3, rd);   // element 20 of the left wall, inner side
  const int low = add_disc(w, o.xr + reach, y5, rd);          // right wall, outer side, 0.13 m above the tip
  const int high = add_disc(w, o.xr + reach, y40, rd);        // right wall, outer side, 0.83 m above (> D = 0.4)
  for (int b : {inner, low, high}) w.bvy[w.body_slot[b]] = 5.0;
  prepare(w);
  const PileForces f = measure(w, o.L, 0);
  const double cap = std::tan(23 * M_PI / 180) * kKn * dl;
  EXPECT_NEAR(f.r_fi, cap, 1e-6 * cap);
  EXPECT_NEAR(f.r_fo, 2 * cap, 2e-6 * cap);
  EXPECT_NEAR(f.r_fe, cap, 1e-6 * cap);  // only the low disc is within one diameter of the tip
  EXPECT_EQ(f.r_p, 0.0);
}

// The capsule and the element drawings of the same pipe carry a disc resting under the tip the same:
// gravity reversed, the disc's weight, straight up.
TEST(PileElements, DiscPressedOnATipElementCarriesItsWeight) {
  const Threads one(1);
  World w0 = three_materials();
  w0.params.gy = +9.81;
  ElementPipe o = element_pipe(std::move(w0));
  const double rd = 0.03;
  const int d = add_disc(o.w, o.xl, o.tip - rd - 1e-4, rd);
  advance(o.w, 4000);
  const double m = o.w.bm[o.w.body_slot[d]];
  const PileForces f = measure(o.w, o.L, 0);
  EXPECT_NEAR(f.r_p, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_NEAR(f.r_p_cap, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_EQ(f.r_fi, 0.0);
  EXPECT_EQ(f.r_fo, 0.0);
}

// ---- the joined drawing (pile.wall_model = "capsule_tip"): capsule shaft, element tip ------------

PileSpec capsule_tip_pile(double r = 0.03, double pitch = 0.02, int tip_elements = 2) {
  PileSpec s = element_pile(r, pitch, tip_elements);
  s.wall_model = "capsule_tip";
  return s;
}

TEST(PileCapsuleTip, BuiltAsSpecified) {
  ElementPipe o = element_pipe(three_materials(), capsule_tip_pile());
  const World& w = o.w;
  const Pipe& p = o.L.pipes[0];
  EXPECT_TRUE(p.elements);
  EXPECT_TRUE(p.capsule_shaft);
  // Two tip elements per wall (30 mm radius, 20 mm pitch, the lowest bottom at the tip), nothing else.
  ASSERT_EQ(p.n_wall, 2);
  const int slot = w.body_slot[p.body];
  ASSERT_EQ(w.belemn[slot], 4);
  for (int side = 0; side < 2; ++side)
    for (int i = 0; i < 2; ++i) {
      const int e = w.elem_slot[(side == 0 ? p.elem_left : p.elem_right) + i];
      EXPECT_EQ(w.ebody[e], slot);
      EXPECT_DOUBLE_EQ(w.el[e].r, 0.03);
      EXPECT_NEAR(w.el_offset_x[e], side == 0 ? -0.19 : 0.19, 1e-15);
      EXPECT_NEAR(w.el_offset_y[e], 0.03 + 0.02 * i, 1e-15);
    }
  // A capsule of radius t/2 per wall on the same body, from t/2 below the pipe top down to the centre
  // of the upper tip element (0.05 m above the tip), where its end cap lies inside that element.
  for (int sid : {p.seg_left, p.seg_right}) {
    ASSERT_GE(sid, 0);
    const Segment& sg = w.segs[sid];
    EXPECT_EQ(sg.body, p.body);
    EXPECT_DOUBLE_EQ(sg.half_t, 0.01);
    EXPECT_NEAR(sg.end_ay, 1.2 - 0.01, 1e-15);
    EXPECT_NEAR(sg.end_by, 0.05, 1e-15);
    EXPECT_NEAR(std::fabs(sg.end_ax), 0.19, 1e-15);
  }
  // The inside is the shaft's: between the plates' inner faces, D/2 − t from the axis.
  EXPECT_NEAR(p.inner_half_width(), 0.2 - 0.02, 1e-15);
  const PileLayout back = layout_from_json(layout_to_json(o.L), w, "test");
  EXPECT_EQ(back.wall_model, "capsule_tip");
  EXPECT_TRUE(back.pipes[0].capsule_shaft);
  EXPECT_EQ(back.pipes[0].seg_left, p.seg_left);
  EXPECT_EQ(back.pipes[0].n_wall, 2);
  nlohmann::json j = layout_to_json(o.L);
  j["pipes"][0]["seg_left"] = -1;  // the capsule of the left wall missing
  EXPECT_THROW(layout_from_json(j, w, "installed.h5"), InputError);
}

TEST(PileCapsuleTip, ATipElementNarrowerThanTheWallIsAnInputError) {
  World w = three_materials();
  add_box(w, 3.0, 2.5);
  PileSpec s = capsule_tip_pile(0.01, 0.02, 1);  // radius 0.01 = t/2: no wider than the plate
  try {
    make_layout(s, measure_chamber(w), kPile, "scene.json");
    FAIL() << "a tip element no wider than the wall was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.element_radius");
  }
  EXPECT_EQ(default_scene({"pile.wall_model=capsule_tip"}).pile.wall_model, "capsule_tip");
}

// Discs at rest at known overlaps: under the tip element (R_p and R_p_cap, the bare spring k_n δ
// straight up), on the upper tip element's inner side above its centre (R_p, not cap), on the inner
// plate above the tip elements (face), all read with the drawing's own roles.
TEST(PileCapsuleTip, TipOnTheElementsFacesOnTheCapsules) {
  ElementPipe o = element_pipe(three_materials(), capsule_tip_pile(0.03, 0.06, 1));
  World& w = o.w;
  const double rd = 0.03, dl = 1e-4, ce = o.tip + o.r;
  add_disc(w, o.xl, ce - (o.r + rd - dl), rd);                       // straight under the left tip element
  const double t = 30 * M_PI / 180, reach = o.r + rd - dl;
  add_disc(w, o.xr - reach * std::cos(t), ce + reach * std::sin(t), rd);  // right tip element, inside, 30° up
  const double xin = o.xl + 0.01 + rd - dl;                          // on the left plate's inner face, 0.5 m up
  add_disc(w, xin, o.tip + 0.5, rd);
  prepare(w);
  const PileForces f = measure(w, o.L, 0);
  const double k = kKn * dl;
  EXPECT_NEAR(f.r_p_left, k, 1e-6 * k);
  EXPECT_NEAR(f.r_p_right, -k * std::sin(t), 1e-6 * k);
  EXPECT_NEAR(f.r_p_cap, k, 1e-6 * k);
  EXPECT_NEAR(f.r_fi, 0.0, 1e-6 * k);  // the plate disc pushes horizontally
  EXPECT_EQ(f.r_fo, 0.0);
  // Inside (between the plates, above the tip): the plate disc and the one on the right tip element.
  EXPECT_EQ(f.n_inside, 2);
}

// Discs pushed up along the plates faster than friction holds: μ k_n δ on each, inner and outer, and
// the outer one within one diameter of the tip is also R_fe.
TEST(PileCapsuleTip, SlidingOnThePlatesBooksToInnerAndOuterFriction) {
  ElementPipe o = element_pipe(three_materials(), capsule_tip_pile());
  World& w = o.w;
  const double rd = 0.03, dl = 1e-4, half_t = 0.01;
  const int inner = add_disc(w, o.xl + half_t + rd - dl, o.tip + 0.6, rd);
  const int low = add_disc(w, o.xr + half_t + rd - dl, o.tip + 0.2, rd);
  const int high = add_disc(w, o.xr + half_t + rd - dl, o.tip + 0.9, rd);
  for (int b : {inner, low, high}) w.bvy[w.body_slot[b]] = 5.0;
  prepare(w);
  const PileForces f = measure(w, o.L, 0);
  const double cap = std::tan(23 * M_PI / 180) * kKn * dl;
  EXPECT_NEAR(f.r_fi, cap, 1e-6 * cap);
  EXPECT_NEAR(f.r_fo, 2 * cap, 2e-6 * cap);
  EXPECT_NEAR(f.r_fe, cap, 1e-6 * cap);
  EXPECT_EQ(f.r_p, 0.0);
}

// Gravity reversed, a disc under the tip element comes to rest there: R_p is its weight.
TEST(PileCapsuleTip, DiscPressedOnTheTipElementCarriesItsWeight) {
  const Threads one(1);
  World w0 = three_materials();
  w0.params.gy = +9.81;
  ElementPipe o = element_pipe(std::move(w0), capsule_tip_pile());
  const double rd = 0.03;
  const int d = add_disc(o.w, o.xr, o.tip - rd - 1e-4, rd);
  advance(o.w, 4000);
  const double m = o.w.bm[o.w.body_slot[d]];
  const PileForces f = measure(o.w, o.L, 0);
  EXPECT_NEAR(f.r_p, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_NEAR(f.r_p_right, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_EQ(f.r_fi, 0.0);
  EXPECT_EQ(f.r_fo, 0.0);
}

// ---- the band's drawings: a tip flush with the plate's inner face, joints to the study's count -------

// pile.tip_align = "inner_face": the tip elements move outward until their inner edge is the plate's inner
// face (D/2 − t from the axis), so the plug has no ledge to rest on; the capsule's end cap stays inside the
// element (its inner side flush with it), and a laid-out state reads back with the shift.
TEST(PileBand, TipFlushWithThePlatesInnerFace) {
  PileSpec s = capsule_tip_pile(0.03, 0.02, 1);
  s.tip_align = "inner_face";
  ElementPipe o = element_pipe(three_materials(), s);
  const World& w = o.w;
  const Pipe& p = o.L.pipes[0];
  // D = 0.4, t = 0.02: the inner face 0.18 m from the axis, the element's centre 0.18 + 0.03 = 0.21 m.
  EXPECT_NEAR(p.tip_shift, 0.03 - 0.01, 1e-15);
  for (int side = 0; side < 2; ++side) {
    const int e = w.elem_slot[side == 0 ? p.elem_left : p.elem_right];
    EXPECT_NEAR(std::fabs(w.el_offset_x[e]), 0.21, 1e-15);
    EXPECT_NEAR(std::fabs(w.el_offset_x[e]) - w.el[e].r, 0.5 * 0.4 - 0.02, 1e-15);  // flush: no inner ledge
    const Segment& sg = w.segs[side == 0 ? p.seg_left : p.seg_right];
    EXPECT_NEAR(std::fabs(sg.end_ax) - sg.half_t, 0.18, 1e-15);                       // the plate's inner face
    EXPECT_LE(std::fabs(std::fabs(w.el_offset_x[e]) - std::fabs(sg.end_ax)) + sg.half_t, w.el[e].r + 1e-15);
  }
  EXPECT_NEAR(p.inner_half_width(), 0.18, 1e-15);
  const PileLayout back = layout_from_json(layout_to_json(o.L), w, "test");
  EXPECT_EQ(back.pipes[0].tip_shift, p.tip_shift);
  // A centred tip writes no shift: the layouts of every other drawing keep their bytes.
  ElementPipe c = element_pipe(three_materials(), capsule_tip_pile(0.03, 0.02, 1));
  EXPECT_FALSE(layout_to_json(c.L)["pipes"][0].contains("tip_shift"));
  // Only a tip wider than its plate can be flush with it; a word other than the two is refused.
  try {
    default_scene({"pile.tip_align=inner_face"});
    FAIL() << "tip_align inner_face with element walls was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.tip_align");
  }
  EXPECT_THROW(default_scene({"pile.wall_model=capsule_tip", "pile.tip_align=outer"}), InputError);
}

// A disc resting on the flush tip element from below carries its weight on the tip, as a centred one does.
TEST(PileBand, DiscUnderTheFlushTipCarriesItsWeight) {
  const Threads one(1);
  World w0 = three_materials();
  w0.params.gy = +9.81;
  PileSpec s = capsule_tip_pile(0.03, 0.02, 1);
  s.tip_align = "inner_face";
  ElementPipe o = element_pipe(std::move(w0), s);
  const double rd = 0.03;
  const int d = add_disc(o.w, o.axis + 0.21, o.tip - rd - 1e-4, rd);
  advance(o.w, 4000);
  const double m = o.w.bm[o.w.body_slot[d]];
  const PileForces f = measure(o.w, o.L, 0);
  EXPECT_NEAR(f.r_p, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_NEAR(f.r_p_right, m * 9.81, 1e-9 * m * 9.81);
  EXPECT_EQ(f.r_fi + f.r_fo, 0.0);
}

// Joints drawn to the study's count: pile.joint_elements per joint wall spread over the joint's length
// (the lowest bottom at the tip level, the highest top at the pipe top), and pile.joint_length a joint
// that short with its tip at the row's. The main pipes keep their walls.
TEST(PileBand, JointsToTheStudysCount) {
  for (const auto& [n_el, len] : {std::pair{5, 0.0}, std::pair{0, 0.3}, std::pair{4, 0.5}}) {
    World w = three_materials();
    add_box(w, 6.0, 2.5);
    PileSpec s = element_pile(0.03, 0.02, 1);
    s.layout = "three";
    s.gap = 0.12;
    s.joint_diameter = 0.08;
    s.joint_thickness = 0.01;
    s.joint_elements = n_el;
    s.joint_length = len;
    PileLayout L = make_layout(s, measure_chamber(w), kPile);
    add_piles(w, L, 1.0);
    const double jl = len > 0 ? len : s.length, rj = s.joint_element_radius;
    // By the count, else by the joint's own pitch (0.02 · 0.01 / 0.03) over its length.
    const int want = n_el > 0 ? n_el : 1 + static_cast<int>(std::floor((jl - 2 * rj) / (0.02 / 3) + 1e-9));
    for (const Pipe& p : L.pipes) {
      if (!p.joint()) {
        EXPECT_EQ(p.n_wall, 1 + static_cast<int>(std::floor((s.length - 2 * 0.03) / 0.02 + 1e-9)));
        continue;
      }
      EXPECT_DOUBLE_EQ(p.length, jl);
      ASSERT_EQ(p.n_wall, want);
      const int lo = w.elem_slot[p.elem_left], hi = w.elem_slot[p.elem_left + p.n_wall - 1];
      EXPECT_NEAR(w.el_offset_y[lo] - rj, 0.0, 1e-15);
      if (n_el > 0) EXPECT_NEAR(w.el_offset_y[hi] + rj, jl, 1e-12);  // spread over the whole length
      else EXPECT_LE(w.el_offset_y[hi] + rj, jl + 1e-12);
      EXPECT_DOUBLE_EQ(tip_level(w, p), 1.0);
    }
  }
  // The study's reading: 40 elements a joint wall over 12 m beside the main walls' 200 mm discs every 64 mm.
  World w = three_materials();
  add_box(w, 20.0, 14.0);
  PileSpec s;
  s.layout = "three";
  s.joint_elements = 40;
  PileLayout L = make_layout(s, measure_chamber(w), kPile);
  add_piles(w, L, 5.0);
  for (const Pipe& p : L.pipes) EXPECT_EQ(p.n_wall, p.joint() ? 40 : 1 + static_cast<int>(std::floor(11.8 / 0.064)));
  EXPECT_THROW(default_scene({"pile.joint_elements=1"}), InputError);
  EXPECT_THROW(default_scene({"pile.wall_model=capsule", "pile.joint_elements=40"}), InputError);
  EXPECT_THROW(default_scene({"pile.joint_length=13"}), InputError);
}

// ---- driving speed against the overlap guard -------------------------------------------------------

// A disc at rest struck head-on by the tip of a kinematic capsule wall moving at v (no gravity, no
// dashpots): the largest overlap is v·√(m/k_n), the undamped oscillator's amplitude, whatever dt.
TEST(ImpactOverlap, TipStrikingADiscAtRestFollowsTheClosedForm) {
  const Threads one(1);
  for (double dt : {kDt / 4, kDt / 16}) {  // ≈ 80 and 320 steps per contact
    World w = three_materials(std::tan(23 * M_PI / 180), std::tan(23 * M_PI / 180), 0.0, 0.0);
    w.params.gy = 0;
    w.params.dt = dt;
    w.params.max_overlap_ratio = 2.0;
    add_box(w, 3.0, 2.5);
    PileLayout L = make_layout(small_pile(0.4, 0.02), measure_chamber(w), kPile);
    const double tip = 1.0, r = 0.03, v = 4.0;
    const double xl = L.pipes[0].x - L.pipes[0].wall_offset();
    const int d = add_disc(w, xl, tip - r - 1e-3, r);
    add_piles(w, L, tip);
    set_pile_velocity(w, L, 0.0, -v);
    prepare(w);
    const double m = w.bm[w.body_slot[d]], expect = v * std::sqrt(m / kKn);
    double largest = 0;
    const int n = static_cast<int>(2e-3 / dt);  // 1 mm of approach, then the contact (0.9 ms)
    for (int i = 0; i < n; ++i) {
      step_once(w);
      const double wall_tip = w.by[w.body_slot[L.pipes[0].body]];  // the cap's lowest point
      largest = std::max(largest, (w.by[w.body_slot[d]] + r) - wall_tip);  // slots move on a re-sort
    }
    EXPECT_NEAR(largest, expect, 0.01 * expect) << "dt " << dt;
    // The prediction the installation stage checks: the same closed form over the smallest element.
    const ImpactOverlap io = impact_overlap(w, kPile, v, 0.5);
    EXPECT_EQ(io.bodies, 1u);
    EXPECT_NEAR(io.median, expect / r, 1e-12);
  }
}

// Over a bed of discs and clumps the median grain decides: a disc of radius r and density ρ gives
// v·√(ρπ/k_n) whatever r; a clump of two equal discs √2 times that.
TEST(ImpactOverlap, MedianOverTheBedAndTheSpeedAtTheLimit) {
  World w = three_materials();
  add_box(w, 3.0, 2.5);
  for (int i = 0; i < 3; ++i) add_disc(w, 0.5 + 0.2 * i, 0.5, 0.02 + 0.01 * i);
  for (int i = 0; i < 2; ++i) add_clump(w, 0.5 + 0.3 * i, 1.0, 0.0, 0.03, 0.03);
  const double v = 10.0, disc = v * std::sqrt(kRho * M_PI / kKn);
  const ImpactOverlap io = impact_overlap(w, kPile, v, 0.5);
  EXPECT_EQ(io.bodies, 5u);
  EXPECT_NEAR(io.median, disc, 1e-12 * disc);
  EXPECT_NEAR(io.speed_at_limit, v * 0.5 / disc, 1e-9 * v);
}

// The installation refuses, before any step, a speed whose median impact overlap exceeds the limit,
// naming pile.install_speed and the largest speed the bed takes; a raised limit lets it run.
TEST(ImpactOverlap, InstallationRefusesASpeedAboveTheLimitUnlessItIsRaised) {
  const Threads one(1);
  const World& bed = small_bed();
  const ImpactOverlap io = impact_overlap(bed, kPile, 1.0, 0.5);
  ASSERT_GT(io.speed_at_limit, 1.0);
  auto try_install = [&](double speed, double limit) {
    World w = bed;
    w.params.max_overlap_ratio = limit;
    PileSpec ps = small_pile();
    ps.install_speed = speed;
    ps.install_depth = 0.1;
    const Chamber ch = measure_chamber(w);
    PileLayout L = make_layout(ps, ch, kPile);
    StageState st;
    begin_install(w, L, st, ps, measure_surface(w, ch), "scene.json");
  };
  try {
    try_install(1.1 * io.speed_at_limit, 0.5);
    FAIL() << "a speed above the impact limit was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "pile.install_speed");
    EXPECT_NE(std::string(e.what()).find("numerics.max_overlap_ratio"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(try_install(0.9 * io.speed_at_limit, 0.5));
  EXPECT_NO_THROW(try_install(1.1 * io.speed_at_limit, 1.0));
  // The scene carries the limit (numerics.max_overlap_ratio) and refuses one outside (0, 2].
  EXPECT_DOUBLE_EQ(default_scene({"numerics.max_overlap_ratio=1.0"}).numerics.max_overlap_ratio, 1.0);
  try {
    default_scene({"numerics.max_overlap_ratio=3"});
    FAIL() << "an overlap limit beyond the diameter was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "numerics.max_overlap_ratio");
  }
}

// ---- the plug ------------------------------------------------------------------------------------

// A stack of five discs of radius 0.05 inside the pipe, the lowest resting 0.02 m above the tip level:
// the plug's top is 0.02 + 10 r above the tip, whatever wall is drawn.
// The element walls through install, a checkpoint, cure and load: the same bits on one and two threads,
// the driving record's averages between the row's instantaneous extremes, the ledger closed.
TEST(PileElements, PipelineSameNumbersOnOneAndTwoThreads) {
  const Threads one(1);
  const Pipeline& a = pipeline(1, "open", true, "elements");
  const Pipeline& b = pipeline(2, "open", true, "elements");
  print(a, "elements, short, 1 thread");
  EXPECT_TRUE(a.layout.pipes[0].elements);
  EXPECT_GT(a.install.series.at("p0_total").back(), 0.0);
  EXPECT_EQ(a.install.series, b.install.series);
  EXPECT_EQ(a.cure.series, b.cure.series);
  EXPECT_EQ(a.load.series, b.load.series);
  EXPECT_EQ(a.final_x, b.final_x);
  EXPECT_LT(a.l_install.err_rel, 0.05);
  EXPECT_LT(a.l_load.err_rel, 0.05);
  // The averaged driving record: every row but the first averages at least one step, and the series
  // have one value per row.
  const auto& s = a.install.series;
  ASSERT_EQ(s.at("p0_total_avg").size(), s.at("depth").size());
  ASSERT_EQ(s.at("p0_ifr").size(), s.at("depth").size());
  EXPECT_EQ(s.at("drive_acc").size(), 4u);
}

// An element-wall installation stopped after a rolling checkpoint and resumed from it ends with the
// same driving record, running sums included, bit for bit, as one that ran straight through.
TEST(PileElements, InstallationResumedFromARollingCheckpointIsBitIdentical) {
  const Threads one(1);
  PileSpec ps = bed_pile("elements");
  ps.install_depth = 0.1;
  auto start = [&](World& w, StageState& st) {
    w = small_bed();
    const Chamber ch = measure_chamber(w);
    PileLayout L = make_layout(ps, ch, kPile);
    return begin_install(w, L, st, ps, measure_surface(w, ch));
  };
  World a;
  StageState sa;
  const Phase pa = start(a, sa);
  run_quietly(a, pa, sa, "install");

  const std::filesystem::path dir = temp_dir();
  RunOptions o;
  o.checkpoint_path = (dir / "installed.partial.h5").string();
  o.progress = [](const RunProgress&) {};
  World b;
  StageState sb;
  const Phase pb = start(b, sb);
  o.total_steps = pb.steps;
  o.checkpoint_every_steps = pb.steps / 2;
  const std::int64_t stop = b.step + pb.steps / 2 + 37;  // between two rows, after the checkpoint
  attach(pb, o);
  o.on_forces = [&](const World& w, StageState& st) {  // inside the step that ends at `stop`, fused
    pb.on_forces(w, st);
    if (w.step + 1 == stop) throw std::runtime_error("killed");
  };
  EXPECT_THROW(run_steps(b, o, sb, make_provenance("install")), std::runtime_error);

  World c;
  StageState sc;
  const Phase pc = start(c, sc);
  attach(pc, o);
  const RunResult r = resume_or_start(c, sc, make_provenance("install"), o, true);
  std::filesystem::remove_all(dir);
  EXPECT_TRUE(r.resumed);
  EXPECT_EQ(sa.series.at("p0_total_avg"), sc.series.at("p0_total_avg"));
  EXPECT_EQ(sa.series.at("p0_plug_length"), sc.series.at("p0_plug_length"));
  EXPECT_EQ(sa.series.at("drive_acc"), sc.series.at("drive_acc"));
  for (const auto& [name, v] : sa.series) {
    if (name.rfind("ledger_", 0) != 0) {
      EXPECT_EQ(v, sc.series.at(name)) << name;
    }
  }
  ASSERT_EQ(a.n_bodies(), c.n_bodies());
  for (std::size_t id = 0; id < a.n_bodies(); ++id) {  // by stable id: a resumed world has its own slot order
    EXPECT_EQ(a.bx[a.body_slot[id]], c.bx[c.body_slot[id]]) << id;
    EXPECT_EQ(a.by[a.body_slot[id]], c.by[c.body_slot[id]]) << id;
  }
}

TEST(PlugMeasure, LengthOfAScriptedColumn) {
  for (const char* model : {"capsule", "elements"}) {
    SCOPED_TRACE(model);
    World w = three_materials();
    add_box(w, 3.0, 2.5);
    PileSpec s = std::string(model) == "capsule" ? small_pile(0.4, 0.02) : element_pile();
    PileLayout L = make_layout(s, measure_chamber(w), kPile);
    add_piles(w, L, 1.0);
    for (int j = 0; j < 5; ++j) add_disc(w, L.pipes[0].x, 1.0 + 0.02 + 0.05 + 0.1 * j, 0.05);
    add_disc(w, 0.4, 2.0, 0.05);  // outside: not plug
    prepare(w);
    const PileForces f = measure(w, L, 0);
    EXPECT_EQ(f.n_inside, 5);
    EXPECT_NEAR(f.plug_length, 0.52, 1e-12);
  }
}

TEST(PlugMeasure, FillingRatiosOfPrescribedSequences) {
  // Half-coring to 1 m, then plugged: IFR 0.5 per row, then 0; over the last metre 0 ("plugged").
  std::vector<double> depth, half, full;
  for (int i = 0; i <= 20; ++i) {
    const double z = 0.1 * i - 0.05;  // the first row with the tip above the surface
    depth.push_back(z);
    half.push_back(z <= 0 ? 0.0 : std::min(z, 0.95) * 0.5);
    full.push_back(std::max(z, 0.0));
  }
  EXPECT_EQ(ifr_at(depth, half, 0), 0.0);
  EXPECT_NEAR(ifr_at(depth, half, 5), 0.5, 1e-12);
  EXPECT_NEAR(ifr_at(depth, half, 15), 0.0, 1e-12);
  EXPECT_EQ(plr_at(depth, half, 0), 0.0);  // tip above the surface
  EXPECT_NEAR(plr_at(depth, half, 20), 0.475 / 1.95, 1e-12);
  EXPECT_NEAR(ifr_over_last(depth, half, 1.0), 0.0, 1e-12);
  EXPECT_STREQ(plug_mode(ifr_over_last(depth, half, 1.0)), "plugged");
  EXPECT_NEAR(ifr_over_last(depth, half, 1.5), (0.475 - 0.225) / 1.5, 1e-12);  // from the row at 0.45 m
  EXPECT_STREQ(plug_mode(ifr_over_last(depth, full, 1.0)), "coring");
  EXPECT_NEAR(ifr_over_last(depth, full, 1.0), 1.0, 1e-12);
  EXPECT_STREQ(plug_mode(0.5), "partially plugged");
}

// The load beneath the tip, on soil contacts alone: two frictionless stacks of two discs, one under
// the left wall and one under the axis, each on a fixed support, wholly below the tip. A contact
// carries the weight above it (2 m g between support and lower disc, m g between the discs) across
// every line its branch spans, so with the whole of both branches in the window each stack adds
// (2 m g h₁ + m g h₂) / window, h the branches' heights — independently of the pipe's walls.
TEST(RingCore, StacksUnderTheWallAndUnderTheCore) {
  const Threads one(1);
  World w = three_materials(0.0, 0.0, 3.9e4, 1.9e4);
  add_box(w, 3.0, 2.5);
  PileSpec s = small_pile(0.4, 0.02);
  s.ring_window = 0.5;
  s.ring_margin = 0.05;  // ring: 0.13 <= |x - axis| <= 0.25
  PileLayout L = make_layout(s, measure_chamber(w), kPile);
  const double tip = 1.0, ax = L.pipes[0].x, r = 0.05;
  add_piles(w, L, tip);
  std::vector<int> ids;
  for (double x : {ax - 0.19, ax}) {
    ids.push_back(add_disc(w, x, tip - 0.45, r, BodyKind::Fixed, kBoundary));
    ids.push_back(add_disc(w, x, tip - 0.35 - 1e-5, r));
    ids.push_back(add_disc(w, x, tip - 0.25 - 2e-5, r));
  }
  settle(w, 600);
  advance(w, 10);
  EXPECT_LT(kinetic(w), 1e-12);
  const double m = kRho * M_PI * r * r, g = 9.81;
  auto y = [&](int id) { return w.by[w.body_slot[id]]; };
  auto want = [&](int k) {
    return (2 * m * g * (y(ids[k + 1]) - y(ids[k])) + m * g * (y(ids[k + 2]) - y(ids[k + 1]))) / 0.5;
  };
  const PileForces f = measure(w, L, 0);
  EXPECT_NEAR(f.ring, want(0), 1e-6 * want(0));
  EXPECT_NEAR(f.core, want(3), 1e-6 * want(3));
  EXPECT_NEAR(f.ring_share(), 0.5, 1e-5);
  // A window 0.3 m deep holds the top 0.05 m of the upper branch only.
  L.ring_window = 0.3;
  const PileForces h = measure(w, L, 0);
  const double part = m * g * (y(ids[2]) - (tip - 0.3)) / 0.3;
  EXPECT_NEAR(h.ring, part, 1e-6 * part);
}


// ---- far field ----------------------------------------------------------------------------------

// The bodies frozen are exactly those whose every element lies farther than the distance from the row's
// box (outer faces, from the tip up), measured as Euclidean distance (a corner body counts its diagonal),
// worked out by hand below; they become fixed, at rest, driven, and two of them touching get no contact.
TEST(FarField, FreezesExactlyTheBodiesBeyondTheDistance) {
  OnePipe o = one_pipe(three_materials());
  World& w = o.w;
  const double x1 = o.L.pipes[0].x + 0.2, xa = o.L.pipes[0].x, r = 0.04, d = 0.3;
  const int side_far = add_disc(w, x1 + 0.5, 1.5, r);            // 0.5 - r = 0.46 > 0.3: frozen
  const int side_near = add_disc(w, x1 + 0.2, 1.5, r);           // 0.16: free
  const int below = add_disc(w, xa, o.tip - 0.6, r);             // 0.56 below the tip: frozen
  const int corner = add_disc(w, x1 + 0.3, o.tip - 0.3, r);      // hypot 0.424 - r = 0.384: frozen (each axis 0.26)
  const int corner_near = add_disc(w, x1 + 0.2, o.tip - 0.2, r); // hypot 0.283 - r = 0.243: free
  const int inside = add_disc(w, xa, 1.5, r);                    // inside the pipe: free
  const int touching = add_disc(w, x1 + 0.5 + 2 * r - 1e-4, 1.5, r);  // touches side_far, far too: frozen
  const int clump = add_clump(w, x1 + 0.32, 1.8, 0.0, r, 0.1);   // elements at 0.27 and 0.37 (- r): free
  w.bvx[w.body_slot[side_far]] = 0.3;
  w.bw[w.body_slot[side_far]] = 2.0;
  prepare(w);
  auto touching_pair = [&](int a, int b) {
    for (std::size_t k = 0; k < w.n_cc; ++k) {
      const auto p = body_id_of_element(w, w.contacts[k].a), q = body_id_of_element(w, w.contacts[k].b);
      if ((p == a && q == b) || (p == b && q == a)) return true;
    }
    return false;
  };
  ASSERT_TRUE(touching_pair(side_far, touching));

  const FarFieldResult res = freeze_far_field(w, o.L, d);
  EXPECT_EQ(res.frozen, 4);
  EXPECT_DOUBLE_EQ(res.x0, xa - 0.2);
  EXPECT_DOUBLE_EQ(res.x1, x1);
  EXPECT_DOUBLE_EQ(res.y0, o.tip);
  for (int id : {side_far, below, corner, touching}) {
    const int b = w.body_slot[id];
    EXPECT_EQ(w.bkind[b], BodyKind::Fixed) << id;
    EXPECT_EQ(w.bvx[b], 0.0);
    EXPECT_EQ(w.bw[b], 0.0);
    EXPECT_EQ(w.binvm[b], 0.0);
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) EXPECT_EQ(w.el[k].driven, 1);
  }
  for (int id : {side_near, corner_near, inside, clump}) EXPECT_EQ(w.bkind[w.body_slot[id]], BodyKind::Dynamic) << id;
  EXPECT_FALSE(w.list_valid);
  prepare(w);
  EXPECT_FALSE(touching_pair(side_far, touching));  // two frozen bodies: no contact computed
  // A larger distance freezes none of the rest and leaves the world as it was (its forces still valid:
  // recomputed, they would change the bits); a distance must be positive.
  ASSERT_TRUE(w.list_valid && w.forces_valid);
  EXPECT_EQ(freeze_far_field(w, o.L, 1.0).frozen, 0);
  EXPECT_TRUE(w.list_valid && w.forces_valid);
  EXPECT_THROW(freeze_far_field(w, o.L, 0.0), Error);
}

// A column of discs beside the pipe, its lower part below the frozen depth: the frozen discs do not move
// by one bit over 4,000 steps, the free ones above settle on them, the top frozen disc carries their weight
// (the closed form Σ m g), and the ledger closes.
TEST(FarField, AFrozenBaseCarriesTheFreeColumnAndTheLedgerCloses) {
  const Threads one(1);
  OnePipe o = one_pipe(three_materials());
  World& w = o.w;
  const double r = 0.04, x = o.L.pipes[0].x + 0.2 + 0.1;
  std::vector<int> col;
  for (int i = 0; i < 20; ++i) col.push_back(add_disc(w, x, r + 2 * r * i - 1e-5 * i, r));
  prepare(w);
  // Frozen below tip − 0.3 − r = 0.66 (centres): discs 0..7 (centre 0.04 + 0.08 i − 1e-5 i < 0.66).
  const FarFieldResult res = freeze_far_field(w, o.L, 0.3);
  ASSERT_EQ(res.frozen, 8);
  for (int i = 0; i < 20; ++i)
    EXPECT_EQ(w.bkind[w.body_slot[col[i]]], i < 8 ? BodyKind::Fixed : BodyKind::Dynamic) << i;
  std::vector<double> x0, y0;
  for (int i = 0; i < 8; ++i) x0.push_back(w.bx[w.body_slot[col[i]]]), y0.push_back(w.by[w.body_slot[col[i]]]);
  prepare(w);
  reset_ledger(w);
  RunOptions ro;
  ro.total_steps = 4000;
  ro.progress = [](const RunProgress&) {};
  StageState st;
  run_steps(w, ro, st, make_provenance("cure"));
  for (int i = 0; i < 8; ++i) {
    EXPECT_EQ(w.bx[w.body_slot[col[i]]], x0[i]);
    EXPECT_EQ(w.by[w.body_slot[col[i]]], y0[i]);
  }
  double weight = 0;
  for (int i = 8; i < 20; ++i) weight += w.bm[w.body_slot[col[i]]] * -w.params.gy;
  double fy = 0;
  for (std::size_t k = 0; k < w.n_cc; ++k) {
    const auto a = body_id_of_element(w, w.contacts[k].a), b = body_id_of_element(w, w.contacts[k].b);
    if (a == col[7] && b == col[8]) fy -= w.cforce[k].fy;  // force on a (the frozen disc) from b
    if (a == col[8] && b == col[7]) fy += w.cforce[k].fy;  // force on the free disc from the frozen one
  }
  EXPECT_NEAR(fy, weight, 0.01 * weight);
  const Ledger& L = evaluate_ledger(w);
  EXPECT_LT(std::fabs(L.err_rel), 5e-3);
}

}  // namespace
}  // namespace pilebed
