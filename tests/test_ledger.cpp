// The energy ledger against the bodies' own energy on single damped impacts: the books (power × dt, summed
// by the contact) and the state (the kinetic energy the integrator leaves) are two independent accounts of
// one collision, and their difference must vanish as dt² (core/engine/contact_law.hpp, the trapezoid). A book
// that takes a dashpot's or a sliding spring's work at one end of each drift only is off by a first-order
// error, c dt / 2m of the dissipation (workflows/validation/deposit_ledger/): at these steps 0.5-2% of the
// turnover, halving with dt.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/engine/pair_forces.hpp"
#include "scenes.hpp"

using namespace pilebed;
using namespace pilebed::testing;

namespace {

enum class Target { Disc, Plane, Segment };

struct Outcome {
  double err_rel = 0, d_visc = 0, d_fric = 0, turnover = 0;
};

// A disc of radius r meets a fixed disc, a plane or a wall segment obliquely, spinning, under no gravity
// (four of them, apart):
// normal and tangential dashpots at damping ratio zeta, friction mu (it slides, then sticks and rolls off
// the spring). dt is t_n / steps, t_n = π/ω_n of the normal contact. Stepped well past the separation.
Outcome impact(Target target, double zeta, double mu, int steps) {
  const double k = 1e6, r = 0.05, rho = 2000;
  const double m = disc_mass(r, rho), meff = m;  // against a fixed body
  const double cn = 2 * zeta * std::sqrt(k * meff), cs = 2 * zeta * std::sqrt(0.5 * k * meff);
  const double tn = M_PI / std::sqrt(k / meff);
  World w = one_material(law(k, 0.5 * k, cn, cs, mu), tn / steps);
  w.params.gy = 0;
  w.params.guard_every = 1 << 30;
  // Four such impacts side by side, so that the element–element range is long enough for the vector kernel.
  const double xs[4] = {-0.6, -0.2, 0.2, 0.6};
  for (double x : xs) {
    const int b = add_disc(w, x, r + 2e-4, r, rho);
    const int sb = w.body_slot[b];
    w.bvx[sb] = 0.8;
    w.bvy[sb] = -1.0;
    w.bw[sb] = 30.0;
  }
  switch (target) {
    case Target::Disc:
      for (double x : xs) add_disc(w, x, -r, r, rho, BodyKind::Fixed);
      break;
    case Target::Plane: w.add_plane({0, 0, 0, 0, 1, 0}); break;
    case Target::Segment: {
      const int wall = w.add_body(BodyKind::Kinematic, -1.0, -0.011, 0, 0, 0, {}, {}, {}, {});
      Segment s;
      s.body = wall; s.end_ax = 0; s.end_ay = 0; s.end_bx = 2.0; s.end_by = 0; s.half_t = 0.011; s.mat = 0;
      w.add_segment(s);
      break;
    }
  }
  prepare(w);
  reset_ledger(w);
  advance(w, 8 * steps);  // the contact lasts about one t_n; the disc then flies off
  const Ledger& L = evaluate_ledger(w);
  Outcome o;
  o.err_rel = L.err_rel;
  o.d_visc = L.d_visc;
  o.d_fric = L.d_fric;
  o.turnover = std::fabs(L.e_kin - L.e_kin0) + L.d_visc + L.d_fric;
  return o;
}

std::string name(Target t) { return t == Target::Disc ? "disc" : t == Target::Plane ? "plane" : "segment"; }

}  // namespace

// The books close to second order in the step on every kind of contact, with the dashpots alone (mu = 0:
// the normal and tangential dashpots, the clipped normal force) and with friction (mu = 0.3: sliding, then
// sticking), on both force kernels. At 40 steps a contact time the first-order error of a one-ended book is
// c dt / 2m = ζ π / 40 ≈ 2.4% of the dissipation (≈1% of the turnover); the trapezoid leaves 0.04-0.09%.
TEST(Ledger, DampedImpactsCloseToSecondOrderInTheStep) {
  for (bool vec : {true, false}) {
    set_vector_kernel(vec);
    for (Target t : {Target::Disc, Target::Plane, Target::Segment})
      for (double mu : {0.0, 0.3}) {
        const Outcome a = impact(t, 0.3, mu, 40), b = impact(t, 0.3, mu, 80), c = impact(t, 0.3, mu, 160);
        const std::string what = name(t) + ", mu " + std::to_string(mu) + (vec ? ", vector" : ", scalar");
        ASSERT_GT(a.d_visc, 0.1 * a.turnover) << what;
        if (mu > 0) {
          ASSERT_GT(a.d_fric, 0.01 * a.turnover) << what;
        }
        // Measured: 3.7e-4 to 8.6e-4 at 40 steps; a one-ended book gives about 1e-2.
        EXPECT_LT(a.err_rel, 1.5e-3) << what;
        // Second order: two halvings of dt divide the error by 16 (measured 7 to 13: the onset and parting
        // terms vary with where the steps fall); a first-order error would be divided by 4.
        EXPECT_LT(c.err_rel, 0.2 * a.err_rel) << what << ": " << a.err_rel << " -> " << b.err_rel << " -> " << c.err_rel;
      }
  }
  set_vector_kernel(true);
}
