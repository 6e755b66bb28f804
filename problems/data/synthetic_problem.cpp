#include "problems/data/synthetic_problem.hpp"

#include <cmath>
#include <numbers>

namespace diffeoflow {

Eigen::Vector2d SyntheticProblem::Goal() { return Eigen::Vector2d(0.1, -0.1); }

Eigen::Vector2d SyntheticProblem::Warp(const Eigen::Vector2d& x) {
  const Eigen::Vector2d y = x - Goal();
  const double u2 = y(1) + kA * std::sin(kB * y(0));
  return Eigen::Vector2d(y(0) + kC * std::sin(kK * u2), u2);
}

Eigen::Vector2d SyntheticProblem::WarpInverse(const Eigen::Vector2d& z) {
  const double u1 = z(0) - kC * std::sin(kK * z(1));
  const double y2 = z(1) - kA * std::sin(kB * u1);
  return Eigen::Vector2d(u1, y2) + Goal();
}

Eigen::Matrix2d SyntheticProblem::WarpJacobian(const Eigen::Vector2d& x) {
  const Eigen::Vector2d y = x - Goal();
  const double u2 = y(1) + kA * std::sin(kB * y(0));
  const double s1 = kA * kB * std::cos(kB * y(0));  // du2/dy1
  const double s2 = kC * kK * std::cos(kK * u2);    // dz1/du2
  Eigen::Matrix2d J;
  J << 1.0 + s2 * s1, s2, s1, 1.0;
  return J;
}

Eigen::Vector2d SyntheticProblem::GroundTruthVelocity(const Eigen::Vector2d& x) {
  const Eigen::Matrix2d J = WarpJacobian(x);
  // det J = 1, so the inverse is the adjugate.
  Eigen::Matrix2d J_inv;
  J_inv << J(1, 1), -J(0, 1), -J(1, 0), J(0, 0);
  return -(J_inv * Warp(x));
}

Eigen::Vector2d SyntheticProblem::GroundTruthRollout(const Eigen::Vector2d& x0, double t) {
  return WarpInverse(std::exp(-t) * Warp(x0));
}

DemonstrationSet SyntheticProblem::Demonstrations() {
  DemonstrationSet set;
  set.shape = "synthetic";
  set.source = "embedded";
  set.multi_pattern = false;
  set.dt = kDt;
  set.goal = Goal();
  set.normalisation.min = Eigen::Vector2d::Constant(-0.5);
  set.normalisation.max = Eigen::Vector2d::Constant(0.5);
  for (int i = 0; i < kNumDemos; ++i) {
    const double angle = (kFirstAngleDeg + kAngleStepDeg * i) * std::numbers::pi / 180.0;
    const Eigen::Vector2d z0 = kRadius * Eigen::Vector2d(std::cos(angle), std::sin(angle));
    Demonstration demo;
    demo.t.resize(kNumPoints);
    demo.x.resize(2, kNumPoints);
    demo.x_dot.resize(2, kNumPoints);
    for (int j = 0; j < kNumPoints; ++j) {
      const double t = j * kDt;
      demo.t(j) = t;
      const Eigen::Vector2d x = WarpInverse(std::exp(-t) * z0);
      const Eigen::Vector2d v = GroundTruthVelocity(x);
      // Element-wise: assigning a Vector2d to a dynamic column trips a
      // false -Wstringop-overread in g++ 12 with Eigen's packet stores.
      for (int c = 0; c < 2; ++c) {
        demo.x(c, j) = x(c);
        demo.x_dot(c, j) = v(c);
      }
    }
    set.demos.push_back(std::move(demo));
  }
  return set;
}

}  // namespace diffeoflow
