// First: whether multiply-adds may fuse (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/block_gemm.hpp"

#include <cstring>
#include <stdexcept>

namespace diffeoflow {
namespace {

// The kernels below are always inlined into functions of one instruction
// set each, so no vector crosses a call boundary: GCC's note that a 64-byte
// vector argument would change the ABI without AVX-512 does not apply.
#pragma GCC diagnostic ignored "-Wpsabi"

// Eight doubles along i: one AVX-512 register, two AVX2 or four SSE2 ones.
// The lanes never mix, so every instruction set rounds the same.
typedef double Lanes __attribute__((vector_size(64)));
static_assert(sizeof(Lanes) == kBlockGemmRows * sizeof(double));

inline __attribute__((always_inline)) Lanes Load(const double* p) {
  Lanes x;
  std::memcpy(&x, p, sizeof x);
  return x;
}

inline __attribute__((always_inline)) void Store(double* p, const Lanes& x) {
  std::memcpy(p, &x, sizeof x);
}

// One (8 MV) x NR tile of C over the whole k: the MV NR accumulators stay
// in registers, and each kk loads MV vectors of A and NR scalars of B.
template <int MV, int NR>
inline __attribute__((always_inline)) void Tile(int k, const double* a, int lda, const double* b,
                                                int b_row, int b_col, double* c, int ldc,
                                                bool accumulate) {
  Lanes acc[MV][NR];
  for (int j = 0; j < NR; ++j) {
    for (int v = 0; v < MV; ++v) {
      double* cv = c + static_cast<long>(j) * ldc + kBlockGemmRows * v;
      acc[v][j] = accumulate ? Load(cv) : Lanes{};
    }
  }
  for (int kk = 0; kk < k; ++kk) {
    Lanes column[MV];
    for (int v = 0; v < MV; ++v) column[v] = Load(a + static_cast<long>(kk) * lda + kBlockGemmRows * v);
    const double* row = b + static_cast<long>(kk) * b_row;
    for (int j = 0; j < NR; ++j) {
      const double scalar = row[static_cast<long>(j) * b_col];
      for (int v = 0; v < MV; ++v) acc[v][j] += column[v] * scalar;
    }
  }
  for (int j = 0; j < NR; ++j) {
    for (int v = 0; v < MV; ++v) {
      Store(c + static_cast<long>(j) * ldc + kBlockGemmRows * v, acc[v][j]);
    }
  }
}

// The rows of one column panel: MV vectors at a time, then one by one.
template <int MV, int NR>
inline __attribute__((always_inline)) void Panel(int m, int k, const double* a, int lda,
                                                 const double* b, int b_row, int b_col, double* c,
                                                 int ldc, bool accumulate) {
  int i = 0;
  for (; i + MV * kBlockGemmRows <= m; i += MV * kBlockGemmRows) {
    Tile<MV, NR>(k, a + i, lda, b, b_row, b_col, c + i, ldc, accumulate);
  }
  for (; i < m; i += kBlockGemmRows) Tile<1, NR>(k, a + i, lda, b, b_row, b_col, c + i, ldc, accumulate);
}

// NR columns per tile (MV row vectors), chosen per instruction set so that
// the accumulators fill a third to a half of the register file, leaving
// room for A's vectors; the columns left
// over run one at a time with MV_TAIL row vectors, so that a thin C (a
// layer of width d) still has independent accumulators. The tiling never
// changes an element's summation order.
template <int MV, int NR, int MV_TAIL>
inline __attribute__((always_inline)) void Gemm(int m, int n, int k, const double* a, int lda,
                                                const double* b, int b_row, int b_col, double* c,
                                                int ldc, bool accumulate) {
  int j = 0;
  for (; j + NR <= n; j += NR) {
    Panel<MV, NR>(m, k, a, lda, b + static_cast<long>(j) * b_col, b_row, b_col,
                  c + static_cast<long>(j) * ldc, ldc, accumulate);
  }
  for (; j < n; ++j) {
    Panel<MV_TAIL, 1>(m, k, a, lda, b + static_cast<long>(j) * b_col, b_row, b_col,
                      c + static_cast<long>(j) * ldc, ldc, accumulate);
  }
}

#if defined(DIFFEOFLOW_FMA)
#define DIFFEOFLOW_GEMM_AVX512 __attribute__((target("arch=x86-64-v4")))
#define DIFFEOFLOW_GEMM_AVX2 __attribute__((target("arch=x86-64-v3")))
#else
#define DIFFEOFLOW_GEMM_AVX512 __attribute__((target("avx512f")))
#define DIFFEOFLOW_GEMM_AVX2 __attribute__((target("avx2")))
#endif

DIFFEOFLOW_GEMM_AVX512 void GemmAvx512(int m, int n, int k, const double* a, int lda,
                                       const double* b, int b_row, int b_col, double* c, int ldc,
                                       bool accumulate) {
  Gemm<2, 6, 4>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

DIFFEOFLOW_GEMM_AVX2 void GemmAvx2(int m, int n, int k, const double* a, int lda,
                                   const double* b, int b_row, int b_col, double* c, int ldc,
                                   bool accumulate) {
  Gemm<1, 4, 4>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

void GemmBaseline(int m, int n, int k, const double* a, int lda, const double* b, int b_row,
                  int b_col, double* c, int ldc, bool accumulate) {
  Gemm<1, 2, 2>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

using GemmKernel = void (*)(int, int, int, const double*, int, const double*, int, int, double*,
                            int, bool);

GemmKernel Kernel(BlockGemmIsa isa) {
  switch (isa) {
    case BlockGemmIsa::kAvx512: return GemmAvx512;
    case BlockGemmIsa::kAvx2: return GemmAvx2;
    case BlockGemmIsa::kBaseline: break;
  }
  return GemmBaseline;
}

}  // namespace

bool BlockGemmIsaSupported(BlockGemmIsa isa) {
  __builtin_cpu_init();
  switch (isa) {
#if defined(DIFFEOFLOW_FMA)
    case BlockGemmIsa::kAvx512: return __builtin_cpu_supports("x86-64-v4");
    case BlockGemmIsa::kAvx2: return __builtin_cpu_supports("x86-64-v3");
#else
    case BlockGemmIsa::kAvx512: return __builtin_cpu_supports("avx512f");
    case BlockGemmIsa::kAvx2: return __builtin_cpu_supports("avx2");
#endif
    case BlockGemmIsa::kBaseline: break;
  }
  return true;
}

void BlockGemmWith(BlockGemmIsa isa, int m, int n, int k, const double* a, int lda,
                   const double* b, int b_row, int b_col, double* c, int ldc, bool accumulate) {
  if (!BlockGemmIsaSupported(isa)) {
    throw std::invalid_argument("BlockGemmWith: this CPU lacks the requested instruction set");
  }
  Kernel(isa)(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

void BlockGemm(int m, int n, int k, const double* a, int lda, const double* b, int b_row,
               int b_col, double* c, int ldc, bool accumulate) {
  static const GemmKernel kernel = [] {
    for (BlockGemmIsa isa : {BlockGemmIsa::kAvx512, BlockGemmIsa::kAvx2}) {
      if (BlockGemmIsaSupported(isa)) return Kernel(isa);
    }
    return Kernel(BlockGemmIsa::kBaseline);
  }();
  kernel(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

}  // namespace diffeoflow
