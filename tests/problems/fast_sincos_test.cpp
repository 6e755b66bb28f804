// FastSinCos against glibc's std::sin / std::cos (correctly rounded in
// practice, < 1 ulp) on random arguments over the documented range.
#include "problems/fields/fast_sincos.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

namespace diffeoflow {
namespace {

struct ErrorStats {
  double max_abs = 0.0;  // max |fast - std|
  double max_ulp = 0.0;  // max |fast - std| / ulp(max(|std|, 2^-1)): error in
                         // units of the result's scale (absolute near zeros)
};

ErrorStats Compare(const std::vector<double>& u) {
  const int n = static_cast<int>(u.size());
  std::vector<double> s(n), c(n);
  FastSinCos(u.data(), s.data(), c.data(), n);
  ErrorStats stats;
  const double eps = std::numeric_limits<double>::epsilon();
  for (int i = 0; i < n; ++i) {
    const double es = std::abs(s[i] - std::sin(u[i]));
    const double ec = std::abs(c[i] - std::cos(u[i]));
    stats.max_abs = std::max({stats.max_abs, es, ec});
    const double ulp_s = eps * std::max(std::abs(std::sin(u[i])), 0.5);
    const double ulp_c = eps * std::max(std::abs(std::cos(u[i])), 0.5);
    stats.max_ulp = std::max({stats.max_ulp, es / ulp_s, ec / ulp_c});
  }
  std::printf("  %d arguments, max |u| %.3g: max abs error %.3g, max %.2f ulp\n", n,
              std::abs(*std::max_element(u.begin(), u.end(),
                                         [](double a, double b) { return std::abs(a) < std::abs(b); })),
              stats.max_abs, stats.max_ulp);
  return stats;
}

std::vector<double> Uniform(double bound, int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> dist(-bound, bound);
  std::vector<double> u(n);
  for (double& x : u) x = dist(rng);
  return u;
}

// The brief's bound: 4e-16 absolute for |u| < 100, i.e. <= 2 ulp of 1 (ulp(1)
// = 2.2e-16); an error in the reduction constants or a wrong quadrant gives
// errors of 1e-8 or O(1) and fails this at once.
TEST(FastSinCos, AbsoluteErrorBelow4e16UpToHundred) {
  for (double bound : {1.0, 10.0, 100.0}) {
    const ErrorStats stats = Compare(Uniform(bound, 1000000, 11));
    EXPECT_LE(stats.max_abs, 4e-16) << "|u| < " << bound;
    EXPECT_LE(stats.max_ulp, 2.0) << "|u| < " << bound;
  }
}

// Up to the documented range 1e4 the Cody-Waite split keeps ~1 ulp: the
// reduced argument's error grows like |q| * ulp(q * P3) ~ 1e4 * 1e-30.
TEST(FastSinCos, TwoUlpUpToDocumentedRange) {
  const ErrorStats stats = Compare(Uniform(kFastSinCosMaxArgument, 1000000, 12));
  EXPECT_LE(stats.max_abs, 4e-16);
  EXPECT_LE(stats.max_ulp, 2.0);
}

// Quadrant boundaries (multiples of pi/4 and pi/2, where the rounding of q
// switches and the polynomials are used at their interval ends), and exact
// special values.
TEST(FastSinCos, QuadrantBoundariesAndSpecialValues) {
  std::vector<double> u;
  for (int k = -400; k <= 400; ++k) {
    const double centre = k * (M_PI / 4.0);
    for (double offset : {-1e-12, -1e-15, 0.0, 1e-15, 1e-12}) u.push_back(centre + offset);
    u.push_back(std::nextafter(centre, 1e300));
    u.push_back(std::nextafter(centre, -1e300));
  }
  const ErrorStats stats = Compare(u);
  EXPECT_LE(stats.max_abs, 4e-16);

  double s = 1.0, c = 0.0;
  FastSinCos(0.0, &s, &c);
  EXPECT_EQ(s, 0.0);
  EXPECT_EQ(c, 1.0);
  FastSinCos(std::numeric_limits<double>::quiet_NaN(), &s, &c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
  FastSinCos(std::numeric_limits<double>::infinity(), &s, &c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
}

// The scalar entry point and every position in the array (vector body and
// scalar remainder) give the same bits.
TEST(FastSinCos, ScalarAndArrayAgreeBitForBit) {
  const std::vector<double> u = Uniform(50.0, 1003, 13);
  std::vector<double> s(u.size()), c(u.size());
  FastSinCos(u.data(), s.data(), c.data(), static_cast<int>(u.size()));
  for (size_t i = 0; i < u.size(); ++i) {
    double si = 0.0, ci = 0.0;
    FastSinCos(u[i], &si, &ci);
    EXPECT_EQ(si, s[i]) << i;
    EXPECT_EQ(ci, c[i]) << i;
  }
}

}  // namespace
}  // namespace diffeoflow
