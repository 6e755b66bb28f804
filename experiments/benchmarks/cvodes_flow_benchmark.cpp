// CvodesFlow on the seed's problem size: N = 1645 points (7 LASA demos x 235),
// RFF field m = 900, l = 60 (P = 1800), T = 2, rtol 1e-6, atol 1e-8,
// 2 threads, the CvodesFlow defaults otherwise (Adams, fixed point, the
// augmented sensitivity state with one point per block, no sensitivity
// error control; 16 points per block without sensitivities).
//
// The field: RffField(2, 900, 60, seed 7) with W ~ N(0, 0.03^2) (mt19937
// seed 3): on the points, max |z - x| = 0.16 and max |J| = 14, a moderate
// deformation of the normalised [-0.5, 0.5]^2 box. Points: uniform in the
// box (mt19937 seed 3, after W), a harder ordering than LASA's (consecutive
// trajectory points need similar steps, which stacking rewards).
//
//   BM_CvodesFlow_Jacobian                  z and J (points_per_block)
//   BM_CvodesFlow_Sensitivities             z, J, dz/dW, dJ/dW (the full LM
//                                           pass), the default kAugmented
//                                           (sensitivity_points_per_block)
//   BM_CvodesFlow_SensitivitiesStaggered    the same through CVODES's own
//                                           sensitivity module (CV_STAGGERED,
//                                           points_per_block); the full size
//                                           takes minutes
//   BM_CvodesFlow_SensitivitiesM300         m = 300 (P = 600), for scaling
// Arguments: the block size, the number of points (the first N of the 1645;
// 0: all), max_order (0: the default 12).
// Target (issue 3): the sensitivity pass within 10x of RK4's
// (BM_Rk4Flow_Sensitivities/2; both measured in results/benchmarks/README.md).
// Counters: CVODES steps summed over blocks and the largest per block, RHS
// calls (one per block each), points.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <random>

#include "integrators/cvodes_flow.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow {
namespace {

struct Problem {
  explicit Problem(int num_features = 900) : field(2, num_features, 60.0, 7), x(2, 1645) {
    std::mt19937 rng(3);
    std::normal_distribution<double> weight(0.0, 0.03);
    Eigen::VectorXd theta(field.NumParameters());
    for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = weight(rng);
    field.SetParameters(theta);
    std::uniform_real_distribution<double> box(-0.5, 0.5);
    for (Eigen::Index i = 0; i < x.cols(); ++i) {
      x(0, i) = box(rng);
      x(1, i) = box(rng);
    }
  }
  RffField field;
  Eigen::MatrixXd x;
};

const Problem& SharedProblem(int num_features = 900) {
  static const Problem problem;
  static const Problem small(300);
  return num_features == 900 ? problem : small;
}

void Run(benchmark::State& state, bool sensitivities, CvodesSensitivityMethod method,
         int num_features = 900) {
  const Problem& problem = SharedProblem(num_features);
  const long num_points = state.range(1) > 0
                              ? std::min<long>(state.range(1), problem.x.cols())
                              : problem.x.cols();
  const Eigen::MatrixXd x = problem.x.leftCols(num_points);
  CvodesFlowOptions options;
  options.horizon = 2.0;
  options.rtol = 1e-6;
  options.atol = 1e-8;
  options.num_threads = 2;
  options.sensitivity_method = method;
  if (sensitivities && method == CvodesSensitivityMethod::kAugmented) {
    options.sensitivity_points_per_block = static_cast<int>(state.range(0));
  } else {
    options.points_per_block = static_cast<int>(state.range(0));
  }
  if (state.range(2) > 0) options.max_order = static_cast<int>(state.range(2));
  const CvodesFlow flow(options);
  FlowRequest request;
  request.jacobian = true;
  request.parameter_sensitivities = sensitivities;
  FlowOutputs outputs;
  CvodesFlowStats stats;
  for (auto _ : state) {
    flow.Evaluate(problem.field, x, request, &outputs, &stats);
    benchmark::DoNotOptimize(outputs.z.data());
  }
  state.counters["steps"] = static_cast<double>(stats.steps);
  state.counters["max_block_steps"] = static_cast<double>(stats.max_block_steps);
  state.counters["rhs"] = static_cast<double>(stats.rhs_evaluations);
  state.counters["sens_rhs"] = static_cast<double>(stats.sensitivity_rhs_evaluations);
  state.counters["points"] = static_cast<double>(num_points);
}

void BM_CvodesFlow_Jacobian(benchmark::State& state) {
  Run(state, false, CvodesSensitivityMethod::kAugmented);
}
void BM_CvodesFlow_Sensitivities(benchmark::State& state) {
  Run(state, true, CvodesSensitivityMethod::kAugmented);
}
void BM_CvodesFlow_SensitivitiesStaggered(benchmark::State& state) {
  Run(state, true, CvodesSensitivityMethod::kStaggered);
}
void BM_CvodesFlow_SensitivitiesM300(benchmark::State& state) {
  Run(state, true, CvodesSensitivityMethod::kAugmented, 300);
}

BENCHMARK(BM_CvodesFlow_Jacobian)
    ->Args({16, 0, 0})
    ->Args({64, 0, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_CvodesFlow_Sensitivities)
    ->Args({1, 64, 0})
    ->Args({1, 256, 0})
    ->Args({1, 256, 5})
    ->Args({1, 0, 0})
    ->Args({2, 0, 0})
    ->Args({4, 0, 0})
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
BENCHMARK(BM_CvodesFlow_SensitivitiesStaggered)
    ->Args({16, 64, 0})
    ->Args({16, 128, 0})
    ->Args({16, 0, 0})
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
BENCHMARK(BM_CvodesFlow_SensitivitiesM300)
    ->Args({1, 64, 0})
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
