#pragma once
// Private to the engine's vector kernels (pair_forces.cpp, body_pass.cpp): the AVX2 target attribute and
// the helpers they share. The build has no -march flag: each kernel is compiled for AVX2 by this attribute
// and chosen at run time (vector_kernel_available(), pair_forces.hpp).
#if defined(__x86_64__)
#include <immintrin.h>
#define PILEBED_HAVE_AVX2 1
#define PILEBED_AVX2 __attribute__((target("avx2")))

namespace pilebed::avx2 {

// Rows (one record of four doubles per lane) to columns (one field across the four lanes), and back: the
// transpose is its own inverse.
PILEBED_AVX2 inline void transpose4(__m256d& r0, __m256d& r1, __m256d& r2, __m256d& r3) {
  const __m256d t0 = _mm256_unpacklo_pd(r0, r1), t1 = _mm256_unpackhi_pd(r0, r1);
  const __m256d t2 = _mm256_unpacklo_pd(r2, r3), t3 = _mm256_unpackhi_pd(r2, r3);
  r0 = _mm256_permute2f128_pd(t0, t2, 0x20);
  r1 = _mm256_permute2f128_pd(t1, t3, 0x20);
  r2 = _mm256_permute2f128_pd(t0, t2, 0x31);
  r3 = _mm256_permute2f128_pd(t1, t3, 0x31);
}

}  // namespace pilebed::avx2
#endif
