// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/fast_exp.hpp"

#if defined(__FAST_MATH__)
#error "fast_exp.cpp relies on IEEE rounding (the 2^52 trick); build it without -ffast-math"
#endif

namespace diffeoflow {

// The AVX2 and AVX-512 clones widen the vectors on CPUs that have them;
// without FMA (the default build) all clones round identically. The scalar
// entry point has the same clones, so that it matches the array version
// bit for bit in the DIFFEOFLOW_FMA build too. No __restrict: y == x is
// allowed; ivdep tells GCC that the elementwise loop has no loop-carried
// dependence, so it vectorises without a runtime overlap check.
DIFFEOFLOW_SIMD_CLONES
void FastExp(const double* x, double* y, int n) {
#pragma GCC ivdep
  for (int i = 0; i < n; ++i) y[i] = fast_exp_detail::ExpKernel(x[i]);
}

DIFFEOFLOW_SIMD_CLONES
double FastExp(double x) { return fast_exp_detail::ExpKernel(x); }

}  // namespace diffeoflow
