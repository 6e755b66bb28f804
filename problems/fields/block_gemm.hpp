#pragma once
// C = [C +] A B for the MLP's batched kernels (MlpField's BatchedTapeField),
// with a fixed summation order:
//   C(i, j) = ((C0(i, j) + A(i, 0) B(0, j)) + A(i, 1) B(1, j)) + ...
// (C0 = C when accumulating, 0 otherwise), products and sums rounded one by
// one (no FMA in the default build). Vector lanes run along i, so the AVX2
// and AVX-512 kernels picked at load time give the same bits as the SSE2
// one: results do not depend on the CPU (nor, with DIFFEOFLOW_FMA, between
// CPUs with the same instruction set; see integrators/base/simd_clones.hpp).
//
// Layout: A is m x k column-major with leading dimension lda; B is read as
// B(kk, j) = b[kk * b_row + j * b_col], so that B = X (b_row = 1, b_col =
// ldx) and B = X^T (b_row = ldx, b_col = 1) need no copy; C is column-major
// with leading dimension ldc. m must be a multiple of kBlockGemmRows: callers
// pad their row dimension with zero rows, which the kernel then computes
// like the others (zero rows of A give zero rows of C).
namespace diffeoflow {

inline constexpr int kBlockGemmRows = 8;

// Rounds n up to a multiple of kBlockGemmRows.
constexpr int PadRows(int n) { return (n + kBlockGemmRows - 1) / kBlockGemmRows * kBlockGemmRows; }

void BlockGemm(int m, int n, int k, const double* a, int lda, const double* b, int b_row,
               int b_col, double* c, int ldc, bool accumulate);

// The kernels BlockGemm picks from, so that a test can run each one the CPU
// has and compare their bits.
enum class BlockGemmIsa { kBaseline, kAvx2, kAvx512 };
bool BlockGemmIsaSupported(BlockGemmIsa isa);
// Throws std::invalid_argument when !BlockGemmIsaSupported(isa).
void BlockGemmWith(BlockGemmIsa isa, int m, int n, int k, const double* a, int lda,
                   const double* b, int b_row, int b_col, double* c, int ldc, bool accumulate);

}  // namespace diffeoflow
