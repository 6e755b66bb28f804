// Solver timings at the LASA size (N = 1645 points, d = 2, RFF m = 900,
// P = 1800): the closed-form ridge, one Levenberg-Marquardt iteration per
// linear solver, LM to convergence (final cost as a counter, to compare
// CGNR with the exact solvers), and Adam epochs. The problem is R2 with one
// Euler step (LatentEulerProblem, 17 point blocks of 100 + Tikhonov;
// 3290 + 1800 residuals), data from a linear system on [-0.5, 0.5]^2.
#include <benchmark/benchmark.h>

#include <random>

#include "problems/fields/rff_field.hpp"
#include "solvers/adam_solver.hpp"
#include "solvers/latent_euler_problem.hpp"
#include "solvers/levenberg_marquardt_solver.hpp"
#include "solvers/ridge_solver.hpp"

namespace diffeoflow {
namespace {

constexpr int kPoints = 1645;
constexpr int kFeatures = 900;

LatentEulerData BenchmarkData() {
  LatentEulerData data;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> uniform(-0.5, 0.5);
  data.x.resize(2, kPoints);
  for (int i = 0; i < kPoints; ++i) data.x.col(i) = Eigen::Vector2d(uniform(rng), uniform(rng));
  Eigen::Matrix2d A0;
  A0 << 1.0, 0.8, -0.8, 1.0;  // a spiral
  data.goal = Eigen::Vector2d::Zero();
  data.xdot = -A0 * data.x;
  data.h = 2.0;  // T = 2 in one step (the seed's horizon)
  data.lambda = 1e-3;
  return data;
}

const RffField& Field() {
  static const RffField field(2, kFeatures, 60.0, 7);
  return field;
}

const LatentEulerProblem& Problem() {
  static const LatentEulerProblem problem(Field(), BenchmarkData(), Eigen::MatrixXd(), 100, 1);
  return problem;
}

void BM_LatentEulerProblem_Features(benchmark::State& state) {
  const LatentEulerData data = BenchmarkData();
  const int threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    LatentEulerProblem problem(Field(), data, Eigen::MatrixXd(), 100, threads);
    benchmark::DoNotOptimize(problem.Features().data());
  }
}
BENCHMARK(BM_LatentEulerProblem_Features)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

void BM_Ridge_Solve(benchmark::State& state) {
  LatentEulerProblem problem = Problem();
  RidgeOptions options;
  options.num_threads = static_cast<int>(state.range(0));
  SolverSummary summary;
  for (auto _ : state) {
    Eigen::VectorXd theta;
    summary = SolveRidge(&problem, options, &theta);
    benchmark::DoNotOptimize(theta.data());
  }
  state.counters["final_cost"] = summary.final_cost;
}
BENCHMARK(BM_Ridge_Solve)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

// Learnable A: one alternation round = A-step + the (2m) x (2m) Gram + the
// (d m) x (d m) Kronecker solve.
void BM_Ridge_AlternationRound(benchmark::State& state) {
  LatentEulerProblem problem = Problem();
  RidgeOptions options;
  options.learn_latent_matrix = true;
  options.alternation_rounds = 1;
  options.num_threads = static_cast<int>(state.range(0));
  for (auto _ : state) {
    problem.SetLatentMatrix(Eigen::MatrixXd::Identity(2, 2));
    Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
    SolveRidge(&problem, options, &theta);
    benchmark::DoNotOptimize(theta.data());
  }
}
BENCHMARK(BM_Ridge_AlternationRound)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

// One LM iteration (plus Ceres's setup and the initial evaluation), per
// linear solver: 0 dense_qr, 1 dense_normal_cholesky, 3 cgnr; range(1) =
// threads for residual evaluation (and OpenBLAS's); range(2) = dense linear
// algebra: 0 Ceres's Eigen path, 1 LAPACK (the system's; OpenBLAS when it is
// the selected libblas/liblapack).
void BM_LevenbergMarquardt_Iteration(benchmark::State& state) {
  const auto& problem = Problem();
  LevenbergMarquardtOptions options;
  options.linear_solver = static_cast<LinearSolverType>(state.range(0));
  options.num_threads = static_cast<int>(state.range(1));
  options.dense_linear_algebra =
      state.range(2) == 1 ? DenseLinearAlgebra::kLapack : DenseLinearAlgebra::kEigen;
  options.max_iterations = 1;
  state.SetLabel(ToString(options.linear_solver) + " " + ToString(options.dense_linear_algebra));
  for (auto _ : state) {
    Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
    const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
    benchmark::DoNotOptimize(theta.data());
    state.counters["cost_after_1"] = summary.final_cost;
  }
}
BENCHMARK(BM_LevenbergMarquardt_Iteration)
    ->Args({0, 1, 0})
    ->Args({1, 1, 0})
    ->Args({1, 2, 0})
    ->Args({3, 1, 0})
    ->Args({3, 2, 0})
    ->Args({0, 1, 1})
    ->Args({0, 2, 1})
    ->Args({1, 2, 1})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(2);

// LM to convergence (default tolerances, at most 30 iterations): does the
// inexact CGNR reach the exact solvers' cost? The ridge cost is the exact
// minimum.
void BM_LevenbergMarquardt_Solve(benchmark::State& state) {
  const auto& problem = Problem();
  LevenbergMarquardtOptions options;
  options.linear_solver = static_cast<LinearSolverType>(state.range(0));
  options.num_threads = 2;
  options.max_iterations = 30;
  state.SetLabel(ToString(options.linear_solver));
  LatentEulerProblem copy = problem;
  Eigen::VectorXd exact;
  const double minimum = SolveRidge(&copy, RidgeOptions(), &exact).final_cost;
  for (auto _ : state) {
    Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
    const SolverSummary summary = SolveLevenbergMarquardt(problem, options, &theta);
    state.counters["iterations"] = summary.iterations;
    state.counters["final_cost"] = summary.final_cost;
    state.counters["excess_cost_rel"] = (summary.final_cost - minimum) / minimum;
    state.counters["s_per_iteration"] = summary.time_per_iteration;
  }
}
BENCHMARK(BM_LevenbergMarquardt_Solve)->Arg(1)->Arg(3)->Unit(benchmark::kMillisecond)->Iterations(1);

// Adam epochs: range(0) = batch_blocks (0 = full batch). 10 epochs per run;
// each run also evaluates the full cost at the start and the end.
void BM_Adam_Epoch(benchmark::State& state) {
  const auto& problem = Problem();
  AdamOptions options;
  options.epochs = 10;
  options.batch_blocks = static_cast<int>(state.range(0));
  for (auto _ : state) {
    Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
    const SolverSummary summary = SolveAdam(problem, options, &theta);
    benchmark::DoNotOptimize(theta.data());
    state.counters["s_per_epoch"] = summary.time_per_iteration;
  }
}
BENCHMARK(BM_Adam_Epoch)->Arg(0)->Arg(4)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
