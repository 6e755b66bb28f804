// Speed of ExplicitRkFlow on the seed's sizes (issue 3 item 2 targets):
//   BM_Rk4Flow_Jacobian       z, J for N = 1645 points, RFF m = 900, RK4 K = 4, T = 2
//   BM_Rk4Flow_Sensitivities  z, J, dz/dW, dJ/dW, same sizes (P = 1800); target < 1 s
//                             on 2 threads
//   BM_Rk4Flow_Point          one point z + J, one thread (the f(x) query's core);
//                             target: f(x) < 20 us
//   BM_Rk4Flow_AdjointRff     reverse mode through the same map, z_bar and J_bar
//   BM_Rk4Flow_AdjointMlp     reverse mode, NODE field [2, 50, 50, 2] (P = 2802);
//                             target: velocity-loss gradient < 0.2 s on 2 threads
// The argument of the batch benchmarks is the thread count.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <random>

#include "experiments/benchmarks/seed_flow.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "problems/fields/rff_field.hpp"
#if __has_include("problems/fields/mlp_field.hpp")
#include "problems/fields/mlp_field.hpp"
#define DIFFEOFLOW_HAVE_MLP_FIELD 1
#else
#include "tests/support/tanh_test_field.hpp"
#endif

namespace diffeoflow {
namespace {

constexpr int kNumPoints = 1645;  // 7 LASA demos x 235 points

Eigen::MatrixXd UniformPoints(int d, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-0.5, 0.5);
  Eigen::MatrixXd x(d, n);
  for (Eigen::Index k = 0; k < x.size(); ++k) x.data()[k] = uniform(rng);
  return x;
}

Eigen::VectorXd NormalVector(int n, double scale, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, scale);
  Eigen::VectorXd v(n);
  for (Eigen::Index k = 0; k < n; ++k) v[k] = normal(rng);
  return v;
}

// The seed's RFF field: m = 900, l = 60, W random (a fitted W has this scale).
RffField SeedRffField() {
  RffField field(2, 900, 60.0, 1);
  field.SetParameters(NormalVector(field.NumParameters(), 0.05, 2));
  return field;
}

void BM_Rk4Flow_Jacobian(benchmark::State& state) {
  const RffField field = SeedRffField();
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  const Eigen::MatrixXd x = UniformPoints(2, kNumPoints, 3);
  FlowOutputs out;
  // Warm-up: a solver reuses its output buffers, so their first-touch page
  // faults (~140 MB for the sensitivities) are not part of the steady state.
  flow.Evaluate(field, x, FlowRequest{}, &out);
  for (auto _ : state) {
    flow.Evaluate(field, x, FlowRequest{}, &out);
    benchmark::DoNotOptimize(out.J.data());
  }
  state.SetItemsProcessed(state.iterations() * kNumPoints);
}
BENCHMARK(BM_Rk4Flow_Jacobian)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Rk4Flow_Sensitivities(benchmark::State& state) {
  const RffField field = SeedRffField();
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  const Eigen::MatrixXd x = UniformPoints(2, kNumPoints, 3);
  FlowRequest request;
  request.jacobian = true;
  request.parameter_sensitivities = true;
  FlowOutputs out;
  flow.Evaluate(field, x, request, &out);  // warm-up, see BM_Rk4Flow_Jacobian
  for (auto _ : state) {
    flow.Evaluate(field, x, request, &out);
    benchmark::DoNotOptimize(out.dJ_dtheta.data());
  }
  state.SetItemsProcessed(state.iterations() * kNumPoints);
}
BENCHMARK(BM_Rk4Flow_Sensitivities)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// z and dz/dW only (what R1-type residual Jacobians without J would need).
void BM_Rk4Flow_StateSensitivities(benchmark::State& state) {
  const RffField field = SeedRffField();
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  const Eigen::MatrixXd x = UniformPoints(2, kNumPoints, 3);
  FlowRequest request;
  request.jacobian = false;
  request.parameter_sensitivities = true;
  FlowOutputs out;
  flow.Evaluate(field, x, request, &out);  // warm-up, see BM_Rk4Flow_Jacobian
  for (auto _ : state) {
    flow.Evaluate(field, x, request, &out);
    benchmark::DoNotOptimize(out.dz_dtheta.data());
  }
  state.SetItemsProcessed(state.iterations() * kNumPoints);
}
BENCHMARK(BM_Rk4Flow_StateSensitivities)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Rk4Flow_Point(benchmark::State& state) {
  const RffField field = SeedRffField();
  const ExplicitRkFlow flow = SeedFlow(1);
  auto workspace = flow.NewPointWorkspace(field);
  const Eigen::MatrixXd x = UniformPoints(2, 64, 4);
  double z[2], J[4];
  int i = 0;
  for (auto _ : state) {
    flow.EvaluatePoint(field, x.col(i).data(), z, J, workspace);
    benchmark::DoNotOptimize(z);
    benchmark::DoNotOptimize(J);
    i = (i + 1) & 63;
  }
}
BENCHMARK(BM_Rk4Flow_Point)->Unit(benchmark::kMicrosecond);

void BM_Rk4Flow_InversePoint(benchmark::State& state) {
  const RffField field = SeedRffField();
  const ExplicitRkFlow flow = SeedFlow(1);
  auto workspace = flow.NewPointWorkspace(field);
  const Eigen::MatrixXd x = UniformPoints(2, 64, 4);
  FlowOutputs out;
  FlowRequest request;
  request.jacobian = false;
  flow.Evaluate(field, x, request, &out);
  double x_back[2];
  int i = 0;
  for (auto _ : state) {
    flow.InversePoint(field, out.z.col(i).data(), x_back, workspace);
    benchmark::DoNotOptimize(x_back);
    i = (i + 1) & 63;
  }
}
BENCHMARK(BM_Rk4Flow_InversePoint)->Unit(benchmark::kMicrosecond);

template <typename Field>
void RunAdjoint(benchmark::State& state, const Field& field) {
  const ExplicitRkFlow flow = SeedFlow(static_cast<int>(state.range(0)));
  const Eigen::MatrixXd x = UniformPoints(2, kNumPoints, 3);
  const Eigen::VectorXd zb = NormalVector(2 * kNumPoints, 1.0, 5);
  const Eigen::VectorXd Jb = NormalVector(4 * kNumPoints, 1.0, 6);
  const Eigen::Map<const Eigen::MatrixXd> z_bar(zb.data(), 2, kNumPoints);
  const Eigen::Map<const Eigen::MatrixXd> J_bar(Jb.data(), 4, kNumPoints);
  Eigen::VectorXd theta_bar;
  Eigen::MatrixXd x_bar;
  for (auto _ : state) {
    // The velocity loss f(x) = -J^-1 (d(x) - z*) needs both z_bar and J_bar.
    flow.Adjoint(field, x, z_bar, J_bar, &theta_bar, &x_bar);
    benchmark::DoNotOptimize(theta_bar.data());
  }
  state.SetItemsProcessed(state.iterations() * kNumPoints);
}

void BM_Rk4Flow_AdjointRff(benchmark::State& state) { RunAdjoint(state, SeedRffField()); }
BENCHMARK(BM_Rk4Flow_AdjointRff)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Rk4Flow_AdjointMlp(benchmark::State& state) {
#ifdef DIFFEOFLOW_HAVE_MLP_FIELD
  MlpField field({2, 50, 50, 2}, 7);
  state.SetLabel("MlpField [2,50,50,2]");
#else
  // Stand-in until problems/fields/mlp_field.hpp exists: tanh layer with P ~ 2800.
  testing::TanhTestField field(2, 560, 7, 0.1);
  state.SetLabel("stand-in TanhTestField m=560 (no MlpField yet)");
#endif
  RunAdjoint(state, field);
}
BENCHMARK(BM_Rk4Flow_AdjointMlp)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
