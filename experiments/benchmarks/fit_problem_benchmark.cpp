// Speed of FitProblem::CostAndGradient on the seed's NODE problem:
//   BM_VelocityLossGradient_Mlp
//       one full-batch gradient of the velocity loss (R1), MlpField
//       [2, 50, 50, 2] (P = 2802 + 0 latent), LASA Angle (N = 1645), RK4
//       K = 4, T = 2, by the adjoint (DemonstrationFitProblem's override: one
//       batch forward pass for z, J and one ExplicitRkFlow::Adjoint).
//       Argument: the flow's thread count. Target: < 0.2 s on 2 threads.
//   BM_VelocityLossGradient_MlpForwardSensitivities
//       the same gradient by the default J^T r from dense forward
//       sensitivities (FitProblem::CostAndGradient), for comparison.
//   BM_VelocityLossGradient_MlpFused
//       the same gradient through ExplicitRkFlow::FusedAdjoint (one forward
//       sweep per point; see FusedVelocityGradient below), checked against
//       the problem's own gradient before timing.
// The data folder: $DIFFEOFLOW_DATA if set, else /work/shared/lasa.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <Eigen/LU>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <string>
#include <vector>

#include "experiments/benchmarks/seed_flow.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "problems/demonstration_fit_problem.hpp"
#include "problems/mlp_field.hpp"
#include "problems/natural_gradient_system.hpp"
#include "problems/shape_catalog.hpp"

namespace diffeoflow {
namespace {

std::optional<std::string> DataFolder() {
  const char* env = std::getenv(kDataEnvironmentVariable);
  if (env != nullptr && *env != '\0') return std::nullopt;  // LoadShape reads the variable
  return std::string("/work/shared/lasa");
}

void RunVelocityGradient(benchmark::State& state, bool adjoint) {
  DemonstrationSet demos;
  try {
    demos = LoadShape("Angle", DataFolder());
  } catch (const std::exception& error) {
    state.SkipWithError(error.what());
    return;
  }
  const MlpField field(2, 1);
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  const DemonstrationFitProblem problem(demos, field, flow, LatentDynamics(2), options);
  const Eigen::VectorXd theta = problem.InitialParameters();
  Eigen::VectorXd gradient(problem.NumParameters());
  double cost = 0.0;
  const std::vector<int> all_blocks;
  auto evaluate = [&] {
    return adjoint ? problem.CostAndGradient(all_blocks, theta.data(), &cost, gradient.data())
                   : problem.FitProblem::CostAndGradient(all_blocks, theta.data(), &cost,
                                                         gradient.data());
  };
  if (!evaluate()) {
    state.SkipWithError("CostAndGradient failed");
    return;
  }
  for (auto _ : state) {
    benchmark::DoNotOptimize(evaluate());
    benchmark::DoNotOptimize(gradient.data());
  }
  state.counters["N"] = static_cast<double>(demos.NumPoints());
  state.counters["P"] = static_cast<double>(problem.NumParameters());
  state.SetItemsProcessed(state.iterations() * demos.NumPoints());
}

void BM_VelocityLossGradient_Mlp(benchmark::State& state) { RunVelocityGradient(state, true); }
BENCHMARK(BM_VelocityLossGradient_Mlp)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_VelocityLossGradient_MlpForwardSensitivities(benchmark::State& state) {
  RunVelocityGradient(state, false);
}
BENCHMARK(BM_VelocityLossGradient_MlpForwardSensitivities)
    ->Arg(2)
    ->Iterations(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The velocity-loss cost and gradient of DemonstrationFitProblem's adjoint
// override (header comment of demonstration_fit_problem.hpp), rewritten on
// ExplicitRkFlow::FusedAdjoint: one forward sweep per point instead of the
// batch Evaluate followed by Adjoint (which replays it). A = I, no Tikhonov
// block, all blocks: the benchmark's setting. Kept next to the benchmark as
// the proposal for DemonstrationFitProblem::VelocityCostAndGradientAdjoint;
// RunVelocityGradientFused checks it against the problem's own gradient.
//   1. z* = d(x*) by one EvaluatePoint;
//   2. FusedAdjoint over the data points; the cotangent of point i computes
//      e_i, g_i = J_i^-1 e_i, r_i = xdot_i + g_i, u_bar_i = J_i^-T r_i and
//      returns z_bar_i = e_bar_i = A^T u_bar_i, J_bar_i = -u_bar_i g_i^T,
//      storing cost_i and e_bar_i per point (summed afterwards in point
//      order: bit-identical for any thread count);
//   3. the goal's own adjoint with z_bar = -sum_i e_bar_i (J_bar = 0).
struct FusedVelocityGradient {
  struct Scratch {
    explicit Scratch(int d) : J(d, d), lu(d), e(d), g(d), r(d), u_bar(d) {}
    Eigen::MatrixXd J;
    Eigen::PartialPivLU<Eigen::MatrixXd> lu;
    Eigen::VectorXd e, g, r, u_bar;
  };

  bool operator()(const ExplicitRkFlow& flow, const VectorField& field, const Eigen::MatrixXd& x,
                  const Eigen::MatrixXd& x_dot, const Eigen::VectorXd& goal, double* cost,
                  Eigen::VectorXd* gradient) {
    const int d = field.Dim();
    const int n = static_cast<int>(x.cols());
    auto ws = flow.NewPointWorkspace(field);
    Eigen::VectorXd z_star(d);
    flow.EvaluatePoint(field, goal.data(), z_star.data(), nullptr, ws);
    point_cost.resize(n);
    e_bar.resize(d, n);
    const int threads = flow.options().num_threads;
    while (static_cast<int>(scratch.size()) < threads) scratch.emplace_back(d);
    auto cotangent = [&](int t, int i, const double* z, const double* J, double* z_bar,
                         double* J_bar) {
      Scratch& s = scratch[t];
      s.J = Eigen::Map<const Eigen::MatrixXd>(J, d, d);
      s.lu.compute(s.J);
      if (IsSingularJacobian(s.J, s.lu.determinant())) return false;
      s.e = Eigen::Map<const Eigen::VectorXd>(z, d) - z_star;  // A = I: u = e
      s.g = s.lu.solve(s.e);
      s.r = x_dot.col(i) + s.g;
      point_cost[i] = 0.5 * s.r.squaredNorm();
      s.u_bar = s.lu.transpose().solve(s.r);
      Eigen::Map<Eigen::MatrixXd>(J_bar, d, d).noalias() = -s.u_bar * s.g.transpose();
      Eigen::Map<Eigen::VectorXd>(z_bar, d) = s.u_bar;  // e_bar = A^T u_bar
      e_bar.col(i) = s.u_bar;
      return true;
    };
    Eigen::VectorXd theta_bar, theta_bar_goal;
    if (!flow.FusedAdjoint(field, x, true, cotangent, &theta_bar)) return false;
    Eigen::VectorXd z_bar_goal = Eigen::VectorXd::Zero(d);
    *cost = 0.0;
    for (int i = 0; i < n; ++i) {
      *cost += point_cost[i];
      z_bar_goal -= e_bar.col(i);
    }
    flow.Adjoint(field, goal, z_bar_goal, Eigen::MatrixXd(), &theta_bar_goal);
    *gradient = theta_bar + theta_bar_goal;
    return std::isfinite(*cost) && gradient->allFinite();
  }

  std::vector<Scratch> scratch;
  Eigen::VectorXd point_cost;
  Eigen::MatrixXd e_bar;
};

void BM_VelocityLossGradient_MlpFused(benchmark::State& state) {
  DemonstrationSet demos;
  try {
    demos = LoadShape("Angle", DataFolder());
  } catch (const std::exception& error) {
    state.SkipWithError(error.what());
    return;
  }
  const MlpField field(2, 1);
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  const DemonstrationFitProblem problem(demos, field, flow, LatentDynamics(2), options);
  const Eigen::MatrixXd x = demos.StackedPositions();
  const Eigen::MatrixXd x_dot = demos.StackedVelocities();
  FusedVelocityGradient fused;
  double cost = 0.0, reference_cost = 0.0;
  Eigen::VectorXd gradient, reference(problem.NumParameters());
  if (!problem.CostAndGradient({}, problem.InitialParameters().data(), &reference_cost,
                               reference.data()) ||
      !fused(flow, field, x, x_dot, demos.goal, &cost, &gradient)) {
    state.SkipWithError("CostAndGradient failed");
    return;
  }
  // Same maths, other summation order: agreement to rounding.
  if (std::abs(cost - reference_cost) > 1e-12 * reference_cost ||
      (gradient - reference).norm() > 1e-12 * reference.norm()) {
    state.SkipWithError("the fused gradient differs from DemonstrationFitProblem's");
    return;
  }
  for (auto _ : state) {
    benchmark::DoNotOptimize(fused(flow, field, x, x_dot, demos.goal, &cost, &gradient));
    benchmark::DoNotOptimize(gradient.data());
  }
  state.SetItemsProcessed(state.iterations() * demos.NumPoints());
}
BENCHMARK(BM_VelocityLossGradient_MlpFused)
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
