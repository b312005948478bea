#pragma once
// The contact laws of SPEC §2 as evaluators (STYLE.md #4; HOOMD's PotentialPair<Evaluator> is the
// model), shared by element–element, element–wall and element–plane contacts, the ledger and the
// critical step. A law is a struct with
//   - normal(p, delta, ddot, sizes, &fn, &fel): the normal force, clipped at 0 (never tensile), and its
//     elastic part (what the springs store; the rest, fn − fel, is viscous);
//   - strain_energy(p, delta, sizes): the energy its normal spring holds at that overlap;
//   - stiffness_bound(p, r_max, overlap_ratio): the stiffest its normal spring gets for elements up to
//     r_max and overlaps up to the run's limit (the critical step);
//   - kNeedsSizes: whether it reads the pair's effective radius and mass (PairSizes), which the kernels
//     then compute for it;
//   - kFourLane and, where true, evaluate4: the whole contact four lanes at a time (pair_forces.cpp); a
//     law without one is evaluated lane by lane with the scalar evaluation, which gives the same bits.
// Its parameters are its rows of kContactFields (contact_params.hpp), where it is also registered.
// Every law shares the tangential part and the books:
//
//   tangential:  incremental spring f_s += k_s v_t dt (a scalar along the
//                contact tangent, so it turns with the normal), plus dashpot
//                c_s v_t; |F_t| ≤ μ F_n (Coulomb). When the cap acts the contact
//                slides: F_t = ±μF_n and the spring is set to F_t (the dashpot
//                is then inactive).
//
// Books, per contact: the power the contact absorbs from the bodies is
// F_n δ̇ + F_t v_t. Of it, F_el δ̇ and f_s v_t (sticking) go into the springs;
// the rest is viscous dissipation, except while sliding, where the difference
// between the work and the change of tangential spring energy is friction.
//
// Over a drift the velocities are the half-step ones, and velocity Verlet changes the kinetic energy by
// the work of the mean of the forces at the drift's two ends (summed over the steps, Σ F_n·v_n dt is
// Σ ½(F_{n-1} + F_n)·v_{n-1/2} dt): a book of F_n·v_{n-1/2} dt alone is off by ½(F_n − F_{n-1})·v dt a
// step, which adds up over a contact's life to a first-order error, (c dt / 2m) of its dissipation: 1.2%
// of a deposition's turnover at its step, 0.6% at half of it (workflows/validation/deposit_ledger/). So
// the dashpots and the sliding spring are booked with the trapezoid: the viscous forces of the last
// evaluation are kept in the contact (vis_n, vis_t) for this one, and a contact that comes apart books
// their half of its last drift when it is released. The springs need no such care: their energy is a state
// term (strain_energy), and F_el δ̇ and f_s v_t (sticking) are its differences — exactly for the linear
// spring, to second order in the step for a spring whose stiffness changes with the overlap.
//
// Adding a law: a struct like HertzLaw below, its id and name and its rows of kContactFields in
// contact_params.hpp, a case in with_law(), and its closed-form tests (test_engine_physics.cpp).
#include <cmath>
#include <numbers>

#include "core/engine/contact_params.hpp"
#include "core/engine/world.hpp"

namespace pilebed {

// One contact as a law sees it. n: unit normal from a to b; t = (-n_y, n_x). delta > 0: overlap.
// vr: velocity of b's contact point minus a's.
struct ContactKinematics {
  double nx, ny, delta, vrx, vry;
};

// What a law may read of the pair besides its parameters: the effective radius R* = r_a r_b / (r_a + r_b)
// (a wall or a plane is flat: R* = r_a) and the effective mass m* = 1 / (1/m_a + 1/m_b) of the two bodies
// (a body that is not dynamic counts as infinitely heavy). Computed only for a law with kNeedsSizes.
struct PairSizes {
  double r_eff = 0, m_eff = 0;
};
inline PairSizes element_pair_sizes(double ra, double rb, double inv_ma, double inv_mb) {
  return {ra * rb / (ra + rb), 1.0 / (inv_ma + inv_mb)};
}
inline PairSizes element_wall_sizes(double ra, double inv_ma) { return {ra, 1.0 / inv_ma}; }

// The linear spring–dashpot: F_n = k_n δ + c_n δ̇.
struct LinearLaw {
  static constexpr bool kNeedsSizes = false;
  static constexpr bool kFourLane = true;
  static void normal(const ContactParams& p, double delta, double ddot, const PairSizes&, double* fn, double* fel) {
    *fel = p.kn * delta;
    double f = *fel + p.cn * ddot;
    if (f < 0) f = 0;
    *fn = f;
  }
  static double strain_energy(const ContactParams& p, double delta, const PairSizes&) {
    return 0.5 * p.kn * delta * delta;
  }
  static double stiffness_bound(const ContactParams& p, double, double) { return p.kn; }
  // evaluate4: pair_forces.cpp (it needs the AVX2 unit and the vector kernel's stretch).
};

// Hertz's normal law for two spheres of the elements' radii (the usual choice of 2D DEM codes that use it),
// with the damping of the Hertz–Mindlin model as EDEM and LAMMPS write it (Tsuji's δ^(1/4) form):
//   F_el = (4/3) E* √R* δ^(3/2),   S_n = dF_el/dδ = 2 E* √(R* δ),
//   F_n  = F_el + 2 √(5/6) β √(S_n m*) δ̇,   β = −ln e / √(ln² e + π²)  (0 for e = 1),
// clipped at 0. The dashpot grows as δ^(1/4), which makes the restitution the same at every impact speed.
// The elastic energy is (8/15) E* √R* δ^(5/2). Between two materials of one role E* is the harmonic mean
// of theirs (kContactFields): 1/E* = (1 − ν_a²)/E_a + (1 − ν_b²)/E_b, a material's own E* being E/(2(1 − ν²)).
// Tangentially the shared linear spring (k_s, c_s, μ) acts,
// not Mindlin's k_t = 8 G* √(R* δ): the spring then stores f_s²/2k_s whatever the overlap did since, which
// keeps its energy a state term for the ledger.
struct HertzLaw {
  static constexpr bool kNeedsSizes = true;
  static constexpr bool kFourLane = false;
  static double beta(double en) {
    const double l = std::log(en);
    return -l / std::sqrt(l * l + std::numbers::pi * std::numbers::pi);
  }
  static void normal(const ContactParams& p, double delta, double ddot, const PairSizes& z, double* fn, double* fel) {
    const double a = std::sqrt(z.r_eff * delta);  // √(R* δ)
    *fel = (4.0 / 3.0) * p.E * a * delta;
    const double sn = 2 * p.E * a;
    double f = *fel + 2 * std::sqrt(5.0 / 6.0) * beta(p.en) * std::sqrt(sn * z.m_eff) * ddot;
    if (f < 0) f = 0;
    *fn = f;
  }
  static double strain_energy(const ContactParams& p, double delta, const PairSizes& z) {
    return (8.0 / 15.0) * p.E * std::sqrt(z.r_eff * delta) * delta * delta;
  }
  // S_n at the largest overlap a run allows (overlap_ratio · r) and the largest R* (a flat wall: r_max).
  static double stiffness_bound(const ContactParams& p, double r_max, double overlap_ratio) {
    return 2 * p.E * r_max * std::sqrt(overlap_ratio);
  }
};

// The registration of the laws with the kernels: f called with the evaluator of law l.
template <class F>
inline decltype(auto) with_law(ContactLaw l, F&& f) {
  switch (l) {
    case ContactLaw::hertz: return f(HertzLaw{});
    case ContactLaw::linear: break;
  }
  return f(LinearLaw{});
}

// A touching contact under law Law: writes the force on a and the books; returns the tangential force F_t
// (= n × F, the torque per unit arm). dt: time since the last evaluation (0 for an evaluation that must not
// advance the history).
template <class Law>
inline double evaluate_contact(const ContactParams& p, const ContactKinematics& g, const PairSizes& z, double dt,
                               Contact& c, ContactForce& f) {
  const double ddot = -(g.vrx * g.nx + g.vry * g.ny);  // rate of overlap growth
  const double vt = g.vry * g.nx - g.vrx * g.ny;       // tangential relative velocity along t
  double fn, fel;
  Law::normal(p, g.delta, ddot, z, &fn, &fel);

  const double s_old = c.fs;
  double s = s_old + p.ks * vt * dt;
  double ft = s + p.cs * vt;
  const double cap = p.mu * fn;
  const bool sliding = std::fabs(ft) > cap;
  if (sliding) {
    ft = std::copysign(cap, ft);
    s = ft;
  }
  c.fs = s;
  f.fx = -fn * g.nx - ft * g.ny;
  f.fy = -fn * g.ny + ft * g.nx;

  // Books over this interval (power × dt, half-step velocities; the trapezoid, see above).
  const double vis_n = fn - fel;  // the normal viscous force: the dashpot, or −F_el where the force is clipped
  const double vis_t = sliding ? 0.0 : p.cs * vt;
  c.d_visc += (0.5 * (c.vis_n + vis_n) * ddot + 0.5 * (c.vis_t + vis_t) * vt) * dt;
  if (sliding) c.d_fric += 0.5 * (s_old + s) * vt * dt - (s * s - s_old * s_old) / (2 * p.ks);
  c.vis_n = vis_n;
  c.vis_t = vis_t;
  return ft;
}

// A touching contact under its pair's law (p.law). sizes(): the pair's PairSizes, called only for a law
// that reads them.
template <class Sizes>
inline double apply_contact_law(const ContactParams& p, const ContactKinematics& g, Sizes&& sizes, double dt,
                                Contact& c, ContactForce& f) {
  return with_law(p.law, [&](auto law) {
    using Law = decltype(law);
    if constexpr (Law::kNeedsSizes) return evaluate_contact<Law>(p, g, sizes(), dt, c, f);
    else return evaluate_contact<Law>(p, g, PairSizes{}, dt, c, f);
  });
}

// The energy a touching contact's springs hold: its normal law's at overlap delta, and the tangential
// spring's f_s² / 2k_s.
template <class Sizes>
inline double contact_strain_energy(const ContactParams& p, double delta, double fs, Sizes&& sizes) {
  return with_law(p.law, [&](auto law) {
    using Law = decltype(law);
    if constexpr (Law::kNeedsSizes) return Law::strain_energy(p, delta, sizes()) + fs * fs / (2 * p.ks);
    else return Law::strain_energy(p, delta, PairSizes{}) + fs * fs / (2 * p.ks);
  });
}

// The stiffest spring of a pair (normal or tangential) for elements up to r_max and overlaps up to
// overlap_ratio of a radius: what bounds the critical step.
inline double contact_stiffness_bound(const ContactParams& p, double r_max, double overlap_ratio) {
  const double kn = with_law(p.law, [&](auto law) { return decltype(law)::stiffness_bound(p, r_max, overlap_ratio); });
  return kn > p.ks ? kn : p.ks;
}

// Whether a contact apart still has something to release: a spring that held force, a force, or the
// viscous forces of its last evaluation (whose half of the last drift is not yet booked).
inline bool contact_held(const Contact& c, const ContactForce& f) {
  return c.fs != 0 || f.fx != 0 || f.fy != 0 || c.vis_n != 0 || c.vis_t != 0;
}

// A contact whose pair has come apart: the viscous forces of its last evaluation book their half of the
// drift that parted it (nx, ny, vrx, vry, dt as for apply_contact_law), whatever the tangential spring
// still held is released (booked as friction), and the force cleared. Every law's: the tangential spring
// is shared.
inline void release_contact(Contact& c, ContactForce& f, double ks, double nx, double ny, double vrx, double vry,
                            double dt) {
  const double ddot = -(vrx * nx + vry * ny);
  const double vt = vry * nx - vrx * ny;
  c.d_visc += (0.5 * c.vis_n * ddot + 0.5 * c.vis_t * vt) * dt;
  c.vis_n = c.vis_t = 0;
  if (c.fs != 0) c.d_fric += c.fs * c.fs / (2 * ks);
  c.fs = 0;
  f = ContactForce{};
}

}  // namespace pilebed
