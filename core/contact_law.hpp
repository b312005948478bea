#pragma once
// The linear contact law of SPEC §2 as one small evaluator (STYLE.md #4),
// shared by element–element, element–wall and element–plane contacts.
//
//   normal:      F_n = k_n δ + c_n δ̇, clipped at 0 (never tensile)
//   tangential:  incremental spring f_s += k_s v_t dt, rotated with the normal,
//                plus dashpot c_s v_t; |F_t| ≤ μ F_n (Coulomb). When the cap
//                acts the contact slides: F_t = μF_n along the trial force and the
//                spring is set to F_t (the dashpot is then inactive).
//
// Books, per contact: the power the contact absorbs from the bodies is
// F_n δ̇ + F_t·v_t. Of it, k_n δ δ̇ and f_s·v_t (sticking) go into the springs;
// the rest is viscous dissipation, except while sliding, where the difference
// between the work and the change of tangential spring energy is friction.
#include <cmath>

#include "core/contact_params.hpp"
#include "core/world.hpp"

namespace pilebed {

// n: unit normal from a to b. delta > 0: overlap. vr: velocity of b's contact
// point minus a's. dt: time since the last evaluation (0 for an evaluation that
// must not advance the history). Writes c.fx, c.fy (force on a) and the books.
// Returns whether the contact slides.
inline bool apply_contact_law(const ContactParams& p, double nx, double ny, double delta, double vrx,
                              double vry, double dt, Contact& c) {
  const double vn = vrx * nx + vry * ny;  // > 0: b moves away from a
  const double ddot = -vn;                // rate of overlap growth
  const double fel = p.kn * delta;
  double fn = fel + p.cn * ddot;
  if (fn < 0) fn = 0;
  const double vtx = vrx - vn * nx, vty = vry - vn * ny;

  // Rotate the spring with the contact: drop its normal part, keep its length.
  double sx = c.fsx, sy = c.fsy;
  const double s2 = sx * sx + sy * sy;
  if (s2 > 0) {
    const double sn = sx * nx + sy * ny;
    double tx = sx - sn * nx, ty = sy - sn * ny;
    const double t2 = tx * tx + ty * ty;
    if (t2 > 0) {
      const double scale = std::sqrt(s2 / t2);
      tx *= scale; ty *= scale;
    }
    sx = tx; sy = ty;
  }
  const double e_old = (sx * sx + sy * sy) / (2 * p.ks);
  sx += p.ks * vtx * dt;
  sy += p.ks * vty * dt;
  double ftx = sx + p.cs * vtx, fty = sy + p.cs * vty;
  const double ft2 = ftx * ftx + fty * fty;
  const double cap = p.mu * fn;
  bool sliding = false;
  if (ft2 > cap * cap) {
    sliding = true;
    const double scale = ft2 > 0 ? cap / std::sqrt(ft2) : 0.0;
    ftx *= scale; fty *= scale;
    sx = ftx; sy = fty;
  }
  c.fsx = sx; c.fsy = sy;
  c.fx = -fn * nx + ftx;
  c.fy = -fn * ny + fty;

  // Books over this interval (power × dt, half-step velocities).
  const double p_norm_visc = (fn - fel) * ddot;  // ≥ 0 in both the damped and the clipped case
  if (sliding) {
    const double e_new = (sx * sx + sy * sy) / (2 * p.ks);
    c.d_visc += p_norm_visc * dt;
    c.d_fric += (ftx * vtx + fty * vty) * dt - (e_new - e_old);
  } else {
    c.d_visc += (p_norm_visc + p.cs * (vtx * vtx + vty * vty)) * dt;
  }
  return sliding;
}

}  // namespace pilebed
