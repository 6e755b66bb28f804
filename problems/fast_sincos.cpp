// Contraction into FMA would change the rounding between the clones (the
// avx512f target enables FMA): keep every multiply and add separate.
#pragma GCC optimize("fp-contract=off")

#include "problems/fast_sincos.hpp"

#include <cmath>

#if defined(__FAST_MATH__)
#error "fast_sincos.cpp relies on IEEE rounding (the 2^52 trick); build it without -ffast-math"
#endif

namespace diffeoflow {

// The AVX2 and AVX-512 clones widen the vectors on CPUs that have them;
// with fp-contract off (above) no FMA is formed, so all clones round
// identically.
__attribute__((target_clones("avx512f", "avx2", "default")))
void FastSinCos(const double* __restrict u, double* __restrict sin_u,
                double* __restrict cos_u, int n) {
  for (int i = 0; i < n; ++i) fast_sincos_detail::SinCosKernel(u[i], sin_u[i], cos_u[i]);
}

void FastSinCos(double u, double* sin_u, double* cos_u) {
  fast_sincos_detail::SinCosKernel(u, *sin_u, *cos_u);
}

}  // namespace diffeoflow
