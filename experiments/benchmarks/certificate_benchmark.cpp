// The grid check of the stability certificate (experiments/analysis/certificate.hpp,
// section 3) with the two rollout methods, on the seed's field size: RFF
// m = 900, l = 60 (seed 7), W ~ N(0, 0.03^2) (mt19937 seed 3), RK4 K = 4,
// T = 2, A = I, goal (0.1, -0.1), 2 threads, the default options otherwise
// (box 3 x [-0.5, 0.5]^2, horizon 20, early stop at 1e-3) on a 21 x 21 grid.
//
//   BM_Certify/continuation   Newton continuation on d(x) = z(t)
//   BM_Certify/rk4            RK4 on f with dt = 0.02 (the former method)
// Counter: d(x) queries per rollout.
// Target (issue 7): the default 41 x 41 check of a fitted LASA Angle model
// (RFF m = 900, RK4 K = 4, T = 2) inside fit and eval, < 10 s on 2 cores;
// measured with the CLI (diffeoflow certify), see the report of that issue.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <random>

#include "experiments/analysis/certificate.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow {
namespace {

Model MakeModel() {
  Model model;
  model.shape = "benchmark";
  auto field = std::make_unique<RffField>(2, 900, 60.0, 7);
  std::mt19937 rng(3);
  std::normal_distribution<double> weight(0.0, 0.03);
  Eigen::VectorXd theta(field->NumParameters());
  for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = weight(rng);
  field->SetParameters(theta);
  model.field = std::move(field);
  model.flow.integrator = Integrator::kRk4;
  model.flow.steps = 4;
  model.flow.horizon = 2.0;
  model.latent = LatentDynamics(2);
  model.goal = Eigen::Vector2d(0.1, -0.1);
  model.normalisation.min = Eigen::Vector2d(-1.0, -1.0);
  model.normalisation.max = Eigen::Vector2d(1.0, 1.0);
  return model;
}

void BM_Certify(benchmark::State& state, const char* method) {
  const Model model = MakeModel();
  CertificateOptions options;
  options.resolution = 21;
  options.threads = 2;
  options.rollout = FromString<RolloutMethod>(method);
  Certificate certificate;
  for (auto _ : state) {
    certificate = CertifyModel(model, options);
    benchmark::DoNotOptimize(certificate.min_det_J);
  }
  state.counters["queries_per_rollout"] =
      static_cast<double>(certificate.rollout_evaluations) / certificate.grid_points;
  state.counters["fraction_reaching"] = certificate.fraction_reaching_goal;
  state.SetLabel(ToString(certificate.verdict));
}

BENCHMARK_CAPTURE(BM_Certify, continuation, "continuation")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Certify, rk4, "rk4")->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace diffeoflow

BENCHMARK_MAIN();
