// Speed of FitProblem::CostAndGradient on the seed's NODE problem:
//   BM_VelocityLossGradient_Mlp
//       one full-batch gradient of the velocity loss (R1), MlpField
//       [2, 50, 50, 2] (P = 2802 + 0 latent), LASA Angle (N = 1645), RK4
//       K = 4, T = 2, by the adjoint (DemonstrationFitProblem's override:
//       ExplicitRkFlow::FusedAdjoint, one forward sweep per point).
//       Argument: the flow's thread count. Target: < 0.2 s on 2 threads.
//       MlpField has batched kernels (BatchedTapeField), so this runs the
//       flow's batched adjoint, blocks of ExplicitRkFlow::Options'
//       default batch_points.
//   BM_VelocityLossGradient_MlpBlockSize
//       the batched gradient on 1 thread for several batch_points
//       (argument): how the block size trades the products' efficiency
//       against the tape's size (16 stage records of the block per thread).
//   BM_VelocityLossGradient_MlpPerPoint
//       the same gradient with batch_points = 0: the per-point adjoint, so
//       that one run gives the batched path's speed-up as a ratio.
//   BM_VelocityLossGradient_MlpForwardSensitivities
//       the same gradient by the default J^T r from dense forward
//       sensitivities (FitProblem::CostAndGradient), for comparison.
//   BM_VelocityLossGradient_Rff, BM_VelocityLossGradient_Igk
//       the same full-batch gradient (one Adam epoch) for the seed's RFF
//       field (m = 900, l = 60) and an IGK field of 30 x 30 centres on the
//       normalised data box (l = 60, margin 0.1), per point through the
//       fused adjoint (no batched kernels). Argument: threads.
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
#include "problems/losses/demonstration_fit_problem.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/model/natural_gradient_system.hpp"
#include "problems/fields/rff_field.hpp"
#include "problems/data/shape_catalog.hpp"

namespace diffeoflow {
namespace {

std::optional<std::string> DataFolder() {
  const char* env = std::getenv(kDataEnvironmentVariable);
  if (env != nullptr && *env != '\0') return std::nullopt;  // LoadShape reads the variable
  return std::string("/work/shared/lasa");
}

enum class BenchmarkField { kMlp, kRff, kIgk };

std::unique_ptr<VectorField> MakeBenchmarkField(BenchmarkField type) {
  switch (type) {
    case BenchmarkField::kRff: return std::make_unique<RffField>(2, 900, 60.0, 1);
    case BenchmarkField::kIgk:
      return std::make_unique<IgkField>(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 30, 60.0, 0.1);
    case BenchmarkField::kMlp: break;
  }
  return std::make_unique<MlpField>(2, 1);
}

// batch_points < 0: the flow's default.
void RunVelocityGradient(benchmark::State& state, bool adjoint, int threads,
                         int batch_points = -1, BenchmarkField field_type = BenchmarkField::kMlp) {
  DemonstrationSet demos;
  try {
    demos = LoadShape("Angle", DataFolder());
  } catch (const std::exception& error) {
    state.SkipWithError(error.what());
    return;
  }
  const std::unique_ptr<VectorField> field = MakeBenchmarkField(field_type);
  ExplicitRkFlow::Options flow_options = SeedFlow(threads).options();
  if (batch_points >= 0) flow_options.batch_points = batch_points;
  const ExplicitRkFlow flow(flow_options);
  DemonstrationFitOptions options;
  options.loss = Loss::kVelocity;
  const DemonstrationFitProblem problem(demos, *field, flow, LatentDynamics(2), options);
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

void BM_VelocityLossGradient_Mlp(benchmark::State& state) {
  RunVelocityGradient(state, true, static_cast<int>(state.range(0)));
}
BENCHMARK(BM_VelocityLossGradient_Mlp)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_VelocityLossGradient_MlpBlockSize(benchmark::State& state) {
  RunVelocityGradient(state, true, 1, static_cast<int>(state.range(0)));
}
BENCHMARK(BM_VelocityLossGradient_MlpBlockSize)
    ->Arg(16)
    ->Arg(32)
    ->Arg(64)
    ->Arg(128)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_VelocityLossGradient_MlpPerPoint(benchmark::State& state) {
  RunVelocityGradient(state, true, static_cast<int>(state.range(0)), 0);
}
BENCHMARK(BM_VelocityLossGradient_MlpPerPoint)
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_VelocityLossGradient_MlpForwardSensitivities(benchmark::State& state) {
  RunVelocityGradient(state, false, static_cast<int>(state.range(0)));
}
BENCHMARK(BM_VelocityLossGradient_MlpForwardSensitivities)
    ->Arg(2)
    ->Iterations(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_VelocityLossGradient_Rff(benchmark::State& state) {
  RunVelocityGradient(state, true, static_cast<int>(state.range(0)), -1, BenchmarkField::kRff);
}
BENCHMARK(BM_VelocityLossGradient_Rff)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_VelocityLossGradient_Igk(benchmark::State& state) {
  RunVelocityGradient(state, true, static_cast<int>(state.range(0)), -1, BenchmarkField::kIgk);
}
BENCHMARK(BM_VelocityLossGradient_Igk)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
