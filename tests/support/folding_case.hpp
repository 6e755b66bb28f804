#pragma once
// A map built to fold, and data it fits exactly (tests of the det J barrier:
// tests/solvers/barrier_fit_test.cpp, tests/experiments/barrier_refinement_test.cpp).
#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "integrators/explicit_rk_flow.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow::testing {

constexpr int kDim = 2;

// One Euler step of length 1 through a 4 x 4 IGK field on the 3x box
// (centres -1.5, -0.5, 0.5, 1.5 per coordinate, l = 4) whose only non-zero
// weight, w = -3 (1, 1) / sqrt(2) at the corner centre c = (1.5, 1.5), folds
// the map near c: J = I + w Dk^T with Dk = -2 l (s - c) k(s), so
// det J = 1 - 2 l k(s) w^T (s - c) = 1 - 5.1 at s = c - (1, 1) / 4 (k = e^-1/2),
// while on the data box [-0.5, 0.5]^2 (|s - c| >= 1.41, k <= e^-8)
// det J >= 0.98.
struct FoldingCase {
  static constexpr int kCorner = 15;  // centre (1.5, 1.5): j0 = j1 = 3
  // The weights that fold the map.
  Eigen::VectorXd FoldingParameters() const {
    Eigen::VectorXd theta = Eigen::VectorXd::Zero(field.NumParameters());
    theta.segment(kDim * kCorner, kDim).setConstant(-3.0 / std::sqrt(2.0));
    return theta;
  }

  IgkField field{Eigen::VectorXd::Constant(kDim, -1.5), Eigen::VectorXd::Constant(kDim, 1.5), 4,
                 4.0};
  ExplicitRkFlow flow{[] {
    ExplicitRkFlow::Options options;
    options.scheme = RkScheme::kEuler;
    options.steps = 1;
    options.horizon = 1.0;
    return options;
  }()};
};

// min det J over the n^2 grid on the box [-half, half]^2.
inline double MinDetJ(const VectorField& field, const Flow& flow, double half, int n) {
  CollocationOptions grid;
  grid.points_per_dim = n;
  grid.box_scale = 2.0 * half;
  const Eigen::MatrixXd points = CollocationPoints(kDim, grid);
  FlowOutputs out;
  flow.Evaluate(field, points, FlowRequest{}, &out);
  double min_det = INFINITY;
  Eigen::MatrixXd cofactors(kDim, kDim);
  for (int k = 0; k < points.cols(); ++k) {
    min_det = std::min(min_det, DeterminantAndCofactors(out.J.col(k).data(), kDim, cofactors.data()));
  }
  return min_det;
}

// Demonstrations: f of the folded model sampled on a grid of the data box
// (one "demo" per row of the grid, ending at the goal; the velocity loss
// uses points and velocities only).
inline DemonstrationSet FoldedModelData(const FoldingCase& c) {
  DemonstrationSet set;
  set.shape = "folding";
  set.source = "test";
  set.goal = Eigen::VectorXd::Zero(kDim);
  set.normalisation.min = Eigen::VectorXd::Constant(kDim, -1.0);
  set.normalisation.max = Eigen::VectorXd::Constant(kDim, 1.0);
  const NaturalGradientSystem system(c.field, c.flow, set.goal, LatentDynamics(kDim));
  const int n = 9;
  for (int row = 0; row < n; ++row) {
    Demonstration demo;
    demo.t = Eigen::VectorXd::LinSpaced(n + 1, 0.0, 1.0);
    demo.x.resize(kDim, n + 1);
    for (int i = 0; i < n; ++i) {
      demo.x(0, i) = -0.5 + i / (n - 1.0);
      demo.x(1, i) = -0.5 + row / (n - 1.0);
    }
    demo.x.col(n) = set.goal;
    demo.x_dot = system.Velocity(demo.x);
    set.demos.push_back(demo);
  }
  return set;
}

}  // namespace diffeoflow::testing
