#include "experiments/analysis/evaluation.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "integrators/base/errors.hpp"
#include "problems/model/learned_system.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {
namespace {

// RK4 on xdot = f(x) with kSubsteps steps per sample interval. Where J is
// singular f is undefined: the state is held there (the system stalls on
// the fold) and the failure recorded.
Eigen::MatrixXd IntegrateVelocity(LearnedSystem& system, const Eigen::VectorXd& x0,
                                  const Eigen::VectorXd& t, std::vector<std::string>* failures) {
  constexpr int kSubsteps = 10;
  const int d = system.Dim();
  Eigen::MatrixXd path(d, t.size());
  Eigen::VectorXd x = x0, k1(d), k2(d), k3(d), k4(d), s(d);
  path.col(0) = x;
  bool stalled = false;
  for (Eigen::Index j = 1; j < t.size(); ++j) {
    const double h = (t[j] - t[j - 1]) / kSubsteps;
    for (int step = 0; step < kSubsteps && !stalled; ++step) {
      try {
        system.Velocity(x.data(), k1.data());
        s = x + 0.5 * h * k1;
        system.Velocity(s.data(), k2.data());
        s = x + 0.5 * h * k2;
        system.Velocity(s.data(), k3.data());
        s = x + h * k3;
        system.Velocity(s.data(), k4.data());
        x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
      } catch (const NumericalError& error) {
        failures->push_back("integrated rollout stalled at t = " + std::to_string(t[j - 1]) +
                            ": " + error.what());
        stalled = true;
      }
    }
    path.col(j) = x;
  }
  return path;
}

double MeasureQueryMicroseconds(const Model& model, const Eigen::MatrixXd& points) {
  LearnedSystem system(CopyModel(model));
  const int d = system.Dim();
  Eigen::VectorXd f(d);
  double sink = 0.0;
  // At least 2000 queries and 0.2 s, so that one sample is not the clock's
  // resolution.
  long queries = 0;
  const auto start = std::chrono::steady_clock::now();
  double elapsed = 0.0;
  while (queries < 2000 || elapsed < 0.2) {
    for (Eigen::Index i = 0; i < points.cols(); ++i, ++queries) {
      try {
        system.Velocity(points.col(i).data(), f.data());
      } catch (const NumericalError&) {
        continue;  // a folded point: its cost is still a query's
      }
      sink += f[0];
    }
    elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  if (std::isnan(sink)) std::fprintf(stderr, " ");  // keeps the loop from being optimised away
  return 1e6 * elapsed / static_cast<double>(queries);
}

Reproduction Reproduce(const NaturalGradientSystem& system, const InverseMap& inverse,
                       LearnedSystem& point_system, const Eigen::VectorXd& x0, const Eigen::VectorXd& t) {
  Reproduction reproduction;
  try {
    reproduction.path = system.Rollout(x0, t, inverse);
    reproduction.method = "closed-form";
  } catch (const NumericalError&) {
    // Newton on d(x) = w did not converge (typically where the map folds
    // and d^-1 is not single-valued): follow f instead.
    reproduction.path = IntegrateVelocity(point_system, x0, t, &reproduction.failures);
    reproduction.method = "integrated";
  }
  return reproduction;
}

}  // namespace

Reproduction ReproduceFrom(const Model& model, const Eigen::VectorXd& x0, const Eigen::VectorXd& t) {
  if (x0.size() != model.goal.size()) {
    throw InputError("the start point has " + std::to_string(x0.size()) + " coordinates; the model has d = " +
                     std::to_string(model.goal.size()));
  }
  const std::unique_ptr<Flow> flow = MakeFlow(model.flow, 1);
  const NaturalGradientSystem system(*model.field, *flow, model.goal, model.latent);
  const InverseMap inverse = [&](const Eigen::MatrixXd& z) { return flow->Inverse(*model.field, z); };
  LearnedSystem point_system(CopyModel(model));
  return Reproduce(system, inverse, point_system, x0, t);
}

Model CopyModel(const Model& model) { return Model::FromJson(model.ToJson(), "model"); }

EvaluationReport EvaluateModel(const Model& model, const DemonstrationSet& demos, int num_threads) {
  if (model.goal.size() != demos.Dim()) {
    throw InputError("the model has dimension d = " + std::to_string(model.goal.size()) +
                     " but the demonstrations of '" + demos.shape + "' (" + demos.source +
                     ") have d = " + std::to_string(demos.Dim()));
  }
  EvaluationReport report;
  const std::unique_ptr<Flow> flow = MakeFlow(model.flow, num_threads);
  const NaturalGradientSystem system(*model.field, *flow, model.goal, model.latent);
  const InverseMap inverse = [&](const Eigen::MatrixXd& z) { return flow->Inverse(*model.field, z); };
  LearnedSystem point_system(CopyModel(model));
  for (size_t k = 0; k < demos.demos.size(); ++k) {
    const Demonstration& demo = demos.demos[k];
    Reproduction reproduction = Reproduce(system, inverse, point_system, demo.x.col(0), demo.t);
    report.per_demo.push_back(ComputeDemoMetrics(demo.x, reproduction.path, demos.goal));
    report.rollouts.push_back(std::move(reproduction.path));
    report.rollout_methods.push_back(reproduction.method);
    report.failures.insert(report.failures.end(), reproduction.failures.begin(),
                           reproduction.failures.end());
  }
  report.mean = MeanMetrics(report.per_demo);
  const Eigen::MatrixXd x = demos.StackedPositions();
  try {
    const Eigen::MatrixXd x_dot = demos.StackedVelocities();
    const Eigen::MatrixXd f = system.Velocity(x);
    report.velocity_rmse = VelocityRmse(x_dot, f);
    report.speed_ratio = f.colwise().norm().maxCoeff() / x_dot.colwise().norm().maxCoeff();
  } catch (const NumericalError& error) {
    report.velocity_rmse = std::numeric_limits<double>::quiet_NaN();
    report.speed_ratio = std::numeric_limits<double>::quiet_NaN();
    report.failures.push_back(std::string("velocity on the training points: ") + error.what());
  }
  report.query_microseconds = MeasureQueryMicroseconds(model, x);
  return report;
}

nlohmann::json ToJson(const EvaluationReport& report) {
  nlohmann::json out;
  out["per_demo"] = report.per_demo;
  out["mean"] = report.mean;
  out["velocity_rmse"] = std::isfinite(report.velocity_rmse) ? nlohmann::json(report.velocity_rmse)
                                                             : nlohmann::json(nullptr);
  out["speed_ratio"] = std::isfinite(report.speed_ratio) ? nlohmann::json(report.speed_ratio)
                                                         : nlohmann::json(nullptr);
  out["query_microseconds"] = report.query_microseconds;
  out["rollout_methods"] = report.rollout_methods;
  out["failures"] = report.failures;
  return out;
}

std::string FormatRolloutsCsv(const EvaluationReport& report, const DemonstrationSet& demos) {
  std::ostringstream csv;
  const int d = demos.Dim();
  csv << "demo,index,t";
  for (int c = 0; c < d; ++c) csv << ",x" << (c + 1);
  csv << "\n";
  char number[32];
  for (size_t k = 0; k < report.rollouts.size(); ++k) {
    const Eigen::MatrixXd& path = report.rollouts[k];
    for (Eigen::Index j = 0; j < path.cols(); ++j) {
      std::snprintf(number, sizeof(number), "%.17g", demos.demos[k].t[j]);
      csv << k << "," << j << "," << number;
      for (int c = 0; c < d; ++c) {
        std::snprintf(number, sizeof(number), "%.17g", path(c, j));
        csv << "," << number;
      }
      csv << "\n";
    }
  }
  return csv.str();
}

std::string FormatMetricsTable(const EvaluationReport& report) {
  std::ostringstream table;
  char line[160];
  std::snprintf(line, sizeof(line), "%-6s %12s %12s %14s %12s %12s\n", "demo", "rmse", "dtw",
                "dtw/length", "sea", "final_dist");
  table << line;
  auto row = [&](const std::string& name, const DemoMetrics& m) {
    std::snprintf(line, sizeof(line), "%-6s %12.6g %12.6g %14.6g %12.6g %12.6g\n", name.c_str(),
                  m.rmse, m.dtw, m.dtw_per_length, m.swept_error_area, m.final_distance);
    table << line;
  };
  for (size_t k = 0; k < report.per_demo.size(); ++k) row(std::to_string(k), report.per_demo[k]);
  row("mean", report.mean);
  std::snprintf(line, sizeof(line), "velocity RMSE on the training points: %.6g\n",
                report.velocity_rmse);
  table << line;
  std::snprintf(line, sizeof(line),
                "largest |f(x)| on the training points / largest demonstrated speed: %.4g\n",
                report.speed_ratio);
  table << line;
  std::snprintf(line, sizeof(line), "f(x) query: %.3g us (one thread)\n", report.query_microseconds);
  table << line;
  for (size_t k = 0; k < report.rollout_methods.size(); ++k) {
    if (report.rollout_methods[k] != "closed-form") {
      table << "demo " << k << ": d^-1 (Newton) did not converge, rollout integrated from f\n";
    }
  }
  for (const auto& failure : report.failures) table << failure << "\n";
  return table.str();
}

}  // namespace diffeoflow
