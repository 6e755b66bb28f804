// FastExp against glibc's std::exp (correctly rounded in practice, < 1 ulp)
// on random arguments over the whole range, exact special values, and the
// scalar/array agreement.
#include "problems/fields/fast_exp.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

namespace diffeoflow {
namespace {

constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMinNormal = std::numeric_limits<double>::min();

struct ErrorStats {
  double max_relative = 0.0;     // max |fast - std| / std over normal results
  std::int64_t max_ulp = 0;      // max distance in representable doubles (any result)
  double worst_argument = 0.0;   // where max_relative was reached
};

// Distance in units in the last place, counted as the difference of the
// bit patterns: valid for two non-negative finite doubles, subnormals
// included (their ulp is 2^-1074).
std::int64_t UlpDistance(double a, double b) {
  return std::llabs(static_cast<std::int64_t>(std::bit_cast<std::uint64_t>(a)) -
                    static_cast<std::int64_t>(std::bit_cast<std::uint64_t>(b)));
}

ErrorStats Compare(double lo, double hi, int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> dist(lo, hi);
  std::vector<double> x(n), y(n);
  for (double& v : x) v = dist(rng);
  FastExp(x.data(), y.data(), n);
  ErrorStats stats;
  for (int i = 0; i < n; ++i) {
    const double expected = std::exp(x[i]);
    stats.max_ulp = std::max(stats.max_ulp, UlpDistance(y[i], expected));
    if (expected >= kMinNormal && std::isfinite(expected)) {
      const double relative = std::abs(y[i] - expected) / expected;
      if (relative > stats.max_relative) {
        stats.max_relative = relative;
        stats.worst_argument = x[i];
      }
    }
  }
  std::printf("  x in [%g, %g], %d arguments: max relative error %.3g (%.2f eps) at x = %.17g, "
              "max %lld ulp\n",
              lo, hi, n, stats.max_relative, stats.max_relative / kEps, stats.worst_argument,
              static_cast<long long>(stats.max_ulp));
  return stats;
}

// Tolerance: 2 eps = 4.44e-16 relative and 2 ulp. Cephes' rational form
// gives ~1 ulp (the final 1 + 2 r P / (Q - r P) rounds once, its second
// term carries ~1 ulp of |2 r P / (Q - r P)| <= 0.42), and std::exp adds up
// to 0.5 ulp: measured 3.14e-16 (1.41 eps), 2 ulp. A Pade form one degree
// lower (~1e-13), a missing C2 term of the Cody-Waite split (relative error
// 1.4e-6 |n|) or a wrong 2^n scale is off by orders of magnitude and fails
// at once; so does dropping the leading P and Q coefficients (6.4e-7,
// checked).
constexpr double kMaxRelative = 2.0 * kEps;
constexpr std::int64_t kMaxUlp = 2;

TEST(FastExp, RelativeErrorWithinTwoUlpOverTheNormalRange) {
  struct Range {
    double lo, hi;
  };
  // [-745.2, -708.4]: subnormal results (only the ulp distance applies,
  // relative error is meaningless there); [709, 709.78]: n = 1024, where
  // 2^n alone is not a double.
  const Range ranges[] = {{-1.0, 1.0},   {-50.0, 0.0},     {-700.0, 0.0},       {0.0, 709.78},
                          {709.0, 709.78}, {-708.39, -700.0}, {-745.2, -708.39}};
  unsigned seed = 21;
  for (const Range& range : ranges) {
    const ErrorStats stats = Compare(range.lo, range.hi, 1000000, seed++);
    EXPECT_LE(stats.max_relative, kMaxRelative) << "[" << range.lo << ", " << range.hi << "]";
    EXPECT_LE(stats.max_ulp, kMaxUlp) << "[" << range.lo << ", " << range.hi << "]";
  }
}

// Where the rounding of n = round(x log2 e) switches (x = (k + 1/2) ln 2,
// |r| at its largest), and at the integers.
TEST(FastExp, ReductionBoundaries) {
  std::vector<double> x;
  for (int k = -1074; k <= 1023; ++k) {
    const double centre = (k + 0.5) * M_LN2;
    x.push_back(centre);
    x.push_back(std::nextafter(centre, kInf));
    x.push_back(std::nextafter(centre, -kInf));
  }
  for (int k = -745; k <= 709; ++k) x.push_back(k);
  std::vector<double> y(x.size());
  FastExp(x.data(), y.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    const double expected = std::exp(x[i]);
    if (std::isinf(expected)) {
      EXPECT_EQ(y[i], kInf) << x[i];
      continue;
    }
    EXPECT_LE(UlpDistance(y[i], expected), kMaxUlp) << "x = " << x[i];
    if (expected >= kMinNormal) {
      EXPECT_LE(std::abs(y[i] - expected), kMaxRelative * expected) << "x = " << x[i];
    }
  }
}

TEST(FastExp, SpecialValues) {
  EXPECT_EQ(std::bit_cast<std::uint64_t>(FastExp(0.0)), std::bit_cast<std::uint64_t>(1.0));
  EXPECT_EQ(FastExp(-0.0), 1.0);
  EXPECT_EQ(FastExp(M_LN2), 2.0);
  // Underflow: exactly +0 (not -0, not a subnormal, not garbage), as for the
  // IGK kernels of far-away centres, exp(-l |s - c|^2) with l |s - c|^2 >> 745.
  for (double x : {-745.2, -746.0, -746.5, -800.0, -1e4, -1.2345e6, -1e300,
                   -std::numeric_limits<double>::max(), -kInf}) {
    EXPECT_EQ(std::bit_cast<std::uint64_t>(FastExp(x)), std::uint64_t{0}) << x;
  }
  // The smallest subnormal (2^-1074 = exp(-744.44)) is reached, not flushed.
  EXPECT_EQ(FastExp(-745.0), std::numeric_limits<double>::denorm_min());
  EXPECT_EQ(FastExp(-744.5), std::numeric_limits<double>::denorm_min());
  // Overflow: exp(709.78) is the last finite value.
  EXPECT_TRUE(std::isfinite(FastExp(709.78)));
  for (double x : {709.79, 710.0, 710.5, 800.0, 1e300, std::numeric_limits<double>::max(), kInf}) {
    EXPECT_EQ(FastExp(x), kInf) << x;
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(std::isnan(FastExp(nan)));
  EXPECT_TRUE(std::isnan(FastExp(-nan)));
  EXPECT_TRUE(std::isnan(FastExp(std::numeric_limits<double>::signaling_NaN())));
  // Tiny arguments: exp(x) rounds to 1 (|x| < eps/2 gives 1 exactly).
  for (double x : {1e-300, -1e-300, 5e-324, 1e-17, -1e-17}) EXPECT_EQ(FastExp(x), 1.0) << x;
}

// The array version on special values too (the same selects, vectorised),
// and in place (y == x), which IgkField relies on.
TEST(FastExp, ArraySpecialValuesAndInPlace) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> x = {0.0, -1e4, -kInf, kInf, nan, 710.0, -745.0, 1.0, -746.0, -nan, 3.0};
  std::vector<double> y(x.size());
  FastExp(x.data(), y.data(), static_cast<int>(x.size()));
  FastExp(x.data(), x.data(), static_cast<int>(x.size()));
  const std::vector<double> expected = {1.0, 0.0, 0.0, kInf, nan, kInf,
                                        std::numeric_limits<double>::denorm_min(),
                                        FastExp(1.0), 0.0, nan, FastExp(3.0)};
  for (size_t i = 0; i < x.size(); ++i) {
    if (std::isnan(expected[i])) {
      EXPECT_TRUE(std::isnan(y[i]) && std::isnan(x[i])) << i;
    } else {
      EXPECT_EQ(std::bit_cast<std::uint64_t>(y[i]), std::bit_cast<std::uint64_t>(expected[i])) << i;
      EXPECT_EQ(std::bit_cast<std::uint64_t>(x[i]), std::bit_cast<std::uint64_t>(expected[i])) << i;
    }
  }
}

// The scalar entry point and every position in the array (vector body and
// scalar remainder, odd length) give the same bits, in and out of range.
TEST(FastExp, ScalarAndArrayAgreeBitForBit) {
  std::mt19937_64 rng(23);
  std::uniform_real_distribution<double> dist(-800.0, 800.0);
  std::vector<double> x(1003);
  for (double& v : x) v = dist(rng);
  std::vector<double> y(x.size());
  FastExp(x.data(), y.data(), static_cast<int>(x.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    EXPECT_EQ(std::bit_cast<std::uint64_t>(FastExp(x[i])), std::bit_cast<std::uint64_t>(y[i])) << i;
  }
}

}  // namespace
}  // namespace diffeoflow
