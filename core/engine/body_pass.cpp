#include "core/engine/body_pass.hpp"

#include "core/engine/avx2.hpp"
#include "core/engine/pair_forces.hpp"

namespace pilebed {

namespace {

// After the gather of a dynamic body: its force and torque stored, the second half-kick, and when fused the
// next step's first half-kick (the same increments: the same forces) and the drift.
inline void finish_dynamic(const BodyPass& P, std::int64_t b, double fx, double fy, double tq, bool kick, bool fuse,
                           DriftBounds& out) {
  P.fx[b] = fx;
  P.fy[b] = fy;
  P.tq[b] = tq;
  if (!kick) return;
  const double ax = P.h * (fx * P.im[b] + P.gx), ay = P.h * (fy * P.im[b] + P.gy), aw = P.h * (tq * P.iI[b]);
  const double vx = P.vx[b] + ax, vy = P.vy[b] + ay, om = P.om[b] + aw;
  if (fuse) {
    out.dmax2 = std::max(out.dmax2, drift_dynamic(P, b, vx + ax, vy + ay, om + aw));
    return;
  }
  P.vx[b] = vx;
  P.vy[b] = vy;
  P.om[b] = om;
}

// A body that is not dynamic gathers nothing (its elements' sums are cleared); fused, it drifts
// (kinematic) or stays (fixed).
inline void finish_driven(const BodyPass& P, std::int64_t b, bool fuse, DriftBounds& out) {
  for (int k = P.e0[b], ke = P.e0[b] + P.en[b]; k < ke; ++k) P.S[k] = ElemForce{};
  if (!fuse) return;
  out.dmax2 = std::max(out.dmax2, kick_drift_body(P, b));
  out.vk = std::max(out.vk, kinematic_speed(P, b));
}

}  // namespace

DriftBounds kick_drift_scalar(const BodyPass& P, std::int64_t b0, std::int64_t b1) {
  DriftBounds out;
  for (std::int64_t b = b0; b < b1; ++b) {
    out.dmax2 = std::max(out.dmax2, kick_drift_body(P, b));
    out.vk = std::max(out.vk, kinematic_speed(P, b));
  }
  return out;
}

DriftBounds gather_kick_scalar(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick, bool fuse) {
  DriftBounds out;
  for (std::int64_t b = b0; b < b1; ++b) {
    if (P.kind[b] != BodyKind::Dynamic) {
      finish_driven(P, b, fuse, out);
      continue;
    }
    double fx = 0, fy = 0, tq = 0;
    const double bx = P.x[b], by = P.y[b];
    for (int k = P.e0[b], ke = P.e0[b] + P.en[b]; k < ke; ++k) {
      const double ex = P.S[k].fx, ey = P.S[k].fy, et = P.S[k].t;
      P.S[k] = ElemForce{};
      const double rx = P.el[k].x - bx, ry = P.el[k].y - by;
      fx += ex;
      fy += ey;
      tq += et + (rx * ey - ry * ex);
    }
    finish_dynamic(P, b, fx, fy, tq, kick, fuse, out);
  }
  return out;
}

#if PILEBED_HAVE_AVX2

namespace {

using avx2::transpose4;

// One element's sum (lanes force x, force y, torque; the fourth means nothing), read and cleared.
PILEBED_AVX2 inline __m256d element_sum(const BodyPass& P, int k) {
  const __m256d acc = _mm256_load_pd(&P.S[k].fx);
  _mm256_store_pd(&P.S[k].fx, _mm256_setzero_pd());
  return acc;
}

// A dynamic body's force and torque: its elements in local order, as gather_kick_scalar.
PILEBED_AVX2 inline void gather_body(const BodyPass& P, std::int64_t b, double& fx, double& fy, double& tq) {
  fx = 0;
  fy = 0;
  tq = 0;
  const double bx = P.x[b], by = P.y[b];
  for (int k = P.e0[b], ke = P.e0[b] + P.en[b]; k < ke; ++k) {
    const __m256d acc = element_sum(P, k);
    const __m128d lo = _mm256_castpd256_pd128(acc);
    const double ex = _mm_cvtsd_f64(lo), ey = _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo));
    const double et = _mm_cvtsd_f64(_mm256_extractf128_pd(acc, 1));
    const double rx = P.el[k].x - bx, ry = P.el[k].y - by;
    fx += ex;
    fy += ey;
    tq += et + (rx * ey - ry * ex);
  }
}

// rotate() on four lanes: the series where every |φ| is below its limit, the library's sin and cos in the
// lanes where it is not (then the same combination and Newton step).
PILEBED_AVX2 inline void rotate4(__m256d& C, __m256d& S, __m256d phi) {
  const __m256d p2 = _mm256_mul_pd(phi, phi);
  const __m256d one = _mm256_set1_pd(1.0);
  __m256d sp = _mm256_add_pd(
      phi, _mm256_mul_pd(_mm256_mul_pd(phi, p2),
                         _mm256_add_pd(_mm256_set1_pd(rot::k3),
                                       _mm256_mul_pd(p2, _mm256_add_pd(_mm256_set1_pd(rot::k5),
                                                                       _mm256_mul_pd(p2, _mm256_set1_pd(rot::k7)))))));
  __m256d cp = _mm256_add_pd(
      one, _mm256_mul_pd(p2, _mm256_add_pd(_mm256_set1_pd(rot::k2),
                                           _mm256_mul_pd(p2, _mm256_add_pd(_mm256_set1_pd(rot::k4),
                                                                           _mm256_mul_pd(p2, _mm256_set1_pd(rot::k6)))))));
  const __m256d absphi = _mm256_andnot_pd(_mm256_set1_pd(-0.0), phi);
  const int series = _mm256_movemask_pd(_mm256_cmp_pd(absphi, _mm256_set1_pd(rot::kSeriesLimit), _CMP_LT_OQ));
  if (series != 0xF) {
    alignas(32) double ph[4], s4[4], c4[4];
    _mm256_store_pd(ph, phi);
    _mm256_store_pd(s4, sp);
    _mm256_store_pd(c4, cp);
    for (int i = 0; i < 4; ++i)
      if (!(series >> i & 1)) {
        s4[i] = std::sin(ph[i]);
        c4[i] = std::cos(ph[i]);
      }
    sp = _mm256_load_pd(s4);
    cp = _mm256_load_pd(c4);
  }
  const __m256d c2 = _mm256_sub_pd(_mm256_mul_pd(C, cp), _mm256_mul_pd(S, sp));
  const __m256d s2 = _mm256_add_pd(_mm256_mul_pd(S, cp), _mm256_mul_pd(C, sp));
  const __m256d f = _mm256_sub_pd(_mm256_set1_pd(1.5),
                                  _mm256_mul_pd(_mm256_set1_pd(0.5),
                                                _mm256_add_pd(_mm256_mul_pd(c2, c2), _mm256_mul_pd(s2, s2))));
  C = _mm256_mul_pd(c2, f);
  S = _mm256_mul_pd(s2, f);
}

// The pose and velocity of four bodies, one per lane.
struct Pose4 {
  __m256d x, y, c, s, vx, vy, om;
};

// place_elements() for the consecutive elements [e, e + n), n ≤ 4, lane i taking its body's pose from lane i
// of Q; returns the running largest squared displacement (a NaN never wins, as in std::max). Lanes from n on
// read nothing (masked loads: the last group may end the arrays), store nothing and leave the maximum alone.
PILEBED_AVX2 inline __m256d place4(const BodyPass& P, int e, const Pose4& Q, __m256d dm, int n = 4) {
  __m256d ox, oy, xr, yr, valid = _mm256_setzero_pd();
  if (n == 4) {
    ox = _mm256_loadu_pd(P.el_offset_x + e);
    oy = _mm256_loadu_pd(P.el_offset_y + e);
    xr = _mm256_loadu_pd(P.xref + e);
    yr = _mm256_loadu_pd(P.yref + e);
  } else {
    const __m256i m = _mm256_cmpgt_epi64(_mm256_set1_epi64x(n), _mm256_setr_epi64x(0, 1, 2, 3));
    valid = _mm256_castsi256_pd(m);
    ox = _mm256_maskload_pd(P.el_offset_x + e, m);
    oy = _mm256_maskload_pd(P.el_offset_y + e, m);
    xr = _mm256_maskload_pd(P.xref + e, m);
    yr = _mm256_maskload_pd(P.yref + e, m);
  }
  const __m256d rx = _mm256_sub_pd(_mm256_mul_pd(Q.c, ox), _mm256_mul_pd(Q.s, oy));
  const __m256d ry = _mm256_add_pd(_mm256_mul_pd(Q.s, ox), _mm256_mul_pd(Q.c, oy));
  __m256d ex = _mm256_add_pd(Q.x, rx), ey = _mm256_add_pd(Q.y, ry);
  __m256d evx = _mm256_sub_pd(Q.vx, _mm256_mul_pd(Q.om, ry)), evy = _mm256_add_pd(Q.vy, _mm256_mul_pd(Q.om, rx));
  const __m256d dx = _mm256_sub_pd(ex, xr), dy = _mm256_sub_pd(ey, yr);
  __m256d d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
  if (n < 4) d2 = _mm256_and_pd(d2, valid);  // +0 in the lanes past n: never above the running maximum (≥ 0)
  dm = _mm256_max_pd(d2, dm);  // d2 > dm ? d2 : dm, which is std::max(dm, d2)
  transpose4(ex, ey, evx, evy);
  alignas(32) double w4[4];
  _mm256_store_pd(w4, Q.om);
  const __m256d line[4] = {ex, ey, evx, evy};
  for (int i = 0; i < n; ++i) {
    _mm256_store_pd(&P.el[e + i].x, line[i]);
    P.el[e + i].w = w4[i];
  }
  return dm;
}

// Lanes (0, 0, 1, 1) and (2, 2, 3, 3) of a pose: the elements of four two-element bodies.
PILEBED_AVX2 inline Pose4 pose_pairs(const Pose4& Q, bool upper) {
  auto dup = [upper](__m256d v) PILEBED_AVX2 {
    return upper ? _mm256_permute4x64_pd(v, 0xFA) : _mm256_permute4x64_pd(v, 0x50);
  };
  return {dup(Q.x), dup(Q.y), dup(Q.c), dup(Q.s), dup(Q.vx), dup(Q.vy), dup(Q.om)};
}

// The shape of bodies b .. b + 3 where each owns one or two elements and they are stored one body after
// the other: bit i set where body b + i owns two (0: four of one, 15: four of two); -1 for any other group.
inline int small_bodies(const BodyPass& P, std::int64_t b) {
  int e = P.e0[b], pat = 0;
  for (int i = 0; i < 4; ++i) {
    const int n = P.en[b + i];
    if ((n != 1 && n != 2) || P.e0[b + i] != e) return -1;
    pat |= (n - 1) << i;
    e += n;
  }
  return pat;
}

// For each shape of four small bodies (small_bodies): the body lane of the group's element j (j < 4 + the
// bodies of two), as _mm256_permutevar8x32 indices (2l, 2l + 1) per double, elements 0–3 and 4–7 (lanes past
// the group's elements take lane 0); and the lanes of the bodies of two (all bits set).
struct GroupTables {
  alignas(32) std::int32_t lanes[16][2][8];
  alignas(32) std::int64_t two[16][4];
  constexpr GroupTables() : lanes{}, two{} {
    for (int m = 0; m < 16; ++m) {
      int j = 0;
      for (int l = 0; l < 4; ++l) {
        two[m][l] = (m >> l & 1) ? -1 : 0;
        for (int k = 0; k <= (m >> l & 1); ++k, ++j) {
          lanes[m][j / 4][2 * (j % 4)] = 2 * l;
          lanes[m][j / 4][2 * (j % 4) + 1] = 2 * l + 1;
        }
      }
    }
  }
};
constexpr GroupTables kGroup;

// A pose's lanes rearranged: lane i takes the body lane that row (a GroupTables::lanes half) names.
PILEBED_AVX2 inline Pose4 pose_lanes(const Pose4& Q, const std::int32_t* row) {
  const __m256i idx = _mm256_load_si256(reinterpret_cast<const __m256i*>(row));
  auto pick = [idx](__m256d v) PILEBED_AVX2 {
    return _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), idx));
  };
  return {pick(Q.x), pick(Q.y), pick(Q.c), pick(Q.s), pick(Q.vx), pick(Q.vy), pick(Q.om)};
}

// The four gathers of dynamic bodies b .. b + 3, stored as their forces and torques.
struct Force4 {
  __m256d fx, fy, tq;
};
// Elements e[0..3] in lanes, any four: their sums (read and cleared) and their moments et + (rx·ey − ry·ex)
// about the centroids (bx, by) given per lane, as gather_body computes them.
struct Sums4 {
  __m256d ex, ey, m;
};
PILEBED_AVX2 inline Sums4 sums4(const BodyPass& P, const int (&e)[4], __m256d bx, __m256d by) {
  __m256d s0 = _mm256_load_pd(&P.S[e[0]].fx), s1 = _mm256_load_pd(&P.S[e[1]].fx);
  __m256d s2 = _mm256_load_pd(&P.S[e[2]].fx), s3 = _mm256_load_pd(&P.S[e[3]].fx);
  const __m256d zero = _mm256_setzero_pd();
  for (int i = 0; i < 4; ++i) _mm256_store_pd(&P.S[e[i]].fx, zero);
  transpose4(s0, s1, s2, s3);  // ex, ey, et, (nothing)
  // x y of lanes 0 and 2, 1 and 3: a 128-bit load each, paired by an insert, then two unpacks.
  const __m256d p02 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_load_pd(&P.el[e[0]].x)), _mm_load_pd(&P.el[e[2]].x), 1);
  const __m256d p13 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_load_pd(&P.el[e[1]].x)), _mm_load_pd(&P.el[e[3]].x), 1);
  const __m256d rx = _mm256_sub_pd(_mm256_unpacklo_pd(p02, p13), bx), ry = _mm256_sub_pd(_mm256_unpackhi_pd(p02, p13), by);
  return {s0, s1, _mm256_add_pd(s2, _mm256_sub_pd(_mm256_mul_pd(rx, s1), _mm256_mul_pd(ry, s0)))};
}

// Bodies of one element each, four in lanes: fx = 0 + ex, fy = 0 + ey, tq = 0 + m, gather_body's sums.
// Bodies of two, or a mixture of bodies of one and two: the first elements of the four in lanes, then the
// second ones, the bodies' centroids in the same lanes: fx = (0 + ex0) + ex1, and so on.
PILEBED_AVX2 inline Force4 gather4(const BodyPass& P, std::int64_t b) {
  const __m256d zero = _mm256_setzero_pd();
  const __m256d bx = _mm256_loadu_pd(P.x + b), by = _mm256_loadu_pd(P.y + b);
  const int e = P.e0[b];
  Force4 F;
  const int pat = small_bodies(P, b);
  if (pat == 0) {
    const int one[4] = {e, e + 1, e + 2, e + 3};
    const Sums4 S = sums4(P, one, bx, by);
    F = {_mm256_add_pd(zero, S.ex), _mm256_add_pd(zero, S.ey), _mm256_add_pd(zero, S.m)};
  } else if (pat > 0) {
    // A body of one element takes its element again as its second, whose sum the first sums4 has just
    // cleared, and its second lane is masked to +0: (0 + ex) + 0 is 0 + ex to the bit (0 + ex is never −0).
    int first[4], second[4];
    for (int i = 0, k = e; i < 4; ++i) {
      first[i] = k;
      k += 1 + (pat >> i & 1);
      second[i] = k - 1;
    }
    const Sums4 A = sums4(P, first, bx, by), B = sums4(P, second, bx, by);
    const __m256d two = _mm256_load_pd(reinterpret_cast<const double*>(kGroup.two[pat]));
    F = {_mm256_add_pd(_mm256_add_pd(zero, A.ex), _mm256_and_pd(two, B.ex)),
         _mm256_add_pd(_mm256_add_pd(zero, A.ey), _mm256_and_pd(two, B.ey)),
         _mm256_add_pd(_mm256_add_pd(zero, A.m), _mm256_and_pd(two, B.m))};
  } else {
    alignas(32) double g[3][4];
    for (int i = 0; i < 4; ++i) gather_body(P, b + i, g[0][i], g[1][i], g[2][i]);
    F = {_mm256_load_pd(g[0]), _mm256_load_pd(g[1]), _mm256_load_pd(g[2])};
  }
  _mm256_storeu_pd(P.fx + b, F.fx);
  _mm256_storeu_pd(P.fy + b, F.fy);
  _mm256_storeu_pd(P.tq + b, F.tq);
  return F;
}

// A half-kick's increments h·(f/m + g), h·τ/I of four bodies.
struct Kick4 {
  __m256d ax, ay, aw;
};
PILEBED_AVX2 inline Kick4 kick4(const BodyPass& P, std::int64_t b, const Force4& F) {
  const __m256d h = _mm256_set1_pd(P.h);
  const __m256d im = _mm256_loadu_pd(P.im + b), iI = _mm256_loadu_pd(P.iI + b);
  return {_mm256_mul_pd(h, _mm256_add_pd(_mm256_mul_pd(F.fx, im), _mm256_set1_pd(P.gx))),
          _mm256_mul_pd(h, _mm256_add_pd(_mm256_mul_pd(F.fy, im), _mm256_set1_pd(P.gy))),
          _mm256_mul_pd(h, _mm256_mul_pd(F.tq, iI))};
}

// Four dynamic bodies b .. b + 3: the half-kick (twice, fused: the second half of this step and the first of
// the next, the same increments), drift and rotation in lanes, then their elements (in lanes where the bodies
// own one or two elements each, in any mixture, else body by body). Returns the largest squared element
// displacement. Inlined into its two callers: called, it took its pass's pointers and the forces back from
// memory (in-process A/B of the gather + kick, inlined / called: 0.955 bench clumps, 0.937 discs, 0.929 a
// study-scale cure; workflows/validation/bench/inline_kick.txt).
PILEBED_AVX2 __attribute__((always_inline)) inline double kick_drift4(const BodyPass& P, std::int64_t b, const Force4& F, bool twice) {
  const Kick4 K = kick4(P, b, F);
  const __m256d dt = _mm256_set1_pd(P.dt);
  Pose4 Q;
  Q.vx = _mm256_add_pd(_mm256_loadu_pd(P.vx + b), K.ax);
  Q.vy = _mm256_add_pd(_mm256_loadu_pd(P.vy + b), K.ay);
  Q.om = _mm256_add_pd(_mm256_loadu_pd(P.om + b), K.aw);
  if (twice) {
    Q.vx = _mm256_add_pd(Q.vx, K.ax);
    Q.vy = _mm256_add_pd(Q.vy, K.ay);
    Q.om = _mm256_add_pd(Q.om, K.aw);
  }
  Q.x = _mm256_add_pd(_mm256_loadu_pd(P.x + b), _mm256_mul_pd(dt, Q.vx));
  Q.y = _mm256_add_pd(_mm256_loadu_pd(P.y + b), _mm256_mul_pd(dt, Q.vy));
  const __m256d phi = _mm256_mul_pd(dt, Q.om);
  _mm256_storeu_pd(P.th + b, _mm256_add_pd(_mm256_loadu_pd(P.th + b), phi));
  Q.c = _mm256_loadu_pd(P.c + b);
  Q.s = _mm256_loadu_pd(P.s + b);
  rotate4(Q.c, Q.s, phi);
  _mm256_storeu_pd(P.x + b, Q.x);
  _mm256_storeu_pd(P.y + b, Q.y);
  _mm256_storeu_pd(P.c + b, Q.c);
  _mm256_storeu_pd(P.s + b, Q.s);
  _mm256_storeu_pd(P.vx + b, Q.vx);
  _mm256_storeu_pd(P.vy + b, Q.vy);
  _mm256_storeu_pd(P.om + b, Q.om);
  __m256d dm = _mm256_setzero_pd();
  const int pat = small_bodies(P, b);
  if (pat == 0) {
    dm = place4(P, P.e0[b], Q, dm);
  } else if (pat == 15) {
    dm = place4(P, P.e0[b], pose_pairs(Q, false), dm);
    dm = place4(P, P.e0[b] + 4, pose_pairs(Q, true), dm);
  } else if (pat > 0) {  // a mixture of bodies of one and two: 5 to 7 elements
    dm = place4(P, P.e0[b], pose_lanes(Q, kGroup.lanes[pat][0]), dm);
    dm = place4(P, P.e0[b] + 4, pose_lanes(Q, kGroup.lanes[pat][1]), dm, __builtin_popcount(static_cast<unsigned>(pat)));
  } else {
    double m = 0;
    for (std::int64_t i = b; i < b + 4; ++i)
      m = std::max(m, place_elements(P, i, P.x[i], P.y[i], P.c[i], P.s[i], P.vx[i], P.vy[i], P.om[i]));
    return m;
  }
  alignas(32) double d4[4];
  _mm256_store_pd(d4, dm);
  return std::max(std::max(d4[0], d4[1]), std::max(d4[2], d4[3]));
}

inline bool four_dynamic(const BodyPass& P, std::int64_t b, std::int64_t b1) {
  return b + 4 <= b1 && P.kind[b] == BodyKind::Dynamic && P.kind[b + 1] == BodyKind::Dynamic &&
         P.kind[b + 2] == BodyKind::Dynamic && P.kind[b + 3] == BodyKind::Dynamic;
}

PILEBED_AVX2 DriftBounds gather_kick_avx2_body(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick,
                                               bool fuse) {
  DriftBounds out;
  std::int64_t b = b0;
  while (b < b1) {
    if (kick && four_dynamic(P, b, b1)) {
      const Force4 F = gather4(P, b);
      if (fuse) {
        out.dmax2 = std::max(out.dmax2, kick_drift4(P, b, F, true));
      } else {  // the second half-kick alone
        const Kick4 K = kick4(P, b, F);
        _mm256_storeu_pd(P.vx + b, _mm256_add_pd(_mm256_loadu_pd(P.vx + b), K.ax));
        _mm256_storeu_pd(P.vy + b, _mm256_add_pd(_mm256_loadu_pd(P.vy + b), K.ay));
        _mm256_storeu_pd(P.om + b, _mm256_add_pd(_mm256_loadu_pd(P.om + b), K.aw));
      }
      b += 4;
      continue;
    }
    if (P.kind[b] == BodyKind::Dynamic) {
      double fx, fy, tq;
      gather_body(P, b, fx, fy, tq);
      finish_dynamic(P, b, fx, fy, tq, kick, fuse, out);
    } else {
      finish_driven(P, b, fuse, out);
    }
    ++b;
  }
  return out;
}

PILEBED_AVX2 DriftBounds kick_drift_avx2_body(const BodyPass& P, std::int64_t b0, std::int64_t b1) {
  DriftBounds out;
  std::int64_t b = b0;
  while (b < b1) {
    if (four_dynamic(P, b, b1)) {
      const Force4 F{_mm256_loadu_pd(P.fx + b), _mm256_loadu_pd(P.fy + b), _mm256_loadu_pd(P.tq + b)};
      out.dmax2 = std::max(out.dmax2, kick_drift4(P, b, F, false));
      b += 4;
      continue;
    }
    out.dmax2 = std::max(out.dmax2, kick_drift_body(P, b));
    out.vk = std::max(out.vk, kinematic_speed(P, b));
    ++b;
  }
  return out;
}

}  // namespace

DriftBounds kick_drift_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1) {
  if (!vector_kernel_available()) return kick_drift_scalar(P, b0, b1);
  return kick_drift_avx2_body(P, b0, b1);
}

DriftBounds gather_kick_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick, bool fuse) {
  if (!vector_kernel_available()) return gather_kick_scalar(P, b0, b1, kick, fuse);
  return gather_kick_avx2_body(P, b0, b1, kick, fuse);
}

#else  // no x86-64: the scalar pass only

DriftBounds kick_drift_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1) {
  return kick_drift_scalar(P, b0, b1);
}

DriftBounds gather_kick_avx2(const BodyPass& P, std::int64_t b0, std::int64_t b1, bool kick, bool fuse) {
  return gather_kick_scalar(P, b0, b1, kick, fuse);
}

#endif

}  // namespace pilebed
