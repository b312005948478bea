#include "core/engine/pair_forces.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>

#include "core/engine/avx2.hpp"
#include "core/engine/contact_law.hpp"


namespace pilebed {

namespace {

std::atomic<bool> g_vector_on{true};

// One contact's force into the sums of its two elements: side a takes (fx, fy, ta), side b (−fx, −fy, tb);
// a side whose spill bit is set puts its contribution aside instead (ScatterPlan).
inline void scatter_scalar(ElemForce* S, const Contact& c, const ContactForce& f, std::uint8_t spill,
                           std::vector<SpillEntry>* aside) {
  if (spill & 1) aside->push_back({c.a, {f.fx, f.fy, f.ta, f.tb}});
  else S[c.a].add(f.fx, f.fy, f.ta);
  if (spill & 2) aside->push_back({c.b, {-f.fx, -f.fy, f.tb, f.ta}});
  else S[c.b].add(-f.fx, -f.fy, f.tb);
}

// One contact of the element–element range: its geometry, then its pair's law where the elements touch, or
// the release where they are apart with something held (nothing else where apart). The scalar kernel runs it
// for every contact; the vector kernel for the contacts of a group whose law has no four-lane evaluation,
// so both give the same bits. Returns whether it touches (its force is then to be added) and whether its
// overlap exceeds the limit.
struct PairOutcome {
  bool touching = false, bad = false;
};
inline PairOutcome pair_contact(World& w, std::int64_t k, double dt_hist) {
  Contact& c = w.contacts[k];
  ContactForce& f = w.cforce[k];
  const ElemHot& ea = w.el[c.a];
  const ElemHot& eb = w.el[c.b];
  const ElementGap g = element_gap(ea, eb);
  const bool apart = g.apart();
  if (apart && !contact_held(c, f)) return {};
  // The geometry, also where apart (the release books the last drift with it, as the vector kernel does).
  const double d = std::sqrt(g.d2);
  const double inv = 1.0 / d;
  const double nx = g.dx * inv, ny = g.dy * inv;
  const double delta = g.rs - d;
  const double arm_a = ea.r - 0.5 * delta, arm_b = eb.r - 0.5 * delta;
  // Contact-point velocities: v + ω × r, with r = +arm_a n for a and −arm_b n for b.
  const double vax = ea.vx - ea.w * arm_a * ny, vay = ea.vy + ea.w * arm_a * nx;
  const double vbx = eb.vx + eb.w * arm_b * ny, vby = eb.vy - eb.w * arm_b * nx;
  const ContactParams& p = w.pair_table[ea.mat * w.n_mat + eb.mat];
  if (apart) {
    release_contact(c, f, p.ks, nx, ny, vbx - vax, vby - vay, dt_hist);
    return {};
  }
  const auto sizes = [&] { return element_pair_sizes(ea.r, eb.r, w.binvm[w.ebody[c.a]], w.binvm[w.ebody[c.b]]); };
  const double ft = apply_contact_law(p, {nx, ny, delta, vbx - vax, vby - vay}, sizes, dt_hist, c, f);
  f.ta = arm_a * ft;
  f.tb = arm_b * ft;
  if (ea.driven | eb.driven) {
    // Work done on the system by a driven body: its contact force on the other
    // side times its own contact-point velocity.
    const double pw = (eb.driven ? f.fx * vbx + f.fy * vby : 0.0) - (ea.driven ? f.fx * vax + f.fy * vay : 0.0);
    c.w_bnd += pw * dt_hist;
  }
  return {true, delta > w.params.max_overlap_ratio * std::min(ea.r, eb.r)};
}

}  // namespace

// A pair apart adds nothing: its force is zero, and a sum that starts at +0 is never −0 (x + y rounds to −0
// only where both are −0), so adding ±0 would change no bit.
int pair_forces_scalar(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  ElemForce* S = w.esum.data();
  const std::uint8_t* spill = w.scatter.spill.data();
  int bad = 0;
  for (std::int64_t k = k0; k < k1; ++k) {
    const PairOutcome o = pair_contact(w, k, dt_hist);
    if (!o.touching) continue;
    bad |= o.bad;
    scatter_scalar(S, w.contacts[k], w.cforce[k], spill[k], aside);
  }
  return bad;
}

void add_aside(World& w, const std::vector<SpillEntry>& aside) {
  ElemForce* S = w.esum.data();
  for (const SpillEntry& e : aside) S[e.elem].add(e.f[0], e.f[1], e.f[2]);
}

void set_vector_kernel(bool on) { g_vector_on.store(on); }
bool vector_kernel_enabled() { return g_vector_on.load() && vector_kernel_available(); }

#if PILEBED_HAVE_AVX2

bool vector_kernel_available() {
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
}

namespace {

using avx2::transpose4;

// The fields of four elements: position and velocity (the first half of each ElemHot line), spin and radius.
struct Lanes {
  __m256d x, y, vx, vy, w, r;
};

PILEBED_AVX2 inline Lanes load_elements(const ElemHot* E, const std::int32_t (&s)[4]) {
  Lanes L;
  __m256d a0 = _mm256_load_pd(&E[s[0]].x), a1 = _mm256_load_pd(&E[s[1]].x);
  __m256d a2 = _mm256_load_pd(&E[s[2]].x), a3 = _mm256_load_pd(&E[s[3]].x);
  transpose4(a0, a1, a2, a3);
  L.x = a0; L.y = a1; L.vx = a2; L.vy = a3;
  // w and r are the line's fifth and sixth doubles: a 128-bit load each, lanes 0 and 2, 1 and 3 paired.
  const __m256d h02 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_load_pd(&E[s[0]].w)), _mm_load_pd(&E[s[2]].w), 1);  // w0 r0 w2 r2
  const __m256d h13 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_load_pd(&E[s[1]].w)), _mm_load_pd(&E[s[3]].w), 1);  // w1 r1 w3 r3
  L.w = _mm256_unpacklo_pd(h02, h13);  // w0 w1 w2 w3
  L.r = _mm256_unpackhi_pd(h02, h13);  // r0 r1 r2 r3
  return L;
}

// The contact points' velocities of four pairs, v + ω × r with r = +arm_a n for a and −arm_b n for b, as the
// scalar kernel computes them: the geometry's, and the law's where a lane is driven.
struct PointVelocities {
  __m256d vax, vay, vbx, vby;
};
PILEBED_AVX2 inline PointVelocities point_velocities(const Lanes& A, const Lanes& B, __m256d arm_a, __m256d arm_b,
                                                     __m256d nx, __m256d ny) {
  const __m256d wra = _mm256_mul_pd(A.w, arm_a), wrb = _mm256_mul_pd(B.w, arm_b);
  return {_mm256_sub_pd(A.vx, _mm256_mul_pd(wra, ny)), _mm256_add_pd(A.vy, _mm256_mul_pd(wra, nx)),
          _mm256_add_pd(B.vx, _mm256_mul_pd(wrb, ny)), _mm256_sub_pd(B.vy, _mm256_mul_pd(wrb, nx))};
}

// The lanes of a group that a stretch keeps (bit l: lane l), packed to the front: for each of the 16 masks, the
// 32-bit source lanes of _mm256_permutevar8x32 that move the kept doubles (two 32-bit lanes each) or the
// kept 32-bit offsets (lanes 0–3) forward in order.
struct PackTables {
  alignas(32) std::int32_t dbl[16][8];
  alignas(32) std::int32_t i32[16][8];
  constexpr PackTables() : dbl{}, i32{} {
    for (int m = 0; m < 16; ++m) {
      int p = 0;
      for (int l = 0; l < 4; ++l)
        if (m & (1 << l)) {
          dbl[m][2 * p] = 2 * l;
          dbl[m][2 * p + 1] = 2 * l + 1;
          i32[m][p] = l;
          ++p;
        }
    }
  }
};
constexpr PackTables kPack;

// Contacts a stretch takes: a multiple of four (only the last stretch has a scalar tail). 128 rather than 256:
// the buffer (11 KB) and the stretch's contacts then stay in the 32 KB L1 between the two loops (0.92-0.97 of
// the force pass at 256 on a study-scale install, 1.00 on a cure; workflows/validation/bench/packed_law.txt).
constexpr std::int64_t kStretch = 128;

// A stretch of the list, the contacts the law must see packed to the front: those that touch, and those
// apart whose spring or force is not yet zero (release_contact). The rest are apart with nothing to
// release: the law would leave their history, books and zero force as they are, and their zero force
// adds nothing to a sum (see the scalar kernel), so neither the law nor the adds visit them. On the study
// scale at rest they are 43% of the candidates (85,382, of which 48,448 touch), on the bench bed 28%.
// What the law reads of the two elements is kept with each (one array per field), computed here four
// lanes at a time: the normal, the overlap, the arms and the relative velocity of the contact points (the
// points' own velocities, which only a driven side's power needs, the law computes again where a lane is
// driven); `off` is the contact's offset in the stretch, in list order.
struct alignas(32) Stretch {
  // + 4: a group's packed store writes four entries wherever the packed list ends.
  double nx[kStretch + 4], ny[kStretch + 4], delta[kStretch + 4], arm_a[kStretch + 4], arm_b[kStretch + 4];
  double vrx[kStretch + 4], vry[kStretch + 4], touch[kStretch + 4];
  std::int32_t off[kStretch + 4];
  std::int64_t n = 0;  // contacts kept
};

// The lanes of v that a pack table row keeps, stored at dst onwards.
PILEBED_AVX2 inline void put_packed(double* dst, __m256d v, __m256i row) {
  _mm256_storeu_pd(dst, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), row)));
}

// How many contacts ahead the geometry asks for side b's element line (a prefetch): the list is in key order,
// so side a walks the elements nearly in slot order, which the hardware prefetcher follows, and side b jumps
// to the neighbours of a cell row away, whose lines the chain of loads, square root and division otherwise
// waits for. In-process A/B of the force pass with and without (workflows/validation/bench/prefetch_b.txt):
// 0.96-0.97 on the clump bench, 0.98 discs, 0.99 a study-scale cure, for 4 to 16 contacts ahead; side a
// too: no better.
constexpr std::int64_t kPrefetchAhead = 8;

// Groups of four contacts from k0 into st; returns 1 if one that touches exceeds the overlap limit. The
// geometry is pair_forces_scalar's, operation for operation. Side b's line of the contact kPrefetchAhead
// on is prefetched while that contact is before k_end.
PILEBED_AVX2 int geometry_avx2(const World& w, std::int64_t k0, std::int64_t groups, std::int64_t k_end, Stretch& st) {
  const Contact* C = w.contacts.data();
  const ContactForce* F = w.cforce.data();
  const ElemHot* E = w.el.data();
  const __m256d half = _mm256_set1_pd(0.5), one = _mm256_set1_pd(1.0);
  const __m256d ratio = _mm256_set1_pd(w.params.max_overlap_ratio);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 0, 0, 0, 0);
  int bad = 0;
  std::int64_t n = 0;
  for (std::int64_t q = 0; q < groups; ++q) {
    const Contact* c = C + k0 + 4 * q;
    const ContactForce* f = F + k0 + 4 * q;
    if (k0 + 4 * q + kPrefetchAhead + 4 <= k_end)
      for (int l = 0; l < 4; ++l) _mm_prefetch(reinterpret_cast<const char*>(&E[c[kPrefetchAhead + l].b]), _MM_HINT_T0);
    const std::int32_t sa[4] = {c[0].a, c[1].a, c[2].a, c[3].a};
    const std::int32_t sb[4] = {c[0].b, c[1].b, c[2].b, c[3].b};
    const Lanes A = load_elements(E, sa), B = load_elements(E, sb);
    // Touching unless d2 >= rs² (a NaN counts as touching there too).
    const __m256d dx = _mm256_sub_pd(B.x, A.x), dy = _mm256_sub_pd(B.y, A.y);
    const __m256d rs = _mm256_add_pd(A.r, B.r);
    const __m256d d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
    const __m256d touch = _mm256_cmp_pd(d2, _mm256_mul_pd(rs, rs), _CMP_NGE_UQ);
    const __m256d d = _mm256_sqrt_pd(d2);
    const __m256d inv = _mm256_div_pd(one, d);
    const __m256d nx = _mm256_mul_pd(dx, inv), ny = _mm256_mul_pd(dy, inv);
    const __m256d delta = _mm256_sub_pd(rs, d);
    const __m256d arm_a = _mm256_sub_pd(A.r, _mm256_mul_pd(half, delta));
    const __m256d arm_b = _mm256_sub_pd(B.r, _mm256_mul_pd(half, delta));
    const __m256d over = _mm256_cmp_pd(delta, _mm256_mul_pd(ratio, _mm256_min_pd(B.r, A.r)), _CMP_GT_OQ);
    bad |= _mm256_movemask_pd(_mm256_and_pd(touch, over)) != 0;
    // Kept: touching, or something to release (contact_held: fs, fx, fy, vis_n or vis_t not zero). The test
    // is made on the bits, in the integer units, which the vector units' shuffles leave free: a double is ±0
    // exactly where its bits shifted left by one are all zero (a NaN is not zero, as with != 0).
    int held = 0;
    for (int l = 0; l < 4; ++l) {
      std::uint64_t s_bits, x_bits, y_bits, n_bits, t_bits;
      std::memcpy(&s_bits, &c[l].fs, 8);
      std::memcpy(&x_bits, &f[l].fx, 8);
      std::memcpy(&y_bits, &f[l].fy, 8);
      std::memcpy(&n_bits, &c[l].vis_n, 8);
      std::memcpy(&t_bits, &c[l].vis_t, 8);
      held |= static_cast<int>(((s_bits | x_bits | y_bits | n_bits | t_bits) << 1) != 0) << l;
    }
    const int keep = _mm256_movemask_pd(touch) | held;
    if (keep == 0) continue;
    const __m256i pd = _mm256_load_si256(reinterpret_cast<const __m256i*>(kPack.dbl[keep]));
    put_packed(st.nx + n, nx, pd);
    put_packed(st.ny + n, ny, pd);
    put_packed(st.delta + n, delta, pd);
    put_packed(st.arm_a + n, arm_a, pd);
    put_packed(st.arm_b + n, arm_b, pd);
    const PointVelocities v = point_velocities(A, B, arm_a, arm_b, nx, ny);
    put_packed(st.vrx + n, _mm256_sub_pd(v.vbx, v.vax), pd);
    put_packed(st.vry + n, _mm256_sub_pd(v.vby, v.vay), pd);
    put_packed(st.touch + n, touch, pd);
    const __m256i off = _mm256_add_epi32(lane, _mm256_set1_epi32(static_cast<std::int32_t>(4 * q)));
    const __m256i pi = _mm256_load_si256(reinterpret_cast<const __m256i*>(kPack.i32[keep]));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(st.off + n), _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(off, pi)));
    n += __builtin_popcount(static_cast<unsigned>(keep));
  }
  // The last group of the law takes four: its missing lanes repeat the last contact kept, which the law then
  // computes from the same inputs and stores, with the same values, more than once.
  for (std::int64_t i = n; n > 0 && i % 4 != 0; ++i) {
    for (double* a : {st.nx, st.ny, st.delta, st.arm_a, st.arm_b, st.vrx, st.vry, st.touch}) a[i] = a[n - 1];
    st.off[i] = st.off[n - 1];
  }
  st.n = n;
  return bad;
}

// One contact parameter across the lanes: a broadcast where the four pairs share their materials (nearly
// always), else one value per lane.
#define PILEBED_PARAM(field)                                                                             \
  (same ? _mm256_set1_pd(P[0]->field) : _mm256_set_pd(P[3]->field, P[2]->field, P[1]->field, P[0]->field))

// What a four-lane evaluation reads of four contacts (the geometry of the stretch, the history and books
// loaded from the contacts) and what it gives back (the new history and books, blended for touching and
// apart; the force and the tangential force where touching).
struct Law4In {
  __m256d nx, ny, delta, touch, vrx, vry;
  __m256d FS, DV, DF, VN, VT;  // fs, d_visc, d_fric, vis_n, vis_t as loaded
};
struct Law4Out {
  __m256d fs, dv, df, vn, vt;  // the contact's new history and books
  __m256d fx, fy, ft;          // where touching: the force on a and F_t
};

// LinearLaw's four-lane evaluation (contact_law.hpp): evaluate_contact<LinearLaw> where touching,
// release_contact where apart, term for term, the branches turned into selects.
PILEBED_AVX2 __attribute__((always_inline)) inline Law4Out linear_law4(const ContactParams* const (&P)[4], bool same, __m256d dt, const Law4In& in) {
  const __m256d zero = _mm256_setzero_pd(), two = _mm256_set1_pd(2.0), sign = _mm256_set1_pd(-0.0);
  const __m256d kn = PILEBED_PARAM(kn), ks = PILEBED_PARAM(ks), cn = PILEBED_PARAM(cn);
  const __m256d cs = PILEBED_PARAM(cs), mu = PILEBED_PARAM(mu);
  const __m256d nx = in.nx, ny = in.ny, delta = in.delta, touch = in.touch, vrx = in.vrx, vry = in.vry;
  const __m256d FS = in.FS, DV = in.DV, DF = in.DF, VN = in.VN, VT = in.VT;

  const __m256d ddot = _mm256_xor_pd(_mm256_add_pd(_mm256_mul_pd(vrx, nx), _mm256_mul_pd(vry, ny)), sign);
  const __m256d vt = _mm256_sub_pd(_mm256_mul_pd(vry, nx), _mm256_mul_pd(vrx, ny));
  const __m256d fel = _mm256_mul_pd(kn, delta);
  __m256d fn = _mm256_add_pd(fel, _mm256_mul_pd(cn, ddot));
  fn = _mm256_blendv_pd(fn, zero, _mm256_cmp_pd(fn, zero, _CMP_LT_OQ));
  const __m256d s_try = _mm256_add_pd(FS, _mm256_mul_pd(_mm256_mul_pd(ks, vt), dt));
  const __m256d ft_try = _mm256_add_pd(s_try, _mm256_mul_pd(cs, vt));
  const __m256d cap = _mm256_mul_pd(mu, fn);
  const __m256d sliding = _mm256_cmp_pd(_mm256_andnot_pd(sign, ft_try), cap, _CMP_GT_OQ);
  const __m256d capped = _mm256_or_pd(_mm256_and_pd(sign, ft_try), _mm256_andnot_pd(sign, cap));  // copysign
  const __m256d ft = _mm256_blendv_pd(ft_try, capped, sliding);
  const __m256d s = _mm256_blendv_pd(s_try, ft, sliding);
  const __m256d nfn = _mm256_xor_pd(fn, sign);
  Law4Out out;
  out.fx = _mm256_sub_pd(_mm256_mul_pd(nfn, nx), _mm256_mul_pd(ft, ny));
  out.fy = _mm256_add_pd(_mm256_mul_pd(nfn, ny), _mm256_mul_pd(ft, nx));
  out.ft = ft;
  // The books: the trapezoid of the viscous forces over the drift (contact_law.hpp).
  const __m256d half = _mm256_set1_pd(0.5);
  const __m256d vis_n = _mm256_sub_pd(fn, fel);
  const __m256d vis_t = _mm256_blendv_pd(_mm256_mul_pd(cs, vt), zero, sliding);
  const __m256d visc_touch = _mm256_add_pd(
      DV, _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(half, _mm256_add_pd(VN, vis_n)), ddot),
                                      _mm256_mul_pd(_mm256_mul_pd(half, _mm256_add_pd(VT, vis_t)), vt)),
                        dt));
  const __m256d visc_release = _mm256_add_pd(
      DV, _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(half, VN), ddot), _mm256_mul_pd(_mm256_mul_pd(half, VT), vt)),
                        dt));
  // The friction books' one division: (s² − FS²) / 2ks where touching (used where it slides), FS² / 2ks
  // where apart (used where a held spring is released). No lane uses both, and a group where no lane uses
  // either (most, in a bed at rest) skips it.
  const __m256d fs_set = _mm256_cmp_pd(FS, zero, _CMP_NEQ_UQ);
  const __m256d fs2 = _mm256_mul_pd(FS, FS);
  __m256d q_fric = zero;
  if (_mm256_movemask_pd(_mm256_blendv_pd(fs_set, sliding, touch)) != 0)
    q_fric = _mm256_div_pd(_mm256_blendv_pd(fs2, _mm256_sub_pd(_mm256_mul_pd(s, s), fs2), touch), _mm256_mul_pd(two, ks));
  const __m256d fric_slide =
      _mm256_add_pd(DF, _mm256_sub_pd(_mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(half, _mm256_add_pd(FS, s)), vt), dt), q_fric));
  // release_contact(), where apart: a spring that held force is released, the force cleared. A contact
  // kept that is apart is kept for that (its spring or force was not zero), so every lane apart releases.
  const __m256d fric_release = _mm256_blendv_pd(DF, _mm256_add_pd(DF, q_fric), fs_set);
  out.fs = _mm256_and_pd(touch, s);
  out.dv = _mm256_blendv_pd(visc_release, visc_touch, touch);
  out.df = _mm256_blendv_pd(fric_release, _mm256_blendv_pd(DF, fric_slide, sliding), touch);
  out.vn = _mm256_and_pd(touch, vis_n);
  out.vt = _mm256_and_pd(touch, vis_t);
  return out;
}

#undef PILEBED_PARAM

// The contacts of a group whose law has no four-lane evaluation, one by one as the scalar kernel does them;
// the lanes past the end of the packed list repeat its last contact and are left out. Out of line: the
// linear law's loop keeps its registers.
[[gnu::noinline, gnu::cold]] void law_lanes_scalar(World& w, double dt_hist, const std::int64_t (&j)[4], std::int64_t lanes) {
  for (std::int64_t l = 0; l < lanes; ++l) pair_contact(w, j[l], dt_hist);
}

// The law on the contacts st keeps (from k0), four at a time: the four-lane evaluation where the four pairs
// are of a law that has one (the linear law), else each contact on its own as the scalar kernel does it
// (pair_contact); then the torques, a driven side's power and the stores. kMixed false: every pair of the
// table is linear, and the loop asks no group for its law.
template <bool kMixed>
PILEBED_AVX2 void law_avx2(World& w, double dt_hist, std::int64_t k0, const Stretch& st) {
  const ElemHot* E = w.el.data();
  Contact* C = w.contacts.data();
  ContactForce* F = w.cforce.data();
  const ContactParams* PT = w.pair_table.data();
  const std::uint32_t* CL = w.cclass.data();
  const __m256i driven_a = _mm256_set1_epi64x(World::kClassDrivenA), driven_b = _mm256_set1_epi64x(World::kClassDrivenB);
  const __m256d dt = _mm256_set1_pd(dt_hist);
  for (std::int64_t i = 0; i < st.n; i += 4) {
    const std::int64_t j[4] = {k0 + st.off[i], k0 + st.off[i + 1], k0 + st.off[i + 2], k0 + st.off[i + 3]};
    // The pair classes of the four (World::cclass): the material pair and the driven sides.
    const std::uint32_t cl[4] = {CL[j[0]], CL[j[1]], CL[j[2]], CL[j[3]]};
    const std::uint32_t p0 = cl[0] & World::kClassPair;
    const bool same = (cl[1] & World::kClassPair) == p0 && (cl[2] & World::kClassPair) == p0 &&
                      (cl[3] & World::kClassPair) == p0;
    const ContactParams* P[4];
    for (int l = 0; l < 4; ++l) P[l] = PT + (cl[l] & World::kClassPair);
    if constexpr (kMixed) {
      const bool linear = same ? P[0]->law == ContactLaw::linear
                               : P[0]->law == ContactLaw::linear && P[1]->law == ContactLaw::linear &&
                                     P[2]->law == ContactLaw::linear && P[3]->law == ContactLaw::linear;
      if (!linear) {
        law_lanes_scalar(w, dt_hist, j, std::min<std::int64_t>(4, st.n - i));
        continue;
      }
    }
    Contact* c[4] = {C + j[0], C + j[1], C + j[2], C + j[3]};
    ContactForce* f[4] = {F + j[0], F + j[1], F + j[2], F + j[3]};
    const __m256i cl64 = _mm256_cvtepu32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(cl)));
    const __m256d da = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(cl64, driven_a), driven_a));
    const __m256d db = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(cl64, driven_b), driven_b));
    Law4In in;
    // History and books (fs, d_visc, d_fric, w_bnd are contiguous in a Contact).
    __m256d WB = _mm256_loadu_pd(&c[3]->fs);
    in.FS = _mm256_loadu_pd(&c[0]->fs);
    in.DV = _mm256_loadu_pd(&c[1]->fs);
    in.DF = _mm256_loadu_pd(&c[2]->fs);
    transpose4(in.FS, in.DV, in.DF, WB);
    // The viscous forces of the last evaluation (vis_n, vis_t follow w_bnd): lanes 0 and 2, then 1 and 3.
    const __m256d V02 = _mm256_set_m128d(_mm_loadu_pd(&c[2]->vis_n), _mm_loadu_pd(&c[0]->vis_n));
    const __m256d V13 = _mm256_set_m128d(_mm_loadu_pd(&c[3]->vis_n), _mm_loadu_pd(&c[1]->vis_n));
    in.VN = _mm256_unpacklo_pd(V02, V13);
    in.VT = _mm256_unpackhi_pd(V02, V13);
    in.nx = _mm256_load_pd(st.nx + i);
    in.ny = _mm256_load_pd(st.ny + i);
    in.delta = _mm256_load_pd(st.delta + i);
    in.touch = _mm256_load_pd(st.touch + i);
    in.vrx = _mm256_load_pd(st.vrx + i);
    in.vry = _mm256_load_pd(st.vry + i);
    const Law4Out out = linear_law4(P, same, dt, in);
    const __m256d touch = in.touch;

    const __m256d ta = _mm256_mul_pd(_mm256_load_pd(st.arm_a + i), out.ft);
    const __m256d tb = _mm256_mul_pd(_mm256_load_pd(st.arm_b + i), out.ft);
    // A driven side's power (the pile's contacts only): its contact point's velocity, computed again from the
    // element lines by the geometry's point_velocities().
    __m256d wb_touch = WB;
    if (_mm256_movemask_pd(_mm256_or_pd(da, db)) != 0) [[unlikely]] {
      const std::int32_t sa[4] = {c[0]->a, c[1]->a, c[2]->a, c[3]->a};
      const std::int32_t sb[4] = {c[0]->b, c[1]->b, c[2]->b, c[3]->b};
      const Lanes A = load_elements(E, sa), B = load_elements(E, sb);
      const PointVelocities v =
          point_velocities(A, B, _mm256_load_pd(st.arm_a + i), _mm256_load_pd(st.arm_b + i), in.nx, in.ny);
      const __m256d pw =
          _mm256_sub_pd(_mm256_and_pd(db, _mm256_add_pd(_mm256_mul_pd(out.fx, v.vbx), _mm256_mul_pd(out.fy, v.vby))),
                        _mm256_and_pd(da, _mm256_add_pd(_mm256_mul_pd(out.fx, v.vax), _mm256_mul_pd(out.fy, v.vay))));
      wb_touch = _mm256_add_pd(WB, _mm256_mul_pd(pw, dt));
    }

    __m256d fs_new = out.fs, dv_new = out.dv, df_new = out.df;
    __m256d wb_new = _mm256_blendv_pd(WB, wb_touch, _mm256_and_pd(touch, _mm256_or_pd(da, db)));
    transpose4(fs_new, dv_new, df_new, wb_new);
    _mm256_storeu_pd(&c[0]->fs, fs_new);
    _mm256_storeu_pd(&c[1]->fs, dv_new);
    _mm256_storeu_pd(&c[2]->fs, df_new);
    _mm256_storeu_pd(&c[3]->fs, wb_new);
    const __m256d W02 = _mm256_unpacklo_pd(out.vn, out.vt), W13 = _mm256_unpackhi_pd(out.vn, out.vt);
    _mm_storeu_pd(&c[0]->vis_n, _mm256_castpd256_pd128(W02));
    _mm_storeu_pd(&c[2]->vis_n, _mm256_extractf128_pd(W02, 1));
    _mm_storeu_pd(&c[1]->vis_n, _mm256_castpd256_pd128(W13));
    _mm_storeu_pd(&c[3]->vis_n, _mm256_extractf128_pd(W13, 1));
    __m256d fx_new = _mm256_and_pd(touch, out.fx);
    __m256d fy_new = _mm256_and_pd(touch, out.fy);
    __m256d ta_new = _mm256_and_pd(touch, ta);
    __m256d tb_new = _mm256_and_pd(touch, tb);
    transpose4(fx_new, fy_new, ta_new, tb_new);
    _mm256_storeu_pd(&f[0]->fx, fx_new);
    _mm256_storeu_pd(&f[1]->fx, fy_new);
    _mm256_storeu_pd(&f[2]->fx, ta_new);
    _mm256_storeu_pd(&f[3]->fx, tb_new);
  }
}

// One side's contribution: added into its element's sum, or put aside (its spill bit).
PILEBED_AVX2 inline void add_or_aside(ElemForce* S, std::int32_t e, __m256d v, bool put_aside,
                                      std::vector<SpillEntry>* aside) {
  if (put_aside) [[unlikely]] {
    SpillEntry x;
    x.elem = e;
    _mm256_storeu_pd(x.f, v);
    aside->push_back(x);
    return;
  }
  _mm256_store_pd(&S[e].fx, _mm256_add_pd(_mm256_load_pd(&S[e].fx), v));
}

// Contacts k0 + off[i], i < n, into their elements' sums in that order: side a adds (fx, fy, ta), side b
// (−fx, −fy, tb), as one four-lane add each (the fourth lane means nothing). kAside false: a stretch with
// no spill bit set (every stretch of the first chunk, or of the only one, and most of a later chunk's), whose
// bits are then not read.
template <bool kAside>
PILEBED_AVX2 void scatter_avx2(World& w, std::int64_t k0, const std::int32_t* off, std::int64_t n,
                               std::vector<SpillEntry>* aside) {
  ElemForce* S = w.esum.data();
  const Contact* C = w.contacts.data();
  const ContactForce* F = w.cforce.data();
  const std::uint8_t* spill = w.scatter.spill.data();
  const __m256d flip_xy = _mm256_set_pd(0.0, 0.0, -0.0, -0.0);
  for (std::int64_t i = 0; i < n; ++i) {
    const std::int64_t k = k0 + off[i];
    const __m256d f = _mm256_loadu_pd(&F[k].fx);
    const __m256d fb = _mm256_xor_pd(_mm256_permute_pd(f, 0b0110), flip_xy);  // −fx, −fy, tb, ta
    if constexpr (kAside) {
      add_or_aside(S, C[k].a, f, spill[k] & 1, aside);
      add_or_aside(S, C[k].b, fb, spill[k] & 2, aside);
    } else {
      add_or_aside(S, C[k].a, f, false, nullptr);
      add_or_aside(S, C[k].b, fb, false, nullptr);
    }
  }
}

// Whether any of the n spill bytes from p is set. A later chunk's contacts that put something aside are those
// that meet an element an earlier chunk met, a cell row or so at its start: its other stretches add without
// reading the bytes one by one.
inline bool any_spill(const std::uint8_t* p, std::int64_t n) {
  std::uint64_t any = 0;
  std::int64_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t v;
    std::memcpy(&v, p + i, 8);
    any |= v;
  }
  for (; i < n; ++i) any |= p[i];
  return any != 0;
}

}  // namespace

// Stretch by stretch: the geometry (and which contacts the law must see), the law on those, then their adds
// into the element sums in list order (the others add zero), while the stretch is in cache. The adds are a
// pass of their own: at the end of the law's long dependency chain they cost more than the old gather did.
int pair_forces_avx2(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  if (!vector_kernel_available()) return pair_forces_scalar(w, dt_hist, k0, k1, aside);
  Stretch st;
  int bad = 0;
  const bool mixed = std::any_of(w.pair_table.begin(), w.pair_table.end(),
                                 [](const ContactParams& p) { return p.law != ContactLaw::linear; });
  for (std::int64_t k = k0; k < k1; k += kStretch) {
    const std::int64_t ke = std::min(k1, k + kStretch), kv = k + (ke - k) / 4 * 4;
    bad |= geometry_avx2(w, k, (kv - k) / 4, k1, st);
    if (mixed) law_avx2<true>(w, dt_hist, k, st);
    else law_avx2<false>(w, dt_hist, k, st);
    if (any_spill(w.scatter.spill.data() + k, kv - k)) scatter_avx2<true>(w, k, st.off, st.n, aside);
    else scatter_avx2<false>(w, k, st.off, st.n, nullptr);
    if (kv < ke) bad |= pair_forces_scalar(w, dt_hist, kv, ke, aside);  // the tail below four, adds last in the list
  }
  return bad;
}

#else  // no x86-64: the scalar kernel only

bool vector_kernel_available() { return false; }
int pair_forces_avx2(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  return pair_forces_scalar(w, dt_hist, k0, k1, aside);
}

#endif

}  // namespace pilebed
