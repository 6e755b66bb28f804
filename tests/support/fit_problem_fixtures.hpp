#pragma once
// Small fit problems shared by the tests of DemonstrationFitProblem and of its residual terms:
// demonstrations, fields, latent dynamics, a flow with a reverse mode and collocation options
// that exercise every block type in a fraction of a second.
#include <Eigen/Core>
#include <cmath>
#include <memory>
#include <vector>

#include "integrators/explicit_rk_flow.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/model/natural_gradient_system.hpp"
#include "tests/support/tanh_test_field.hpp"

namespace diffeoflow::testing {

// Two short demos of xdot = -(x - x*) (forward-difference velocities, zero
// at the end), enough to exercise every block type.
inline DemonstrationSet SmallDemonstrations(int d) {
  DemonstrationSet set;
  set.shape = "test";
  set.source = "test";
  set.goal = Eigen::VectorXd::Constant(d, 0.02);
  set.normalisation.min = Eigen::VectorXd::Constant(d, -1.0);
  set.normalisation.max = Eigen::VectorXd::Constant(d, 1.0);
  const double dt = 0.25;
  for (int demo = 0; demo < 2; ++demo) {
    const int n = 9 + demo;
    Demonstration demonstration;
    demonstration.t = Eigen::VectorXd::LinSpaced(n, 0.0, dt * (n - 1));
    demonstration.x.resize(d, n);
    const Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(d, 0.4 - 0.8 * demo, -0.3 + 0.5 * demo);
    for (int j = 0; j < n; ++j) {
      demonstration.x.col(j) = set.goal + std::exp(-demonstration.t[j]) * (x0 - set.goal);
    }
    demonstration.x_dot.setZero(d, n);
    for (int j = 0; j + 1 < n; ++j) {
      demonstration.x_dot.col(j) = (demonstration.x.col(j + 1) - demonstration.x.col(j)) / dt;
    }
    set.demos.push_back(demonstration);
  }
  return set;
}

// A learnable A with off-diagonal coupling, or the fixed A = I.
inline LatentDynamics AdjointTestLatent(bool learn_a) {
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(2, 2);
  L(1, 0) = 0.3;
  L(1, 1) = 0.8;
  return learn_a ? LatentDynamics(L, 0.1) : LatentDynamics(2);
}

// RK4, 3 steps over T = 1: a reverse mode (Flow::HasAdjoint) and cheap.
inline ExplicitRkFlow AdjointTestFlow(int threads) {
  ExplicitRkFlow::Options options;
  options.scheme = RkScheme::kRk4;
  options.steps = 3;
  options.horizon = 1.0;
  options.num_threads = threads;
  return ExplicitRkFlow(options);
}

enum class CollocationField { kTanh, kMlp, kRff };

inline std::unique_ptr<VectorField> CollocationTestField(CollocationField kind) {
  switch (kind) {
    case CollocationField::kTanh: return std::make_unique<TanhTestField>(2, 3, 9, 0.4);
    case CollocationField::kMlp: return std::make_unique<MlpField>(std::vector<int>{2, 6, 6, 2}, 3);
    case CollocationField::kRff: {
      auto field = std::make_unique<RffField>(2, 12, 2.0, 4);
      Eigen::VectorXd theta(field->NumParameters());
      for (int p = 0; p < theta.size(); ++p) theta[p] = 0.1 * std::cos(0.7 + 2.0 * p);
      field->SetParameters(theta);
      return field;
    }
  }
  return nullptr;
}

// 9 collocation points, every barrier active: for these small fields det J
// stays near 1, well below the floor of 3, so no point sits at the kink.
inline CollocationOptions ActiveCollocation() {
  CollocationOptions collocation;
  collocation.points_per_dim = 3;
  collocation.dv_weight = 0.7;
  collocation.v_weight = 0.2;
  collocation.barrier_weight = 0.5;
  collocation.det_floor = 3.0;
  return collocation;
}

}  // namespace diffeoflow::testing
