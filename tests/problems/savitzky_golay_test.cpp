// Savitzky-Golay filter: exactness on polynomials (edges included), the
// classic tabulated coefficients, and scipy's mode='interp' edge rule.
#include "problems/data/savitzky_golay.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "integrators/base/errors.hpp"
#include "problems/data/preprocessing.hpp"

namespace diffeoflow {
namespace {

Eigen::VectorXd Polynomial(int n, const std::vector<double>& c, double scale) {
  Eigen::VectorXd y(n);
  for (int j = 0; j < n; ++j) {
    const double s = j * scale;
    double value = 0.0, power = 1.0;
    for (double ck : c) {
      value += ck * power;
      power *= s;
    }
    y(j) = value;
  }
  return y;
}

TEST(SavitzkyGolayTest, ReproducesAnyCubicExactlyIncludingEdges) {
  // The LASA window (41, order 3) and a few others. A cubic lies in the
  // fitted space, so the filter must return it to rounding: values are
  // O(50), the hat matrix rows sum 41 terms, so 1e-11 absolute leaves
  // ~100x margin over eps * 50 * 41 and fails for any wrong coefficient.
  for (int window : {5, 7, 41}) {
    const SavitzkyGolayFilter filter(window, 3);
    for (int n : {window, window + 1, 250}) {
      const Eigen::VectorXd y = Polynomial(n, {-3.0, 20.0, -45.0, 30.0}, 1.0 / (n - 1)) * 2.0;
      const Eigen::VectorXd out = filter.Apply(y);
      ASSERT_EQ(out.size(), n);
      EXPECT_LT((out - y).cwiseAbs().maxCoeff(), 1e-11) << "window " << window << ", n " << n;
    }
  }
}

TEST(SavitzkyGolayTest, DoesNotReproduceAQuartic) {
  // Guards the test above against a filter that returns its input.
  const SavitzkyGolayFilter filter(7, 3);
  const Eigen::VectorXd y = Polynomial(20, {0, 0, 0, 0, 1.0}, 1.0);
  EXPECT_GT((filter.Apply(y) - y).cwiseAbs().maxCoeff(), 1.0);
}

TEST(SavitzkyGolayTest, MatchesTabulatedFivePointCoefficients) {
  // Savitzky & Golay (1964) / Press et al.: 5-point quadratic (= cubic for
  // the centre) smoothing: centre (-3, 12, 17, 12, -3) / 35; the end-point
  // fits of the same quadratic at offsets -2 and -1: (31, 9, -3, -5, 3) / 35
  // and (9, 13, 12, 6, -5) / 35 (rows of A (A^T A)^-1 A^T, computed by hand
  // from sum s^2 = 10, sum s^4 = 34).
  const double centre[5] = {-3, 12, 17, 12, -3};
  const double first[5] = {31, 9, -3, -5, 3};
  const double second[5] = {9, 13, 12, 6, -5};
  for (int order : {2, 3}) {
    const SavitzkyGolayFilter filter(5, order);
    const Eigen::MatrixXd& H = filter.HatMatrix();
    for (int i = 0; i < 5; ++i) EXPECT_NEAR(H(2, i), centre[i] / 35.0, 1e-15) << "order " << order;
  }
  const SavitzkyGolayFilter quadratic(5, 2);
  const Eigen::MatrixXd& H = quadratic.HatMatrix();
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(H(0, i), first[i] / 35.0, 1e-15);
    EXPECT_NEAR(H(1, i), second[i] / 35.0, 1e-15);
    // Symmetry: the last rows are the first ones reversed.
    EXPECT_NEAR(H(4, 4 - i), first[i] / 35.0, 1e-15);
    EXPECT_NEAR(H(3, 4 - i), second[i] / 35.0, 1e-15);
  }
  // Cubic 5-point end fit (all 5 points, 4 parameters): (69, 4, -6, 4, -1) / 70.
  const SavitzkyGolayFilter cubic(5, 3);
  const Eigen::MatrixXd& H3 = cubic.HatMatrix();
  const double first_cubic[5] = {69, 4, -6, 4, -1};
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(H3(0, i), first_cubic[i] / 70.0, 1e-15);
}

TEST(SavitzkyGolayTest, AppliesCentreKernelInsideAndEdgeFitsAtTheEnds) {
  // A spike at index k: the output around it is the kernel column, which
  // tells interior (centre row) from edge (first/last window rows) handling.
  const SavitzkyGolayFilter filter(5, 2);
  const Eigen::MatrixXd& H = filter.HatMatrix();
  const int n = 12;
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd y = Eigen::VectorXd::Zero(n);
    y(k) = 1.0;
    const Eigen::VectorXd out = filter.Apply(y);
    for (int j = 0; j < n; ++j) {
      double expected;
      if (j < 2) {
        expected = k < 5 ? H(j, k) : 0.0;
      } else if (j >= n - 2) {
        expected = k >= n - 5 ? H(j - (n - 5), k - (n - 5)) : 0.0;
      } else {
        expected = std::abs(k - j) <= 2 ? H(2, k - j + 2) : 0.0;
      }
      EXPECT_NEAR(out(j), expected, 1e-15) << "spike " << k << ", output " << j;
    }
  }
}

TEST(SavitzkyGolayTest, LasaWindowLength) {
  // 2 floor(floor(25 n / 150) / 2) + 1: n = 250 -> 25*250/150 = 41.67 -> 41.
  EXPECT_EQ(LasaWindowLength(250), 41);
  EXPECT_EQ(LasaWindowLength(235), 39);  // 39.17 -> floor 39 -> 19 -> 39
  EXPECT_EQ(LasaWindowLength(24), 5);    // 4 -> 2 -> 5
  EXPECT_EQ(LasaWindowLength(23), 3);    // 3.83 -> 3 -> 1 -> 3
  EXPECT_EQ(LasaWindowLength(10), 1);
}

TEST(SavitzkyGolayTest, RejectsBadWindowsAndShortSignals) {
  EXPECT_THROW(SavitzkyGolayFilter(4, 2), InputError);
  EXPECT_THROW(SavitzkyGolayFilter(5, 5), InputError);
  EXPECT_THROW(SavitzkyGolayFilter(0, 0), InputError);
  const SavitzkyGolayFilter filter(41, 3);
  EXPECT_THROW(filter.Apply(Eigen::VectorXd::Zero(40)), InputError);
}

}  // namespace
}  // namespace diffeoflow
