#include "problems/fields/block_gemm.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "tests/support/random_values.hpp"

namespace diffeoflow {
namespace {

// The reference: the documented summation order, one rounding per product
// and per sum. Without DIFFEOFLOW_FMA the kernel must match it bit for bit
// whichever instruction set it picked; with FMA only to rounding.
void Reference(int m, int n, int k, const std::vector<double>& a, int lda,
               const std::vector<double>& b, int b_row, int b_col, std::vector<double>& c,
               int ldc, bool accumulate) {
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < m; ++i) {
      volatile double sum = accumulate ? c[i + ldc * j] : 0.0;
      for (int kk = 0; kk < k; ++kk) {
        volatile double product = a[i + lda * kk] * b[kk * b_row + j * b_col];
        sum = sum + product;
      }
      c[i + ldc * j] = sum;
    }
  }
}

using testing::RandomValues;

struct GemmCase {
  int m, n, k;
  bool transposed_b, accumulate;
};

class BlockGemmTest : public ::testing::TestWithParam<GemmCase> {};

TEST_P(BlockGemmTest, FollowsTheDocumentedSummationOrder) {
  const GemmCase g = GetParam();
  const int lda = g.m + 8, ldc = g.m + 16;  // leading dimensions beyond m
  const int ldb = (g.transposed_b ? g.n : g.k) + 3;
  const std::vector<double> a = RandomValues(static_cast<size_t>(lda) * g.k, 1);
  const std::vector<double> b = RandomValues(static_cast<size_t>(ldb) * (g.transposed_b ? g.k : g.n), 2);
  const int b_row = g.transposed_b ? ldb : 1, b_col = g.transposed_b ? 1 : ldb;
  std::vector<double> c = RandomValues(static_cast<size_t>(ldc) * g.n, 3);
  std::vector<double> expected = c;
  const std::vector<double> c0 = c;
  Reference(g.m, g.n, g.k, a, lda, b, b_row, b_col, expected, ldc, g.accumulate);
  BlockGemm(g.m, g.n, g.k, a.data(), lda, b.data(), b_row, b_col, c.data(), ldc, g.accumulate);
  for (size_t i = 0; i < c.size(); ++i) {
#if defined(DIFFEOFLOW_FMA)
    ASSERT_NEAR(c[i], expected[i], 1e-13 * g.k) << "entry " << i;
#else
    ASSERT_EQ(c[i], expected[i]) << "entry " << i;
#endif
  }
  // Every kernel this CPU can run gives the same bits as the one picked
  // (with FMA: the kernels of one instruction set may contract differently).
  for (const BlockGemmIsa isa : {BlockGemmIsa::kBaseline, BlockGemmIsa::kAvx2,
                                 BlockGemmIsa::kAvx512}) {
    if (!BlockGemmIsaSupported(isa)) continue;
    std::vector<double> c_isa = c0;
    BlockGemmWith(isa, g.m, g.n, g.k, a.data(), lda, b.data(), b_row, b_col, c_isa.data(), ldc,
                  g.accumulate);
    for (size_t i = 0; i < c.size(); ++i) {
#if defined(DIFFEOFLOW_FMA)
      ASSERT_NEAR(c_isa[i], expected[i], 1e-13 * g.k) << "isa " << static_cast<int>(isa);
#else
      ASSERT_EQ(c_isa[i], expected[i]) << "isa " << static_cast<int>(isa) << " entry " << i;
#endif
    }
  }
}

// Column counts that are and are not multiples of every tile width (1, 2, 4,
// 8), k from 1 up, and both B layouts.
INSTANTIATE_TEST_SUITE_P(Shapes, BlockGemmTest,
                         ::testing::Values(GemmCase{8, 1, 1, false, false},
                                           GemmCase{56, 192, 50, false, false},
                                           GemmCase{56, 50, 192, true, false},
                                           GemmCase{16, 13, 7, false, true},
                                           GemmCase{24, 9, 33, true, true},
                                           GemmCase{8, 64, 2, false, true}));

TEST(BlockGemm, PadsRowsToTheKernelHeight) {
  EXPECT_EQ(PadRows(1), kBlockGemmRows);
  EXPECT_EQ(PadRows(kBlockGemmRows), kBlockGemmRows);
  EXPECT_EQ(PadRows(50), 56);
}

}  // namespace
}  // namespace diffeoflow
