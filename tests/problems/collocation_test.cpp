#include "problems/losses/collocation.hpp"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>

#include "integrators/base/errors.hpp"
#include "tests/support/finite_difference.hpp"

namespace diffeoflow {
namespace {

using testing::CentralDifferenceJacobian;
using testing::DerivativesNear;

TEST(CollocationPointsTest, GridCoversTheEnlargedBoxCoordinateZeroFastest) {
  CollocationOptions options;
  options.points_per_dim = 4;
  options.box_scale = 3.0;
  const Eigen::MatrixXd points = CollocationPoints(2, options);
  ASSERT_EQ(points.rows(), 2);
  ASSERT_EQ(points.cols(), 16);
  EXPECT_DOUBLE_EQ(points(0, 0), -1.5);
  EXPECT_DOUBLE_EQ(points(1, 0), -1.5);
  EXPECT_DOUBLE_EQ(points(0, 1), -0.5);  // coordinate 0 moves first
  EXPECT_DOUBLE_EQ(points(1, 1), -1.5);
  EXPECT_DOUBLE_EQ(points(0, 15), 1.5);
  EXPECT_DOUBLE_EQ(points(1, 15), 1.5);
  EXPECT_EQ(CollocationPoints(3, options).cols(), 64);
}

TEST(CollocationPointsTest, RandomPointsAreSeededAndInsideTheBox) {
  CollocationOptions options;
  options.layout = CollocationLayout::kRandom;
  options.points_per_dim = 10;
  options.box_scale = 2.0;
  const Eigen::MatrixXd a = CollocationPoints(2, options);
  EXPECT_EQ(a.cols(), 100);
  EXPECT_LE(a.cwiseAbs().maxCoeff(), 1.0);
  EXPECT_EQ(a, CollocationPoints(2, options));
  options.seed = 2;
  EXPECT_NE(a, CollocationPoints(2, options));
}

TEST(CollocationPointsTest, RejectsBadOptions) {
  CollocationOptions options;
  options.points_per_dim = 1;
  EXPECT_THROW(options.Validate(), InputError);
  options = CollocationOptions{};
  options.dv_weight = -1.0;
  EXPECT_THROW(options.Validate(), InputError);
  options = CollocationOptions{};
  options.det_floor = 0.0;
  EXPECT_THROW(options.Validate(), InputError);
  options = CollocationOptions{};
  options.box_scale = std::nan("");
  EXPECT_THROW(options.Validate(), InputError);
}

class CofactorTest : public ::testing::TestWithParam<int> {};

TEST_P(CofactorTest, CofactorsAreTheDerivativeOfTheDeterminant) {
  const int d = GetParam();
  Eigen::MatrixXd J(d, d);
  for (int k = 0; k < d * d; ++k) J.data()[k] = std::sin(1.3 + 2.1 * k) + (k % (d + 1) == 0 ? 1.0 : 0.0);
  Eigen::MatrixXd cofactors(d, d);
  const double det = DeterminantAndCofactors(J.data(), d, cofactors.data());
  EXPECT_NEAR(det, J.determinant(), 1e-13);
  auto determinant = [d](const Eigen::VectorXd& entries) {
    Eigen::MatrixXd unused(d, d);
    return Eigen::VectorXd::Constant(1, DeterminantAndCofactors(entries.data(), d, unused.data()));
  };
  const Eigen::VectorXd entries = Eigen::Map<const Eigen::VectorXd>(J.data(), d * d);
  // det is a polynomial of degree d in the entries: h = 1e-5 gives
  // truncation ~h^2 |det'''| ~ 1e-10, rounding ~eps / h ~ 1e-11; tol 1e-8.
  EXPECT_TRUE(DerivativesNear(Eigen::Map<const Eigen::VectorXd>(cofactors.data(), d * d).transpose(),
                              CentralDifferenceJacobian(determinant, entries, 1e-5), 1e-8));
}

TEST_P(CofactorTest, CofactorsStayDefinedForASingularMatrix) {
  const int d = GetParam();
  Eigen::MatrixXd J = Eigen::MatrixXd::Identity(d, d);
  J(0, 0) = 0.0;  // rank d - 1: det = 0 and cof(0, 0) = 1
  Eigen::MatrixXd cofactors(d, d);
  EXPECT_EQ(DeterminantAndCofactors(J.data(), d, cofactors.data()), 0.0);
  EXPECT_DOUBLE_EQ(cofactors(0, 0), 1.0);
  EXPECT_TRUE(cofactors.allFinite());
}

INSTANTIATE_TEST_SUITE_P(Dimensions, CofactorTest, ::testing::Values(1, 2, 3, 4));

}  // namespace
}  // namespace diffeoflow
