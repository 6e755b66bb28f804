// First: whether multiply-adds may fuse (integrators/simd_clones.hpp).
#include "integrators/simd_clones.hpp"

#include "problems/block_gemm.hpp"

#include <cstring>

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

// One 8 x NR tile of C over the whole k: the NR accumulators stay in
// registers, A's column is loaded once per kk for all NR columns.
template <int NR>
inline __attribute__((always_inline)) void Tile(int k, const double* a, int lda, const double* b,
                                                int b_row, int b_col, double* c, int ldc,
                                                bool accumulate) {
  Lanes acc[NR];
  for (int j = 0; j < NR; ++j) {
    if (accumulate) {
      acc[j] = Load(c + static_cast<long>(j) * ldc);
    } else {
      acc[j] = Lanes{};
    }
  }
  for (int kk = 0; kk < k; ++kk) {
    const Lanes column = Load(a + static_cast<long>(kk) * lda);
    const double* row = b + static_cast<long>(kk) * b_row;
    for (int j = 0; j < NR; ++j) acc[j] += column * row[static_cast<long>(j) * b_col];
  }
  for (int j = 0; j < NR; ++j) Store(c + static_cast<long>(j) * ldc, acc[j]);
}

// NR columns per tile, chosen per instruction set so that the accumulators
// fill about half of the register file: the tile order does not change any
// element's summation order.
template <int NR>
inline __attribute__((always_inline)) void Gemm(int m, int n, int k, const double* a, int lda,
                                                const double* b, int b_row, int b_col, double* c,
                                                int ldc, bool accumulate) {
  int j = 0;
  for (; j + NR <= n; j += NR) {
    for (int i = 0; i < m; i += kBlockGemmRows) {
      Tile<NR>(k, a + i, lda, b + static_cast<long>(j) * b_col, b_row, b_col,
               c + i + static_cast<long>(j) * ldc, ldc, accumulate);
    }
  }
  for (; j < n; ++j) {
    for (int i = 0; i < m; i += kBlockGemmRows) {
      Tile<1>(k, a + i, lda, b + static_cast<long>(j) * b_col, b_row, b_col,
              c + i + static_cast<long>(j) * ldc, ldc, accumulate);
    }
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
  Gemm<8>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

DIFFEOFLOW_GEMM_AVX2 void GemmAvx2(int m, int n, int k, const double* a, int lda,
                                   const double* b, int b_row, int b_col, double* c, int ldc,
                                   bool accumulate) {
  Gemm<4>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

void GemmBaseline(int m, int n, int k, const double* a, int lda, const double* b, int b_row,
                  int b_col, double* c, int ldc, bool accumulate) {
  Gemm<2>(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

using GemmKernel = void (*)(int, int, int, const double*, int, const double*, int, int, double*,
                            int, bool);

GemmKernel PickKernel() {
  __builtin_cpu_init();
#if defined(DIFFEOFLOW_FMA)
  if (__builtin_cpu_supports("x86-64-v4")) return GemmAvx512;
  if (__builtin_cpu_supports("x86-64-v3")) return GemmAvx2;
#else
  if (__builtin_cpu_supports("avx512f")) return GemmAvx512;
  if (__builtin_cpu_supports("avx2")) return GemmAvx2;
#endif
  return GemmBaseline;
}

}  // namespace

void BlockGemm(int m, int n, int k, const double* a, int lda, const double* b, int b_row,
               int b_col, double* c, int ldc, bool accumulate) {
  static const GemmKernel kernel = PickKernel();
  kernel(m, n, k, a, lda, b, b_row, b_col, c, ldc, accumulate);
}

}  // namespace diffeoflow
