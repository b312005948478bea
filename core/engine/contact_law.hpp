#pragma once
// The linear contact law of SPEC §2 as one small evaluator (STYLE.md #4),
// shared by element–element, element–wall and element–plane contacts.
//
//   normal:      F_n = k_n δ + c_n δ̇, clipped at 0 (never tensile)
//   tangential:  incremental spring f_s += k_s v_t dt (a scalar along the
//                contact tangent, so it turns with the normal), plus dashpot
//                c_s v_t; |F_t| ≤ μ F_n (Coulomb). When the cap acts the contact
//                slides: F_t = ±μF_n and the spring is set to F_t (the dashpot
//                is then inactive).
//
// Books, per contact: the power the contact absorbs from the bodies is
// F_n δ̇ + F_t v_t. Of it, k_n δ δ̇ and f_s v_t (sticking) go into the springs;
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
// term, and k_n δ δ̇ and f_s v_t (sticking) are exact differences of it.
#include <cmath>

#include "core/engine/contact_params.hpp"
#include "core/engine/world.hpp"

namespace pilebed {

// n: unit normal from a to b; t = (-n_y, n_x). delta > 0: overlap. vr: velocity
// of b's contact point minus a's. dt: time since the last evaluation (0 for an
// evaluation that must not advance the history). Writes the force on a and the
// books; returns the tangential force F_t (= n × F, the torque per unit arm).
inline double apply_contact_law(const ContactParams& p, double nx, double ny, double delta, double vrx,
                                double vry, double dt, Contact& c, ContactForce& f) {
  const double ddot = -(vrx * nx + vry * ny);  // rate of overlap growth
  const double vt = vry * nx - vrx * ny;       // tangential relative velocity along t
  const double fel = p.kn * delta;
  double fn = fel + p.cn * ddot;
  if (fn < 0) fn = 0;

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
  f.fx = -fn * nx - ft * ny;
  f.fy = -fn * ny + ft * nx;

  // Books over this interval (power × dt, half-step velocities; the trapezoid, see above).
  const double vis_n = fn - fel;  // the normal viscous force: the dashpot, or −k_n δ where the force is clipped
  const double vis_t = sliding ? 0.0 : p.cs * vt;
  c.d_visc += (0.5 * (c.vis_n + vis_n) * ddot + 0.5 * (c.vis_t + vis_t) * vt) * dt;
  if (sliding) c.d_fric += 0.5 * (s_old + s) * vt * dt - (s * s - s_old * s_old) / (2 * p.ks);
  c.vis_n = vis_n;
  c.vis_t = vis_t;
  return ft;
}

// Whether a contact apart still has something to release: a spring that held force, a force, or the
// viscous forces of its last evaluation (whose half of the last drift is not yet booked).
inline bool contact_held(const Contact& c, const ContactForce& f) {
  return c.fs != 0 || f.fx != 0 || f.fy != 0 || c.vis_n != 0 || c.vis_t != 0;
}

// A contact whose pair has come apart: the viscous forces of its last evaluation book their half of the
// drift that parted it (nx, ny, vrx, vry, dt as for apply_contact_law), whatever the tangential spring
// still held is released (booked as friction), and the force cleared.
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
