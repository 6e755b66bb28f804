// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/fast_sincos.hpp"

#include <cmath>

#if defined(__FAST_MATH__)
#error "fast_sincos.cpp relies on IEEE rounding (the 2^52 trick); build it without -ffast-math"
#endif

namespace diffeoflow {

// The AVX2 and AVX-512 clones widen the vectors on CPUs that have them;
// without FMA (the default build) all clones round identically. The scalar
// entry point has the same clones, so that it matches the array version
// bit for bit in the DIFFEOFLOW_FMA build too.
DIFFEOFLOW_SIMD_CLONES
void FastSinCos(const double* __restrict u, double* __restrict sin_u,
                double* __restrict cos_u, int n) {
  for (int i = 0; i < n; ++i) fast_sincos_detail::SinCosKernel(u[i], sin_u[i], cos_u[i]);
}

DIFFEOFLOW_SIMD_CLONES
void FastSinCos(double u, double* sin_u, double* cos_u) {
  fast_sincos_detail::SinCosKernel(u, *sin_u, *cos_u);
}

}  // namespace diffeoflow
