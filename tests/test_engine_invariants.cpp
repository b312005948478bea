// Engine invariants: Newton III, cell grid = brute force, re-sort and thread
// count change no bit, the energy ledger closes, guards stop bad runs.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>

#include "core/base/error.hpp"
#include "core/engine/pair_forces.hpp"
#include "core/phases/run_loop.hpp"
#include "scenes.hpp"

using namespace pilebed;
using namespace pilebed::testing;

namespace {

const ContactParams kBearing = law(6.9e8, 1.2e8, 480, 200, std::tan(23 * M_PI / 180));

// Body state by stable id, as raw bits.
std::vector<double> state_by_id(const World& w) {
  std::vector<double> s;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    for (double v : {w.bx[b], w.by[b], w.bth[b], w.bc[b], w.bs[b], w.bvx[b], w.bvy[b], w.bw[b], w.bfx[b], w.bfy[b], w.btq[b]})
      s.push_back(v);
  }
  return s;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

World dense(bool clumps, unsigned seed = 7) { return dense_bed(30, 30, 0.04, 0.05, 2640, kBearing, 1e-5, clumps, seed); }

// Adds a kinematic pile wall (one capsule) moving down into the bed.
void add_moving_wall(World& w, double x, double ytop, double len, double vy) {
  const int body = w.add_body(BodyKind::Kinematic, x, ytop, 0, 0, 0, {}, {}, {}, {});
  Segment s;
  s.body = body;
  s.end_ax = 0; s.end_ay = 0; s.end_bx = 0; s.end_by = -len;
  s.half_t = 0.011;
  s.mat = 0;
  s.pile = 0;
  w.add_segment(s);
  w.bvy[w.body_slot[body]] = vy;
}

}  // namespace

TEST(NewtonIII, ContactForcesCancelAndCarryNoNetTorque) {
  World w = dense(true);
  w.planes.clear();  // only soil–soil contacts: internal forces
  w.params.gy = 0;
  advance(w, 200);
  double fx = 0, fy = 0, tq = 0, fabs_sum = 0, tabs_sum = 0;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    fx += w.bfx[b]; fy += w.bfy[b];
    tq += w.btq[b] + (w.bx[b] * w.bfy[b] - w.by[b] * w.bfx[b]);
    fabs_sum += std::hypot(w.bfx[b], w.bfy[b]);
    tabs_sum += std::fabs(w.btq[b]) + std::fabs(w.bx[b] * w.bfy[b] - w.by[b] * w.bfx[b]);
  }
  ASSERT_GT(fabs_sum, 0);
  EXPECT_LT(std::hypot(fx, fy), 1e-12 * fabs_sum);
  EXPECT_LT(std::fabs(tq), 1e-12 * tabs_sum);
  // Per contact: a and b receive equal and opposite forces, and the torques
  // about the contact point vanish (the force acts at one point).
  for (std::size_t k = 0; k < w.n_cc; ++k) {
    const ContactGeometry g = contact_geometry(w, k);
    if (!g.touching) continue;
    const Contact& c0 = w.contacts[k];
    const ContactForce& c = w.cforce[k];
    const ElemHot &a = w.el[c0.a], &b = w.el[c0.b];
    const double ta = (g.px - a.x) * c.fy - (g.py - a.y) * c.fx;
    const double tb = (g.px - b.x) * (-c.fy) - (g.py - b.y) * (-c.fx);
    EXPECT_NEAR(ta, c.ta, 1e-9 * (std::fabs(c.ta) + 1e-6));
    EXPECT_NEAR(tb, c.tb, 1e-9 * (std::fabs(c.tb) + 1e-6));
  }
}

TEST(CellGrid, ContactSetEqualsBruteForce) {
  for (unsigned seed : {1u, 2u, 3u, 4u}) {
    World w = dense(seed % 2 == 0, seed);
    add_moving_wall(w, 0.7, 3.7, 1.0, -20.0);
    // A few fixed boundary circles of a larger radius, as in the chamber.
    for (int i = 0; i < 10; ++i) add_disc(w, -0.16, 0.125 + 0.25 * i, 0.125, 2640, BodyKind::Fixed);
    prepare(w);
    for (int round = 0; round < 5; ++round) {
      EXPECT_EQ(touching_keys(w), brute_force_touching(w)) << "seed " << seed << " round " << round;
      advance(w, 300);
    }
  }
}

// The neighbour list is built in blocks of elements shared out among the threads and its keys sorted in two
// halves side by side: on a bed of many blocks
// (15,000 elements, 8 blocks, over 8,192 candidates: every parallel path) one and two threads must give the
// same list in the same order, and the list must be what its definition says, checked by brute force.
TEST(CellGrid, TheListIsTheSameOnOneAndTwoThreadsAndIsWhatItsDefinitionSays) {
  World w1 = dense_bed(100, 100, 0.04, 0.05, 2640, kBearing, 1e-5, true, 11);
  World w2 = dense_bed(100, 100, 0.04, 0.05, 2640, kBearing, 1e-5, true, 11);
  add_moving_wall(w1, 2.0, 9.9, 1.0, -20.0);  // just above the bed's top (about 8.85 m), reaching it
  add_moving_wall(w2, 2.0, 9.9, 1.0, -20.0);
  ASSERT_GT(w1.n_elements(), 2 * 2048u);
  for (int round = 0; round < 2; ++round) {
    omp_set_num_threads(1);
    if (round == 0) {
      prepare(w1);
    } else {
      advance(w1, 400);
    }
    omp_set_num_threads(2);
    if (round == 0) {
      prepare(w2);
    } else {
      advance(w2, 400);
    }
    SCOPED_TRACE("round " + std::to_string(round));
    ASSERT_GT(w1.contacts.size(), 8192u);
    EXPECT_EQ(w1.ckey, w2.ckey);
    EXPECT_EQ(w1.corder, w2.corder);
    // Element pairs: every pair of two bodies, not both driven, within r_a + r_b + skin at the positions of
    // the last rebuild, and no other.
    const World& w = w1;
    std::vector<std::uint64_t> want, got(w.ckey.begin(), w.ckey.begin() + static_cast<std::ptrdiff_t>(w.n_cc));
    for (std::size_t i = 0; i < w.n_elements(); ++i)
      for (std::size_t j = i + 1; j < w.n_elements(); ++j) {
        if (w.ebody[i] == w.ebody[j] || (w.el[i].driven && w.el[j].driven)) continue;
        const double dx = w.xref[j] - w.xref[i], dy = w.yref[j] - w.yref[i];
        const double cut = w.el[i].r + w.el[j].r + w.params.skin;
        if (dx * dx + dy * dy < cut * cut)
          want.push_back(contact_key(std::min(w.eid[i], w.eid[j]), std::max(w.eid[i], w.eid[j])));
      }
    std::sort(want.begin(), want.end());
    std::sort(got.begin(), got.end());
    EXPECT_EQ(got, want);
    // Key order: ascending, every contact once.
    ASSERT_EQ(w.corder.size(), w.contacts.size());
    for (std::size_t q = 1; q < w.corder.size(); ++q) ASSERT_LT(w.ckey[w.corder[q - 1]], w.ckey[w.corder[q]]) << q;
    // Each range of the list in key order (the order the force pass adds into the element sums), every key
    // that of its two sides' ids.
    const std::size_t lo[3] = {0, w.n_cc, w.n_cc + w.n_cs}, hi[3] = {w.n_cc, w.n_cc + w.n_cs, w.contacts.size()};
    for (int r = 0; r < 3; ++r)
      for (std::size_t k = lo[r] + 1; k < hi[r]; ++k) ASSERT_LT(w.ckey[k - 1], w.ckey[k]) << "range " << r << " at " << k;
    for (std::size_t k = 0; k < w.n_cc; ++k)
      ASSERT_EQ(w.ckey[k], contact_key(w.eid[w.contacts[k].a], w.eid[w.contacts[k].b])) << k;
  }
  EXPECT_TRUE(same_bits(state_by_id(w1), state_by_id(w2)));
}

// The force pass adds each contact into its elements' sums as it walks the list in key order, two threads
// each taking a run of it and putting aside what they add to an element the other's run met first. A second
// method, the gather this replaced: every element's contacts sorted by partner id and summed from the stored
// contact forces, then the elements in local order with their moments. On one and two threads, the body
// forces must be those bits, and the two-thread pass must have put contributions aside (else its path went
// untested). The scene: 12,000 discs on a triangular lattice, each pressed into its six neighbours (a sum of
// two terms is the same in either order: it takes three to tell orders apart), over a floor and between
// side walls (plane contacts), a pile wall driven into them (segment contacts).
TEST(ElementSums, AreEachElementsContactsInPartnerIdOrderOnAnyThreadCount) {
  for (int threads : {1, 2}) {
    SCOPED_TRACE("threads " + std::to_string(threads));
    omp_set_num_threads(threads);
    World w = one_material(kBearing, 1e-5);
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> ur(0.051, 0.054), jit(-0.002, 0.002);
    const int nx = 120, ny = 100;
    const double s = 0.1;
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        add_disc(w, (i + 0.5 + 0.5 * (j & 1)) * s + jit(rng), 0.0535 + j * s * std::sqrt(3.0) / 2 + jit(rng), ur(rng), 2640);
    w.add_plane({0, 0, 0, 0, 1, 0});
    w.add_plane({0, 0, 0, 1, 0, 0});
    w.add_plane({0, (nx + 0.5) * s + 0.005, 0, -1, 0, 0});
    const double top = 0.0535 + (ny - 1) * s * std::sqrt(3.0) / 2 + 0.056;  // above the top row's discs
    // The wall's capsule (half thickness 11 mm) 1 mm above them, 5 mm into them at the end.
    add_moving_wall(w, 6.0, top + 0.012 + 1.0, 1.0, -2.0);
    advance(w, 300);
    ASSERT_GT(w.n_cs, 0u);
    ASSERT_GT(w.n_cp, 0u);
    if (threads == 2) {
      ASSERT_EQ(w.scatter.chunks, 2);
      EXPECT_GT(std::count_if(w.scatter.spill.begin(), w.scatter.spill.end(), [](std::uint8_t s) { return s != 0; }), 0);
    }
    struct Entry {
      std::uint32_t partner;
      double fx, fy, t;
    };
    std::vector<std::vector<Entry>> by_elem(w.n_elements());
    for (std::size_t k = 0; k < w.contacts.size(); ++k) {
      const Contact& c = w.contacts[k];
      const ContactForce& f = w.cforce[k];
      const std::uint32_t pb = k < w.n_cc ? static_cast<std::uint32_t>(w.eid[c.b])
                               : k < w.n_cc + w.n_cs ? kSegmentIdBase + static_cast<std::uint32_t>(w.segs[c.b].id)
                                                     : kPlaneIdBase + static_cast<std::uint32_t>(w.planes[c.b].id);
      by_elem[c.a].push_back({pb, f.fx, f.fy, f.ta});
      if (k < w.n_cc) by_elem[c.b].push_back({static_cast<std::uint32_t>(w.eid[c.a]), -f.fx, -f.fy, f.tb});
    }
    int dynamic = 0, mismatched = 0;
    for (std::size_t b = 0; b < w.n_bodies(); ++b) {
      if (w.bkind[b] != BodyKind::Dynamic) continue;
      ++dynamic;
      double fx = 0, fy = 0, tq = 0;
      for (int e = w.belem0[b]; e < w.belem0[b] + w.belemn[b]; ++e) {
        std::vector<Entry>& v = by_elem[e];
        std::sort(v.begin(), v.end(), [](const Entry& p, const Entry& q) { return p.partner < q.partner; });
        double ex = 0, ey = 0, et = 0;
        for (const Entry& x : v) { ex += x.fx; ey += x.fy; et += x.t; }
        const double rx = w.el[e].x - w.bx[b], ry = w.el[e].y - w.by[b];
        fx += ex;
        fy += ey;
        tq += et + (rx * ey - ry * ex);
      }
      const double want[3] = {fx, fy, tq}, got[3] = {w.bfx[b], w.bfy[b], w.btq[b]};
      mismatched += std::memcmp(want, got, sizeof want) != 0;
    }
    EXPECT_EQ(dynamic, nx * ny);
    EXPECT_EQ(mismatched, 0) << "of " << dynamic << " dynamic bodies";
    // The scene tells orders apart: each element's contacts summed the other way round differ in many.
    int differ_reversed = 0;
    for (const std::vector<Entry>& v : by_elem) {
      double fwd = 0, rev = 0;
      for (const Entry& x : v) fwd += x.fx;
      for (auto it = v.rbegin(); it != v.rend(); ++it) rev += it->fx;
      differ_reversed += fwd != rev;
    }
    EXPECT_GT(differ_reversed, nx * ny / 10);
  }
  omp_set_num_threads(2);
}

TEST(Resort, ChangesNoBit) {
  World a = dense(true), b = dense(true);
  a.params.resort_every = 0;
  b.params.resort_every = 1;  // re-sort at every rebuild
  add_moving_wall(a, 0.7, 3.7, 1.0, -20.0);
  add_moving_wall(b, 0.7, 3.7, 1.0, -20.0);
  prepare(b);
  resort_bodies(b);  // and once more up front, so the slot orders surely differ
  advance(a, 2000);
  advance(b, 2000);
  ASSERT_GT(b.n_rebuilds, 2);
  EXPECT_TRUE(same_bits(state_by_id(a), state_by_id(b)));
  EXPECT_EQ(std::memcmp(&a.ledger, &b.ledger, sizeof(Ledger)), 0);
}

TEST(Threads, OneAndTwoThreadsGiveIdenticalBits) {
  std::vector<double> s1, s2;
  Ledger l1, l2;
  for (int t : {1, 2}) {
    omp_set_num_threads(t);
    World w = dense(true);
    add_moving_wall(w, 0.7, 3.7, 1.0, -20.0);
    advance(w, 2000);
    evaluate_ledger(w);
    (t == 1 ? s1 : s2) = state_by_id(w);
    (t == 1 ? l1 : l2) = w.ledger;
  }
  omp_set_num_threads(2);
  ASSERT_NE(l1.w_bnd, 0.0);  // the wall reached the bed: walls are part of the comparison
  EXPECT_TRUE(same_bits(s1, s2));
  EXPECT_EQ(std::memcmp(&l1, &l2, sizeof(Ledger)), 0);
}

TEST(Advance, FusedStepsEqualSingleSteps) {
  // advance() fuses the end of one step with the start of the next; that must
  // be the same arithmetic as stepping one at a time.
  World a = dense(true), b = dense(true);
  add_moving_wall(a, 0.7, 3.7, 1.0, -20.0);
  add_moving_wall(b, 0.7, 3.7, 1.0, -20.0);
  advance(a, 1500);
  prepare(b);
  for (int i = 0; i < 1500; ++i) step_once(b);
  EXPECT_TRUE(same_bits(state_by_id(a), state_by_id(b)));
  evaluate_ledger(a);
  evaluate_ledger(b);
  EXPECT_EQ(std::memcmp(&a.ledger, &b.ledger, sizeof(Ledger)), 0);
}

// The ledger's spring energy against a hand-built scene: three discs of radius 0.05 m resting 1 mm into the
// floor, A and B 0.0995 m apart (0.5 mm of overlap, a tangential spring of 123 N set by hand), C 0.11 m
// beyond B (a candidate apart, within the skin: it books nothing). ½·kn·δ² per overlap plus fs²/2ks.
TEST(Energy, SpringEnergyOfAHandBuiltSceneIsTheClosedForm) {
  World w = one_material(kBearing, 1e-5);
  const double r = 0.05;
  const int a = add_disc(w, 0.0, 0.049, r, 2640), b = add_disc(w, 0.0995, 0.049, r, 2640);
  add_disc(w, 0.0995 + 0.11, 0.049, r, 2640);
  w.add_plane({0, 0, 0, 0, 1, 0});
  prepare(w);
  const int ea = w.belem0[w.body_slot[a]], eb = w.belem0[w.body_slot[b]];
  int pairs = 0;
  for (std::size_t k = 0; k < w.n_cc; ++k) {
    Contact& c = w.contacts[k];
    if ((c.a == ea && c.b == eb) || (c.a == eb && c.b == ea)) {
      c.fs = 123.0;
      ++pairs;
    }
  }
  ASSERT_EQ(pairs, 1);
  ASSERT_EQ(w.n_cc, 2u);  // A–B touching, B–C apart
  const double expected = 0.5 * kBearing.kn * (3 * 1e-3 * 1e-3 + 0.5e-3 * 0.5e-3) + 123.0 * 123.0 / (2 * kBearing.ks);
  EXPECT_NEAR(evaluate_ledger(w).e_strain, expected, 1e-9 * expected);
}

TEST(Energy, ElasticFrictionlessBedConservesEnergy) {
  World w = dense_bed(20, 20, 0.04, 0.05, 2640, law(6.9e8, 1.2e8, 0, 0, 0), 1e-5, true);
  prepare(w);
  const Ledger L0 = evaluate_ledger(w);
  const double E0 = L0.e_pot + L0.e_kin + L0.e_strain;
  const double scale = L0.e_kin + L0.e_strain;  // the energy that moves around
  double worst = 0;
  for (int i = 0; i < 100; ++i) {
    advance(w, 1000);
    const Ledger& L = evaluate_ledger(w);
    worst = std::max(worst, std::fabs(L.e_pot + L.e_kin + L.e_strain - E0));
    EXPECT_EQ(L.d_visc, 0.0);
    EXPECT_EQ(L.d_fric, 0.0);
  }
  EXPECT_LT(worst / scale, 0.01) << "drift " << worst << " J of " << scale << " J";
}

TEST(Energy, LedgerClosesForADissipativeBedSettling) {
  World w = dense(true);
  prepare(w);
  reset_ledger(w);
  advance(w, 20000);
  const Ledger& L = evaluate_ledger(w);
  EXPECT_GT(L.d_fric, 0);
  EXPECT_GT(L.d_visc, 0);
  EXPECT_LT(L.err_rel, 0.01) << "err " << L.err_abs << " J";
}

TEST(Energy, LedgerClosesForADiscGrazingAMovingWall) {
  // A disc meets a wall sliding past it at a shallow angle: friction, the
  // wall's work and the disc's kinetic energy must balance.
  World w = one_material(kBearing, 1e-6);
  w.params.gy = 0;
  add_disc(w, 0.0, 0.1, 0.05, 2640);
  const int wall = w.add_body(BodyKind::Kinematic, -1.0, 0.0, 0, 0, 0, {}, {}, {}, {});
  Segment s;
  s.body = wall; s.end_ax = 0; s.end_ay = 0; s.end_bx = 2.0; s.end_by = 0; s.half_t = 0.011; s.mat = 0;
  w.add_segment(s);
  w.bvx[w.body_slot[wall]] = 3.0;   // the wall slides along itself
  w.bvy[w.body_slot[wall]] = 0.05;  // and closes in slowly: a shallow approach
  w.bvx[0] = -0.5;
  w.bvy[0] = -0.2;
  prepare(w);
  reset_ledger(w);
  advance(w, 200000);
  const Ledger& L = evaluate_ledger(w);
  ASSERT_GT(std::fabs(L.w_bnd), 0);
  EXPECT_GT(L.d_fric, 0);
  EXPECT_LT(L.err_rel, 0.01) << "W " << L.w_bnd << " dEkin " << L.e_kin - L.e_kin0 << " Dv " << L.d_visc
                             << " Df " << L.d_fric << " err " << L.err_abs;
}

TEST(Guards, TimeStepAboveCriticalIsRefusedWithBothNumbers) {
  World w = dense(true);
  const CriticalStep cs = critical_dt(w);
  w.params.dt = cs.dt_crit;  // stable in theory, above the safety fraction
  try {
    prepare(w);
    FAIL() << "expected a refusal";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("exceeds"), std::string::npos) << m;
    EXPECT_NE(m.find("critical step"), std::string::npos) << m;
  }
  w.params.allow_unstable_dt = true;  // the explicit override
  EXPECT_NO_THROW(prepare(w));
}

TEST(Guards, ExplosiveOverlapIsReportedNotTurnedIntoNaN) {
  World w = one_material(law(1e5, 1e5, 0, 0, 0.3), 1e-4);
  w.params.gy = 0;
  add_disc(w, 0, 0, 0.05, 2640);
  add_disc(w, 0.11, 0, 0.05, 2640);
  w.bvx[1] = -200;  // far too fast for this soft spring and step
  w.params.allow_unstable_dt = true;
  try {
    advance(w, 1000);
    FAIL() << "expected a SimulationError";
  } catch (const SimulationError& e) {
    EXPECT_NE(std::string(e.what()).find("overlap"), std::string::npos) << e.what();
    EXPECT_GE(e.body(), 0);
  }
  for (double v : state_by_id(w)) EXPECT_TRUE(std::isfinite(v));
}

// The largest overlap of an undamped head-on impact is u·√(m_eff/k) whatever the step: a contact law
// question, not a time-step one. Below the guard's limit the run follows it; above, the guard stops the
// run and names both bodies, the sizes and the limit.
TEST(Guards, ImpactOverlapFollowsItsClosedFormAndTripsTheGuardNamingBothBodies) {
  const double k = 1e6, r = 0.05, rho = 2000, m = disc_mass(r, rho), meff = m / 2;
  const double t_contact = M_PI * std::sqrt(meff / k);
  auto collide = [&](double overlap_over_r, double& largest) {
    World w = one_material(law(k, 0.5 * k, 0, 0, 0.0), t_contact / 1000);
    w.params.gy = 0;
    w.params.guard_every = 1;
    add_disc(w, 0, 0, r, rho);
    add_disc(w, 2 * r + 1e-6, 0, r, rho);
    const double u = overlap_over_r * r / std::sqrt(meff / k);  // relative speed for that largest overlap
    w.bvx[0] = 0.5 * u;
    w.bvx[1] = -0.5 * u;
    prepare(w);
    largest = 0;
    for (int i = 0; i < 700; ++i) {  // the peak comes at 500 steps
      step_once(w);
      largest = std::max(largest, 2 * r - std::fabs(w.bx[w.body_slot[1]] - w.bx[w.body_slot[0]]));
    }
  };
  double largest = 0;
  collide(0.3, largest);
  EXPECT_NEAR(largest / r, 0.3, 2e-3);
  try {
    collide(0.8, largest);
    FAIL() << "expected the overlap guard";
  } catch (const SimulationError& e) {
    const std::string msg = e.what();
    const long long other = e.body() == 0 ? 1 : 0;
    EXPECT_TRUE(e.body() == 0 || e.body() == 1) << msg;
    EXPECT_NE(msg.find("explosive overlap"), std::string::npos) << msg;
    EXPECT_NE(msg.find("of body " + std::to_string(other)), std::string::npos) << msg;
    EXPECT_NE(msg.find("radius 0.05 m"), std::string::npos) << msg;
    EXPECT_NE(msg.find("limit 0.5"), std::string::npos) << msg;
    EXPECT_GT(largest / r, 0.49);  // caught on its way up (the step that crossed 0.5), not after the peak
    EXPECT_LT(largest / r, 0.8);
  }
}

TEST(Guards, NonFiniteStateStopsTheRunNamingTheBody) {
  World w = dense(false);
  w.bvx[w.body_slot[17]] = std::nan("");
  w.params.guard_every = 1;  // checked after the first step, before the NaN can reach a neighbour
  const std::int64_t step0 = w.step;
  try {
    advance(w, 100);
    FAIL() << "expected a SimulationError";
  } catch (const SimulationError& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
    EXPECT_EQ(e.body(), 17) << e.what();
    EXPECT_EQ(e.step(), step0 + 1) << e.what();
    EXPECT_NE(std::string(e.what()).find("body 17"), std::string::npos) << e.what();
  }
}

// The four-lane AVX2 kernels and the scalar ones give the same bits, on scenes that take every path of
// them. The force kernel: touching and apart pairs (a jammed bed that moves), sticking and sliding (a second
// material of low friction, so that lanes also differ in their parameters), springs released on
// separation, and driven elements doing work (kinematic discs pressed into the bed, fixed ones beside it).
// The body pass: four dynamic bodies in lanes with one element each (the disc bed), two each (the clump
// bed) and mixtures of the two (half discs, half clumps: most groups of four), groups broken by driven
// bodies, and rotations too large for the series (a row of bodies above the bed spinning at 3,000 rad/s,
// dt·ω = 0.03, beside slow ones: lanes of both).
TEST(SimdKernel, VectorAndScalarKernelsGiveIdenticalBits) {
  if (!vector_kernel_available()) GTEST_SKIP() << "this CPU has no AVX2: only the scalar kernel runs here";
  auto scene = [](int bed) {
    World w;
    if (bed == 2) {  // two-element clumps only
      w = one_material(kBearing, 1e-5);
      std::mt19937_64 rng(5);
      std::uniform_real_distribution<double> jit(-0.1, 0.1), ang(0, 2 * M_PI);
      for (int j = 0; j < 24; ++j)
        for (int i = 0; i < 24; ++i) {
          add_pair_clump(w, 0.1 + 0.098 * i + 0.004 * jit(rng), 0.06 + 0.088 * j, ang(rng), 0.025, 0.04, 2640);
          const int b = static_cast<int>(w.n_bodies()) - 1;
          w.bvx[b] = 0.2 * jit(rng);
          w.bvy[b] = 0.2 * jit(rng);
        }
      w.add_plane({0, 0, 0, 0, 1, 0});
      w.add_plane({0, 0, 0, 1, 0, 0});
      w.add_plane({0, 2.5, 0, -1, 0, 0});
    } else {
      w = dense(bed == 0, 11);
    }
    const ContactParams slick = law(3.0e8, 0.5e8, 300, 100, 0.1);
    const ContactParams mixed = law(4.5e8, 0.8e8, 380, 150, 0.25);
    w.set_materials(2, {kBearing, mixed, mixed, slick});
    for (std::size_t k = 0; k < w.n_elements(); k += 3) w.el[k].mat = 1;
    const double top = bed == 2 ? 2.2 : 2.68;
    for (int i = 0; i < 6; ++i) {
      const int id = add_disc(w, 0.3 + 0.2 * i, top, 0.05, 2640, BodyKind::Kinematic);  // just above the top
      w.bvy[w.body_slot[id]] = -3.0;
      add_disc(w, 0.25 + 0.4 * i, -0.035, 0.04, 2640, BodyKind::Fixed);  // pressing into the bottom row
    }
    for (int i = 0; i < 40; ++i) {  // spinning, far above the bed: two of three beyond the series
      const double x = 0.1 + 0.12 * (i % 20), y = 4.0 + 0.3 * (i / 20);  // two rows inside the side walls
      const int id = bed == 2 ? add_pair_clump(w, x, y, 0.3 * i, 0.025, 0.04, 2640) : add_disc(w, x, y, 0.045, 2640);
      w.bw[w.body_slot[id]] = i % 3 == 0 ? 300.0 : (i % 2 == 0 ? 3000.0 : -3000.0);
    }
    return w;
  };
  for (int bed : {0, 1, 2}) {
    SCOPED_TRACE(bed == 0 ? "discs and clumps" : bed == 1 ? "discs" : "clumps");
    std::vector<double> s[2];
    Ledger l[2];
    std::vector<ContactRecord> rec[2];
    std::vector<double> el[2];  // each element's world state (x, y, vx, vy, w), by stable id
    for (int vec : {0, 1}) {
      set_vector_kernel(vec == 1);
      EXPECT_EQ(vector_kernel_enabled(), vec == 1);
      World w = scene(bed);
      advance(w, 3000);
      evaluate_ledger(w);
      s[vec] = state_by_id(w);
      l[vec] = w.ledger;
      rec[vec] = w.contact_records();
      for (std::size_t id = 0; id < w.elem_slot.size(); ++id) {
        const ElemHot& e = w.el[w.elem_slot[id]];
        el[vec].insert(el[vec].end(), {e.x, e.y, e.vx, e.vy, e.w});
      }
      if (vec == 0) {
        EXPECT_GT(w.retired_fric + w.ledger.d_fric, 0.0);
        EXPECT_NE(w.ledger.w_bnd, 0.0);  // the driven discs did work: their lanes were taken
      }
    }
    set_vector_kernel(true);
    EXPECT_TRUE(same_bits(s[0], s[1]));
    EXPECT_EQ(std::memcmp(&l[0], &l[1], sizeof(Ledger)), 0);
    EXPECT_EQ(rec[0].size(), rec[1].size());
    if (rec[0].size() == rec[1].size()) {
      EXPECT_EQ(std::memcmp(rec[0].data(), rec[1].data(), rec[0].size() * sizeof(ContactRecord)), 0);
    }
    EXPECT_TRUE(same_bits(el[0], el[1]));
  }
}

// The skin's trade as the run log reports it: rebuilds and candidate contacts, against the skin test's
// closed form. Two discs 0.21 m apart (centres; gap 0.01 m < skin 0.02 m: one candidate pair, never
// touching) drift together at 0.7 m/s without gravity. The list is rebuilt when dmax + dmax > skin, i.e. after
// k drifts with 2·k·0.7·dt > 0.02: k = 143 (142.86 rounded up; no tie), so 1,500 steps hold 10 rebuilds, and
// every step has exactly one candidate.
TEST(StepCounts, RebuildsAndCandidatesFollowTheSkinTest) {
  World w = one_material(law(1e6, 1e6, 0, 0, 0.5), 1e-4);
  w.params.gy = 0;
  w.params.skin = 0.02;
  add_disc(w, 0, 0, 0.1, 1000);
  add_disc(w, 0, 0.21, 0.1, 1000);
  w.bvx[0] = w.bvx[1] = 0.7;
  advance(w, 1500);
  EXPECT_EQ(w.times.steps, 1500);
  EXPECT_EQ(w.times.rebuilds, 10);
  EXPECT_EQ(w.times.candidate_steps, 1500);
  PhaseTimes t;
  t.total = 1;
  engine_times(w.times, StepTimes{}, t);
  EXPECT_NE(describe(t).find("contact list rebuilt 10 times in 1500 steps (one per 150), 1 candidate contacts a step"),
            std::string::npos)
      << describe(t);
}
