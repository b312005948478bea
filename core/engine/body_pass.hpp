#pragma once
// Private to the engine (engine.cpp, body_pass.cpp): the per-body passes of a step — the gather of the
// element sums the force pass left (World::esum) into body forces, the kicks and the drift, and the element
// world state that follows a body.
//
// Two versions give the same bits, as the two force kernels do (pair_forces.hpp): the scalar one and one
// that uses AVX2 where the CPU has it (chosen with the force kernel: set_vector_kernel). The vector one
// reads an element's sum as one four-lane load, and kicks, drifts and rotates four dynamic bodies at once
// (the scalar operations lane by lane, no fused multiply-add). Test: SimdKernel.*.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/engine/world.hpp"

namespace pilebed {

// Rotation by a small angle without sin/cos calls: the series is exact to
// rounding for |φ| < 1e-2 (next term φ⁷/7! < 2e-18), which covers every
// physical step; larger angles fall back to the library.
//
// Horner form with multiplications only: division by a constant is not turned into a multiplication under
// strict IEEE rules, and six divisions per body per step were a tenth of the step's instructions.
namespace rot {
inline constexpr double k3 = -1.0 / 6, k5 = 1.0 / 120, k7 = -1.0 / 5040;
inline constexpr double k2 = -1.0 / 2, k4 = 1.0 / 24, k6 = -1.0 / 720;
inline constexpr double kSeriesLimit = 1e-2;
}  // namespace rot

inline void rotate(double& c, double& s, double phi) {
  double cp, sp;
  if (std::fabs(phi) < rot::kSeriesLimit) {
    const double p2 = phi * phi;
    sp = phi + phi * p2 * (rot::k3 + p2 * (rot::k5 + p2 * rot::k7));
    cp = 1 + p2 * (rot::k2 + p2 * (rot::k4 + p2 * rot::k6));
  } else {
    sp = std::sin(phi);
    cp = std::cos(phi);
  }
  const double c2 = c * cp - s * sp, s2 = s * cp + c * sp;
  // One Newton step towards |(c,s)| = 1 keeps rounding drift from accumulating.
  const double f = 1.5 - 0.5 * (c2 * c2 + s2 * s2);
  c = c2 * f;
  s = s2 * f;
}

// Raw views of the arrays the body passes stream through. Taking the pointers
// once per pass (not w.bvx[b] each time) lets the compiler keep them in
// registers: through std::vector members it reloads them after every store.
struct BodyPass {
  double *x, *y, *th, *c, *s, *vx, *vy, *om, *fx, *fy, *tq;
  const double *im, *iI, *el_offset_x, *el_offset_y, *xref, *yref;
  const BodyKind* kind;
  const std::int32_t *e0, *en;
  ElemHot* el;
  ElemForce* S;  // the element sums of the force pass: read by the gather and cleared
  double dt, h, gx, gy;
  explicit BodyPass(World& w)
      : x(w.bx.data()), y(w.by.data()), th(w.bth.data()), c(w.bc.data()), s(w.bs.data()), vx(w.bvx.data()),
        vy(w.bvy.data()), om(w.bw.data()), fx(w.bfx.data()), fy(w.bfy.data()), tq(w.btq.data()),
        im(w.binvm.data()), iI(w.binvI.data()), el_offset_x(w.el_offset_x.data()), el_offset_y(w.el_offset_y.data()),
        xref(w.xref.data()), yref(w.yref.data()), kind(w.bkind.data()), e0(w.belem0.data()), en(w.belemn.data()),
        el(w.el.data()), S(w.esum.data()), dt(w.params.dt),
        h(0.5 * w.params.dt), gx(w.params.gx), gy(w.params.gy) {}
};

// The element world state that follows a body's pose and velocity; returns the largest squared
// displacement of its elements since the last rebuild. Everything in locals: through the pass's
// pointers, which the compiler must assume may alias, every store would reload the rest.
inline double place_elements(const BodyPass& P, std::int64_t b, double x, double y, double c, double s, double vx,
                             double vy, double om) {
  double dmax2 = 0;
  for (int k = P.e0[b], ke = P.e0[b] + P.en[b]; k < ke; ++k) {
    const double ox = P.el_offset_x[k], oy = P.el_offset_y[k];
    const double rx = c * ox - s * oy, ry = s * ox + c * oy;
    const double ex = x + rx, ey = y + ry;
    ElemHot& e = P.el[k];
    e.x = ex;
    e.y = ey;
    e.vx = vx - om * ry;
    e.vy = vy + om * rx;
    e.w = om;
    const double dx = ex - P.xref[k], dy = ey - P.yref[k];
    dmax2 = std::max(dmax2, dx * dx + dy * dy);
  }
  return dmax2;
}

// Drift of a dynamic body whose velocities have just been kicked, then its elements.
inline double drift_dynamic(const BodyPass& P, std::int64_t b, double vx, double vy, double om) {
  const double x = P.x[b] + P.dt * vx, y = P.y[b] + P.dt * vy;
  const double phi = P.dt * om;
  P.th[b] += phi;
  double c = P.c[b], s = P.s[b];
  rotate(c, s, phi);
  P.x[b] = x; P.y[b] = y; P.c[b] = c; P.s[b] = s;
  P.vx[b] = vx; P.vy[b] = vy; P.om[b] = om;
  return place_elements(P, b, x, y, c, s, vx, vy, om);
}

// First half-kick, drift, and the element world state that follows, for one
// body. Returns the largest squared displacement of its elements since the
// last rebuild.
inline double kick_drift_body(const BodyPass& P, std::int64_t b) {
  const BodyKind kind = P.kind[b];
  if (kind == BodyKind::Dynamic)
    return drift_dynamic(P, b, P.vx[b] + P.h * (P.fx[b] * P.im[b] + P.gx), P.vy[b] + P.h * (P.fy[b] * P.im[b] + P.gy),
                         P.om[b] + P.h * (P.tq[b] * P.iI[b]));
  if (kind == BodyKind::Kinematic) {
    const double vx = P.vx[b], vy = P.vy[b];
    const double x = P.x[b] + P.dt * vx, y = P.y[b] + P.dt * vy;
    P.x[b] = x;
    P.y[b] = y;
    return place_elements(P, b, x, y, P.c[b], P.s[b], vx, vy, P.om[b]);
  }
  return 0;  // fixed: nothing moves
}

// The speed of a kinematic body (0 for the others): the walls' bound on their displacement since the last
// rebuild grows by the largest of them.
inline double kinematic_speed(const BodyPass& P, std::int64_t b) {
  return P.kind[b] == BodyKind::Kinematic ? std::hypot(P.vx[b], P.vy[b]) : 0.0;
}

// What a fused pass hands to the skin test: the largest squared element displacement since the last
// rebuild and the largest kinematic speed.
struct DriftBounds {
  double dmax2 = 0, vk = 0;
};

// Bodies [b0, b1): each dynamic body's elements in local order, each element's sum (its contacts in
// partner-id order: the force pass adds them in key order) and its moment about the centroid, the totals
// stored as the body's force and torque, every element sum cleared for the next pass; with `kick` the second half-kick; with `fuse` the next step's first half-kick and drift
// (the same operations in the same order as kick_drift_body: fusing changes no bit). The bounds are those
// of the drift (zero unless fused).
DriftBounds gather_kick_scalar(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick, bool fuse);
// The same with AVX2 (only where vector_kernel_available(); the same bits).
DriftBounds gather_kick_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick, bool fuse);

// Bodies [b0, b1) from a step boundary: the first half-kick from the stored forces, the drift and the
// elements (kick_drift_body), with the bounds of the drift; scalar and AVX2 (the same bits).
DriftBounds kick_drift_scalar(const BodyPass& P, std::int64_t b0, std::int64_t b1);
DriftBounds kick_drift_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1);

}  // namespace pilebed
