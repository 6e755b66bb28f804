// The synthetic problem's ground truth: warp, inverse, Jacobian, velocity
// field, rollout, and the demonstrations built from them.
#include "problems/data/synthetic_problem.hpp"

#include <gtest/gtest.h>

#include <Eigen/LU>

#include "problems/data/shape_catalog.hpp"
#include "tests/support/finite_difference.hpp"

namespace diffeoflow {
namespace {

using testing::CentralDifferenceJacobian;
using testing::DerivativesNear;

std::vector<Eigen::Vector2d> GridPoints(double half_width, int n) {
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      points.emplace_back(-half_width + 2 * half_width * i / (n - 1), -half_width + 2 * half_width * j / (n - 1));
    }
  }
  return points;
}

TEST(SyntheticProblemTest, WarpInverseIsExactOnAnEnlargedBox) {
  // The shears are global diffeomorphisms: check far outside the data too.
  for (const auto& x : GridPoints(1.5, 13)) {
    EXPECT_LT((SyntheticProblem::WarpInverse(SyntheticProblem::Warp(x)) - x).norm(), 1e-14) << x.transpose();
    EXPECT_LT((SyntheticProblem::Warp(SyntheticProblem::WarpInverse(x)) - x).norm(), 1e-14) << x.transpose();
  }
  EXPECT_LT(SyntheticProblem::Warp(SyntheticProblem::Goal()).norm(), 1e-16);
}

TEST(SyntheticProblemTest, JacobianMatchesCentralDifferences) {
  // h = 1e-6: truncation ~h^2 |phi'''| / 6 <= 1e-12 * (a b^3 = 32) / 6 ~ 5e-12,
  // rounding ~eps / h ~ 2e-10; tol 1e-8 relative to max(1, |J|).
  const double h = 1e-6, tol = 1e-8;
  auto warp = [](const Eigen::VectorXd& x) -> Eigen::VectorXd { return SyntheticProblem::Warp(x); };
  for (const auto& x : GridPoints(0.8, 7)) {
    const Eigen::MatrixXd J = SyntheticProblem::WarpJacobian(x);
    EXPECT_TRUE(DerivativesNear(J, CentralDifferenceJacobian(warp, x, h), tol)) << x.transpose();
    EXPECT_NEAR(J.determinant(), 1.0, 1e-13);
  }
}

TEST(SyntheticProblemTest, VelocityIsTheTimeDerivativeOfTheRollout) {
  // f(x0) = d/dt x(t)|_0 with x(t) = phi^-1(exp(-t) phi(x0)). Central
  // difference in t with h = 1e-5: truncation ~h^2 |x'''| / 6 ~ 1e-10 * O(10),
  // rounding ~eps / h ~ 2e-11; tol 1e-8.
  const double h = 1e-5;
  for (const auto& x : GridPoints(0.5, 9)) {
    const Eigen::Vector2d numeric =
        (SyntheticProblem::GroundTruthRollout(x, h) - SyntheticProblem::GroundTruthRollout(x, -h)) / (2 * h);
    EXPECT_LT((SyntheticGroundTruthVelocity(x) - numeric).norm(), 1e-8) << x.transpose();
  }
  EXPECT_EQ(SyntheticGroundTruthVelocity(SyntheticProblem::Goal()).norm(), 0.0);
}

TEST(SyntheticProblemTest, LyapunovFunctionDecreasesEverywhere) {
  // P(x) = |phi(x)|^2 / 2, dP/dt = phi^T J f = -|phi|^2 < 0 off the goal.
  for (const auto& x : GridPoints(1.0, 11)) {
    const Eigen::Vector2d z = SyntheticProblem::Warp(x);
    const double dP = z.dot(SyntheticProblem::WarpJacobian(x) * SyntheticGroundTruthVelocity(x));
    EXPECT_NEAR(dP, -z.squaredNorm(), 1e-13 * (1 + z.squaredNorm()));
  }
}

TEST(SyntheticProblemTest, Demonstrations) {
  const DemonstrationSet set = LoadShape("synthetic", std::nullopt);
  EXPECT_EQ(set.shape, "synthetic");
  EXPECT_EQ(set.source, "embedded");
  ASSERT_EQ(set.demos.size(), static_cast<size_t>(SyntheticProblem::kNumDemos));
  EXPECT_EQ(set.NumPoints(), SyntheticProblem::kNumDemos * SyntheticProblem::kNumPoints);
  EXPECT_EQ(set.dt, SyntheticProblem::kDt);
  EXPECT_EQ(set.goal, SyntheticProblem::Goal());
  const Eigen::MatrixXd X = set.StackedPositions();
  EXPECT_LE(X.cwiseAbs().maxCoeff(), 0.5);
  EXPECT_GT(X.cwiseAbs().maxCoeff(), 0.3);  // uses the box, not a speck of it
  for (const auto& demo : set.demos) {
    const Eigen::Index n = demo.x.cols();
    ASSERT_EQ(n, SyntheticProblem::kNumPoints);
    for (Eigen::Index j = 0; j < n; ++j) {
      EXPECT_DOUBLE_EQ(demo.t(j), j * SyntheticProblem::kDt);
      const Eigen::Vector2d x = demo.x.col(j);
      EXPECT_LT((SyntheticProblem::GroundTruthRollout(demo.x.col(0), demo.t(j)) - x).norm(), 1e-13);
      EXPECT_LT((demo.x_dot.col(j) - SyntheticGroundTruthVelocity(x)).norm(), 1e-15);
    }
    EXPECT_LT((demo.x.col(n - 1) - set.goal).norm(), 1e-4);
    // Analytic velocities agree with LASA-style forward differences to O(dt).
    const Eigen::MatrixXd forward = (demo.x.rightCols(n - 1) - demo.x.leftCols(n - 1)) / set.dt;
    EXPECT_LT((forward - demo.x_dot.leftCols(n - 1)).cwiseAbs().maxCoeff(), 0.1);
  }
  // Normalisation is the identity.
  const Eigen::VectorXd p = Eigen::Vector2d(0.3, -0.2);
  EXPECT_LT((set.normalisation.ToDataset(p) - p).norm(), 1e-16);
}

}  // namespace
}  // namespace diffeoflow
