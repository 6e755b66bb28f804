// One f(x) query of a fitted model, as a controller makes it: RFF m = 900,
// l = 60, RK4 K = 4, T = 2, one thread (LearnedSystem, allocation-free).
#include <benchmark/benchmark.h>

#include <random>

#include "problems/model/learned_system.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow {
namespace {

Model SeedSizedModel(const std::string& integrator, int steps) {
  Model model;
  model.shape = "benchmark";
  auto field = std::make_unique<RffField>(2, 900, 60.0, 1);
  // Weights of the size an LM fit produces (|W| ~ 0.03): folds nowhere near
  // the query points, so every query takes the regular path.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 0.03);
  Eigen::VectorXd theta(field->NumParameters());
  for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = normal(rng);
  field->SetParameters(theta);
  model.field = std::move(field);
  model.flow.integrator = FromString<Integrator>(integrator);
  model.flow.steps = steps;
  model.flow.horizon = 2.0;
  model.latent = LatentDynamics(2);
  model.goal = Eigen::Vector2d::Zero();
  model.normalisation.min = Eigen::Vector2d::Constant(-1.0);
  model.normalisation.max = Eigen::Vector2d::Constant(1.0);
  return model;
}

void BM_LearnedSystem_Velocity(benchmark::State& state) {
  LearnedSystem system(SeedSizedModel("rk4", static_cast<int>(state.range(0))));
  double x[2] = {0.21, -0.13}, f[2];
  for (auto _ : state) {
    system.Velocity(x, f);
    benchmark::DoNotOptimize(f);
    x[0] += 1e-9;  // a new state each query
  }
}
BENCHMARK(BM_LearnedSystem_Velocity)->Arg(4)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
