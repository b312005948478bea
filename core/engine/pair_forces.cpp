#include "core/engine/pair_forces.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>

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

}  // namespace

// Per touching pair: ≈70 flops, one sqrt, one division; the loop streams contacts (40 B) and forces
// (32 B), reads two element lines and, unless `aside` is null (the forces alone), adds into two element
// sums. A pair apart adds nothing: its force is zero, and a sum that starts at +0 is never −0 (x + y rounds
// to −0 only where both are −0), so adding ±0 would change no bit.

int pair_forces_scalar(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  ElemForce* S = w.esum.data();
  const std::uint8_t* spill = w.scatter.spill.data();
  const double ratio = w.params.max_overlap_ratio;
  Contact* C = w.contacts.data();
  ContactForce* F = w.cforce.data();
  const ElemHot* E = w.el.data();
  const ContactParams* PT = w.pair_table.data();
  const int nm = w.n_mat;
  int bad = 0;
  for (std::int64_t k = k0; k < k1; ++k) {
    Contact& c = C[k];
    const ElemHot& ea = E[c.a];
    const ElemHot& eb = E[c.b];
    const double dx = eb.x - ea.x, dy = eb.y - ea.y;
    const double rs = ea.r + eb.r;
    const double d2 = dx * dx + dy * dy;
    if (d2 >= rs * rs) {
      if (c.fs != 0 || F[k].fx != 0 || F[k].fy != 0) release_contact(c, F[k], PT[ea.mat * nm + eb.mat].ks);
      continue;
    }
    const double d = std::sqrt(d2);
    const double inv = 1.0 / d;
    const double nx = dx * inv, ny = dy * inv;
    const double delta = rs - d;
    const double arm_a = ea.r - 0.5 * delta, arm_b = eb.r - 0.5 * delta;
    // Contact-point velocities: v + ω × r, with r = +arm_a n for a and −arm_b n for b.
    const double vax = ea.vx - ea.w * arm_a * ny, vay = ea.vy + ea.w * arm_a * nx;
    const double vbx = eb.vx + eb.w * arm_b * ny, vby = eb.vy - eb.w * arm_b * nx;
    const double ft = apply_contact_law(PT[ea.mat * nm + eb.mat], nx, ny, delta, vbx - vax, vby - vay, dt_hist, c, F[k]);
    F[k].ta = arm_a * ft;
    F[k].tb = arm_b * ft;
    if (ea.driven | eb.driven) {
      // Work done on the system by a driven body: its contact force on the other
      // side times its own contact-point velocity.
      const double pw = (eb.driven ? F[k].fx * vbx + F[k].fy * vby : 0.0) -
                        (ea.driven ? F[k].fx * vax + F[k].fy * vay : 0.0);
      c.w_bnd += pw * dt_hist;
    }
    bad |= delta > ratio * std::min(ea.r, eb.r);
    if (aside) scatter_scalar(S, c, F[k], spill[k], aside);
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
  // w and r are the line's fifth and sixth doubles: two 128-bit loads per pair of lanes.
  const __m256d h01 = _mm256_set_m128d(_mm_load_pd(&E[s[1]].w), _mm_load_pd(&E[s[0]].w));  // w0 r0 w1 r1
  const __m256d h23 = _mm256_set_m128d(_mm_load_pd(&E[s[3]].w), _mm_load_pd(&E[s[2]].w));  // w2 r2 w3 r3
  const __m256d lo = _mm256_permute2f128_pd(h01, h23, 0x20);  // w0 r0 w2 r2
  const __m256d hi = _mm256_permute2f128_pd(h01, h23, 0x31);  // w1 r1 w3 r3
  L.w = _mm256_unpacklo_pd(lo, hi);  // w0 w1 w2 w3
  L.r = _mm256_unpackhi_pd(lo, hi);  // r0 r1 r2 r3
  return L;
}

// One contact parameter across the lanes: a broadcast where the four pairs share their materials (nearly
// always), else one value per lane.
#define PILEBED_PARAM(field)                                                                             \
  (same ? _mm256_set1_pd(P[0]->field) : _mm256_set_pd(P[3]->field, P[2]->field, P[1]->field, P[0]->field))

PILEBED_AVX2 int pair_forces_avx2_body(World& w, double dt_hist, std::int64_t k0, std::int64_t k1) {
  Contact* C = w.contacts.data();
  ContactForce* F = w.cforce.data();
  const ElemHot* E = w.el.data();
  const ContactParams* PT = w.pair_table.data();
  const std::uint32_t* CL = w.cclass.data();
  const __m256i driven_a = _mm256_set1_epi64x(World::kClassDrivenA), driven_b = _mm256_set1_epi64x(World::kClassDrivenB);
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0), half = _mm256_set1_pd(0.5);
  const __m256d two = _mm256_set1_pd(2.0), sign = _mm256_set1_pd(-0.0);
  const __m256d dt = _mm256_set1_pd(dt_hist), ratio = _mm256_set1_pd(w.params.max_overlap_ratio);
  int bad = 0;
  std::int64_t k = k0;
  for (; k + 4 <= k1; k += 4) {
    Contact* c = C + k;
    ContactForce* f = F + k;
    const std::int32_t sa[4] = {c[0].a, c[1].a, c[2].a, c[3].a};
    const std::int32_t sb[4] = {c[0].b, c[1].b, c[2].b, c[3].b};
    const Lanes A = load_elements(E, sa), B = load_elements(E, sb);
    // The pair classes of the four (World::cclass): the material pair and the driven sides, one 16-byte load.
    const std::uint32_t* cl = CL + k;
    const __m256i cl64 = _mm256_cvtepu32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(cl)));
    const __m256d da = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(cl64, driven_a), driven_a));
    const __m256d db = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(cl64, driven_b), driven_b));
    const std::uint32_t p0 = cl[0] & World::kClassPair;
    const bool same = (cl[1] & World::kClassPair) == p0 && (cl[2] & World::kClassPair) == p0 &&
                      (cl[3] & World::kClassPair) == p0;
    const ContactParams* P[4];
    for (int i = 0; i < 4; ++i) P[i] = PT + (cl[i] & World::kClassPair);
    const __m256d kn = PILEBED_PARAM(kn), ks = PILEBED_PARAM(ks), cn = PILEBED_PARAM(cn);
    const __m256d cs = PILEBED_PARAM(cs), mu = PILEBED_PARAM(mu);
    // History and books (fs, d_visc, d_fric, w_bnd are contiguous in a Contact), and the last force.
    __m256d FS = _mm256_loadu_pd(&c[0].fs), DV = _mm256_loadu_pd(&c[1].fs);
    __m256d DF = _mm256_loadu_pd(&c[2].fs), WB = _mm256_loadu_pd(&c[3].fs);
    transpose4(FS, DV, DF, WB);
    __m256d FX0 = _mm256_loadu_pd(&f[0].fx), FY0 = _mm256_loadu_pd(&f[1].fx);
    __m256d TA0 = _mm256_loadu_pd(&f[2].fx), TB0 = _mm256_loadu_pd(&f[3].fx);
    transpose4(FX0, FY0, TA0, TB0);

    // Geometry, as pair_forces_scalar: touching unless d2 >= rs² (a NaN counts as touching there too).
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
    const __m256d wra = _mm256_mul_pd(A.w, arm_a), wrb = _mm256_mul_pd(B.w, arm_b);
    const __m256d vax = _mm256_sub_pd(A.vx, _mm256_mul_pd(wra, ny)), vay = _mm256_add_pd(A.vy, _mm256_mul_pd(wra, nx));
    const __m256d vbx = _mm256_add_pd(B.vx, _mm256_mul_pd(wrb, ny)), vby = _mm256_sub_pd(B.vy, _mm256_mul_pd(wrb, nx));
    const __m256d vrx = _mm256_sub_pd(vbx, vax), vry = _mm256_sub_pd(vby, vay);

    // apply_contact_law, term for term.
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
    const __m256d fx = _mm256_sub_pd(_mm256_mul_pd(nfn, nx), _mm256_mul_pd(ft, ny));
    const __m256d fy = _mm256_add_pd(_mm256_mul_pd(nfn, ny), _mm256_mul_pd(ft, nx));
    const __m256d pnv = _mm256_mul_pd(_mm256_sub_pd(fn, fel), ddot);
    const __m256d visc_slide = _mm256_add_pd(DV, _mm256_mul_pd(pnv, dt));
    const __m256d visc_stick =
        _mm256_add_pd(DV, _mm256_mul_pd(_mm256_add_pd(pnv, _mm256_mul_pd(_mm256_mul_pd(cs, vt), vt)), dt));
    const __m256d two_ks = _mm256_mul_pd(two, ks);
    const __m256d fric_slide = _mm256_add_pd(
        DF, _mm256_sub_pd(_mm256_mul_pd(_mm256_mul_pd(ft, vt), dt),
                          _mm256_div_pd(_mm256_sub_pd(_mm256_mul_pd(s, s), _mm256_mul_pd(FS, FS)), two_ks)));
    const __m256d ta = _mm256_mul_pd(arm_a, ft), tb = _mm256_mul_pd(arm_b, ft);
    const __m256d pw = _mm256_sub_pd(_mm256_and_pd(db, _mm256_add_pd(_mm256_mul_pd(fx, vbx), _mm256_mul_pd(fy, vby))),
                                     _mm256_and_pd(da, _mm256_add_pd(_mm256_mul_pd(fx, vax), _mm256_mul_pd(fy, vay))));
    const __m256d wb_touch = _mm256_add_pd(WB, _mm256_mul_pd(pw, dt));
    const __m256d over = _mm256_cmp_pd(delta, _mm256_mul_pd(ratio, _mm256_min_pd(B.r, A.r)), _CMP_GT_OQ);
    bad |= _mm256_movemask_pd(_mm256_and_pd(touch, over)) != 0;

    // release_contact(), where apart: a spring that held force is released, the force cleared.
    const __m256d fs_set = _mm256_cmp_pd(FS, zero, _CMP_NEQ_UQ);
    const __m256d release = _mm256_or_pd(
        fs_set, _mm256_or_pd(_mm256_cmp_pd(FX0, zero, _CMP_NEQ_UQ), _mm256_cmp_pd(FY0, zero, _CMP_NEQ_UQ)));
    const __m256d fric_release = _mm256_blendv_pd(DF, _mm256_add_pd(DF, _mm256_div_pd(_mm256_mul_pd(FS, FS), two_ks)), fs_set);

    __m256d fs_new = _mm256_blendv_pd(_mm256_andnot_pd(release, FS), s, touch);
    __m256d dv_new = _mm256_blendv_pd(DV, _mm256_blendv_pd(visc_stick, visc_slide, sliding), touch);
    __m256d df_new = _mm256_blendv_pd(_mm256_blendv_pd(DF, fric_release, release),
                                      _mm256_blendv_pd(DF, fric_slide, sliding), touch);
    __m256d wb_new = _mm256_blendv_pd(WB, wb_touch, _mm256_and_pd(touch, _mm256_or_pd(da, db)));
    transpose4(fs_new, dv_new, df_new, wb_new);
    _mm256_storeu_pd(&c[0].fs, fs_new);
    _mm256_storeu_pd(&c[1].fs, dv_new);
    _mm256_storeu_pd(&c[2].fs, df_new);
    _mm256_storeu_pd(&c[3].fs, wb_new);
    __m256d fx_new = _mm256_blendv_pd(_mm256_andnot_pd(release, FX0), fx, touch);
    __m256d fy_new = _mm256_blendv_pd(_mm256_andnot_pd(release, FY0), fy, touch);
    __m256d ta_new = _mm256_blendv_pd(_mm256_andnot_pd(release, TA0), ta, touch);
    __m256d tb_new = _mm256_blendv_pd(_mm256_andnot_pd(release, TB0), tb, touch);
    transpose4(fx_new, fy_new, ta_new, tb_new);
    _mm256_storeu_pd(&f[0].fx, fx_new);
    _mm256_storeu_pd(&f[1].fx, fy_new);
    _mm256_storeu_pd(&f[2].fx, ta_new);
    _mm256_storeu_pd(&f[3].fx, tb_new);
  }
  if (k < k1) bad |= pair_forces_scalar(w, dt_hist, k, k1, nullptr);  // the forces alone: scatter_avx2 adds them
  return bad;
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

// Contacts [k0, k1) into their elements' sums, in list order: side a adds (fx, fy, ta), side b (−fx, −fy, tb)
// as one four-lane add each (the fourth lane means nothing). A pass of its own after the forces of a short
// stretch (still in cache): in the force kernel the eight adds of a group of four came at the end of a long
// dependency chain and cost more than the old gather. A pair apart adds its zero force, as the scalar kernel
// skips it: the same sums (see there).
PILEBED_AVX2 void scatter_avx2(World& w, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  ElemForce* S = w.esum.data();
  const Contact* C = w.contacts.data();
  const ContactForce* F = w.cforce.data();
  const std::uint8_t* spill = w.scatter.spill.data();
  const __m256d flip_xy = _mm256_set_pd(0.0, 0.0, -0.0, -0.0);
  for (std::int64_t k = k0; k < k1; ++k) {
    const __m256d f = _mm256_loadu_pd(&F[k].fx);
    const __m256d fb = _mm256_xor_pd(_mm256_permute_pd(f, 0b0110), flip_xy);  // −fx, −fy, tb, ta
    add_or_aside(S, C[k].a, f, spill[k] & 1, aside);
    add_or_aside(S, C[k].b, fb, spill[k] & 2, aside);
  }
}

#undef PILEBED_PARAM

}  // namespace

int pair_forces_avx2(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside) {
  if (!vector_kernel_available()) return pair_forces_scalar(w, dt_hist, k0, k1, aside);
  constexpr std::int64_t kStretch = 256;  // a multiple of four: only the last stretch has a scalar tail
  int bad = 0;
  for (std::int64_t k = k0; k < k1; k += kStretch) {
    const std::int64_t ke = std::min(k1, k + kStretch);
    bad |= pair_forces_avx2_body(w, dt_hist, k, ke);
    scatter_avx2(w, k, ke, aside);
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
