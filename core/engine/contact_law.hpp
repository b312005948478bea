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

  // Books over this interval (power × dt, half-step velocities).
  const double p_norm_visc = (fn - fel) * ddot;  // ≥ 0 in both the damped and the clipped case
  if (sliding) {
    c.d_visc += p_norm_visc * dt;
    c.d_fric += ft * vt * dt - (s * s - s_old * s_old) / (2 * p.ks);
  } else {
    c.d_visc += (p_norm_visc + p.cs * vt * vt) * dt;
  }
  return ft;
}

// A contact whose pair has come apart: whatever the tangential spring still held is released (booked as
// friction), and the force cleared.
inline void release_contact(Contact& c, ContactForce& f, double ks) {
  if (c.fs != 0) c.d_fric += c.fs * c.fs / (2 * ks);
  c.fs = 0;
  f = ContactForce{};
}

}  // namespace pilebed
