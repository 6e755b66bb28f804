// V + DV evaluation cost of the three generators at the seed's sizes, and
// the FastSinCos kernel behind RFF. Target (issue 3): one f(x) query with
// RFF m = 900 and RK4 K = 4 in < 20 us, i.e. ~1.1 us per V + DV evaluation.
//   ./fields_benchmark --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cmath>
#include <random>
#include <vector>

#include "problems/fields/fast_sincos.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow {
namespace {

Eigen::VectorXd RandomVector(int n, double scale, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, scale);
  Eigen::VectorXd x(n);
  for (int k = 0; k < n; ++k) x[k] = normal(rng);
  return x;
}

// Cycles through a few states in the data box so that no call is a repeat.
void EvaluateLoop(benchmark::State& state, const VectorField& field, bool jacobian,
                  bool hessian = false) {
  const int d = field.Dim();
  auto ws = field.NewWorkspace();
  const Eigen::MatrixXd points = 0.5 * Eigen::MatrixXd::Random(d, 64);
  Eigen::VectorXd v(d);
  Eigen::MatrixXd DV(d, d), D2V(d, d * d);
  int k = 0;
  for (auto _ : state) {
    field.Evaluate(points.col(k).data(), v.data(), jacobian ? DV.data() : nullptr,
                   hessian ? D2V.data() : nullptr, *ws);
    benchmark::DoNotOptimize(v.data());
    benchmark::DoNotOptimize(DV.data());
    benchmark::ClobberMemory();
    k = (k + 1) & 63;
  }
}

void BM_RffField_ValueAndJacobian(benchmark::State& state) {
  RffField field(2, static_cast<int>(state.range(0)), 60.0, 1);
  field.SetParameters(RandomVector(field.NumParameters(), 1.0, 2));
  EvaluateLoop(state, field, true);
}
BENCHMARK(BM_RffField_ValueAndJacobian)->Arg(900)->Arg(100)->Arg(3600);

void BM_RffField_Value(benchmark::State& state) {
  RffField field(2, 900, 60.0, 1);
  field.SetParameters(RandomVector(field.NumParameters(), 1.0, 2));
  EvaluateLoop(state, field, false);
}
BENCHMARK(BM_RffField_Value);

// V, DV, D2V through the generic LinearField path (Features + Eigen).
void BM_RffField_ValueJacobianHessian(benchmark::State& state) {
  RffField field(2, 900, 60.0, 1);
  field.SetParameters(RandomVector(field.NumParameters(), 1.0, 2));
  EvaluateLoop(state, field, true, true);
}
BENCHMARK(BM_RffField_ValueJacobianHessian);

// 16 V + DV evaluations: the field's share of one RK4 K = 4 f(x) query.
void BM_RffField_Rk4QueryShare(benchmark::State& state) {
  RffField field(2, 900, 60.0, 1);
  field.SetParameters(RandomVector(field.NumParameters(), 1.0, 2));
  auto ws = field.NewWorkspace();
  const Eigen::MatrixXd points = 0.5 * Eigen::MatrixXd::Random(2, 16);
  Eigen::Vector2d v;
  Eigen::Matrix2d DV;
  for (auto _ : state) {
    for (int k = 0; k < 16; ++k) {
      field.Evaluate(points.col(k).data(), v.data(), DV.data(), nullptr, *ws);
      benchmark::DoNotOptimize(v.data());
      benchmark::DoNotOptimize(DV.data());
    }
  }
}
BENCHMARK(BM_RffField_Rk4QueryShare);

void BM_IgkField_ValueAndJacobian(benchmark::State& state) {
  IgkField field(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 30, 60.0);
  field.SetParameters(RandomVector(field.NumParameters(), 1.0, 2));
  EvaluateLoop(state, field, true);
}
BENCHMARK(BM_IgkField_ValueAndJacobian);

void BM_MlpField_ValueAndJacobian(benchmark::State& state) {
  MlpField field(2, 1);
  EvaluateLoop(state, field, true);
}
BENCHMARK(BM_MlpField_ValueAndJacobian);

// One reverse sweep through V and DV (what Adam needs per point and stage).
void BM_MlpField_ParameterGradient(benchmark::State& state) {
  MlpField field(2, 1);
  auto ws = field.NewWorkspace();
  Eigen::VectorXd grad = Eigen::VectorXd::Zero(field.NumParameters());
  const Eigen::Vector2d s(0.1, -0.3), v_bar(1.0, 0.5);
  const Eigen::Vector4d DV_bar(0.3, -0.2, 0.1, 0.7);
  for (auto _ : state) {
    field.AccumulateParameterGradient(s.data(), v_bar.data(), DV_bar.data(), grad.data(), *ws);
    benchmark::DoNotOptimize(grad.data());
  }
}
BENCHMARK(BM_MlpField_ParameterGradient);

void SinCosArguments(int n, std::vector<double>* u) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> dist(-30.0, 30.0);
  u->resize(n);
  for (double& x : *u) x = dist(rng);
}

void BM_FastSincos(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  std::vector<double> u, s(n), c(n);
  SinCosArguments(n, &u);
  for (auto _ : state) {
    FastSinCos(u.data(), s.data(), c.data(), n);
    benchmark::DoNotOptimize(s.data());
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}
BENCHMARK(BM_FastSincos)->Arg(900);

// The libm baseline the fast kernel replaces.
void BM_StdSincos(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  std::vector<double> u, s(n), c(n);
  SinCosArguments(n, &u);
  for (auto _ : state) {
    for (int i = 0; i < n; ++i) {
      s[i] = std::sin(u[i]);
      c[i] = std::cos(u[i]);
    }
    benchmark::DoNotOptimize(s.data());
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * n);
}
BENCHMARK(BM_StdSincos)->Arg(900);

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
