#pragma once
// The SIMD clones of the elementwise kernels (fast sincos, the RFF V + DV
// pass, feature contractions, the CVODES vector operations), and whether
// they may fuse multiply-adds.
//
// Default: clones for AVX-512 and AVX2 picked at load time, with FMA
// contraction off in the including file, so that every clone rounds
// identically: a result is the same bits on every x86-64 CPU.
// CMake option DIFFEOFLOW_FMA=ON: clones for x86-64-v4 and x86-64-v3 (AVX2
// + FMA) with contraction on. Faster (an f(x) query of RFF m = 900, RK4
// K = 4: results/benchmarks/targets.md, "f(x) with fused multiply-adds"),
// but results then differ in the last bits between CPUs with and without
// FMA, and between this build and the default one.
//
// Include this header FIRST in the .cpp file: the pragma applies to the
// functions defined after it, including the inline ones of later headers
// that the kernels inline.
#if defined(DIFFEOFLOW_FMA)
#define DIFFEOFLOW_SIMD_CLONES \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#pragma GCC optimize("fp-contract=off")
#define DIFFEOFLOW_SIMD_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif
