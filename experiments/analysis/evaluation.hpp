#pragma once
// The evaluation of docs/design.md §6.4 for one model on its shape's demonstrations.
//
// Per demo: the closed-form rollout
//   x_hat(t) = d^-1( z* + exp(-A t) (d(x_0) - z*) )
// from the demo's first point at the demo's time stamps (or, where d^-1
// fails because the map folds, xdot = f(x) integrated by RK4), then RMSE, DTW
// (and per length), swept error area and final distance (metrics.hpp), in
// normalised coordinates; their means over the demos. Also the velocity RMSE
// on the training points and the time of one f(x) query (LearnedSystem, one
// thread, the mean over many queries at the training points).
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "experiments/analysis/metrics.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/model/model.hpp"

namespace diffeoflow {

struct EvaluationReport {
  std::vector<DemoMetrics> per_demo;
  DemoMetrics mean;
  double velocity_rmse = 0.0;
  // max_i |f(x_i)| / max_i |xdot_i| over the training points: above 1, the
  // field commands speeds the demonstrations never showed (a controller
  // would execute them). NaN when f is undefined at a training point.
  double speed_ratio = 0.0;
  double query_microseconds = 0.0;
  std::vector<Eigen::MatrixXd> rollouts;  // d x n per demo
  // Per demo, "closed-form", or "integrated" where d^-1 failed (the map
  // folds) and the rollout followed f by RK4 with 10 substeps per sample.
  std::vector<std::string> rollout_methods;
  // What went wrong on the way (a rollout stalled on a fold, f undefined on
  // a training point), one line each.
  std::vector<std::string> failures;
};

// The reproduction of a motion from x0 at the times t (non-decreasing,
// >= 0): the closed-form rollout above, or where d^-1 fails the RK4
// integration of f.
struct Reproduction {
  Eigen::MatrixXd path;               // d x t.size()
  std::string method;                 // "closed-form" | "integrated"
  std::vector<std::string> failures;  // where an integrated rollout stalled
};
Reproduction ReproduceFrom(const Model& model, const Eigen::VectorXd& x0, const Eigen::VectorXd& t);

EvaluationReport EvaluateModel(const Model& model, const DemonstrationSet& demos, int num_threads);

nlohmann::json ToJson(const EvaluationReport& report);
// "demo,index,t,x1,x2": one row per rollout sample, %.17g.
std::string FormatRolloutsCsv(const EvaluationReport& report, const DemonstrationSet& demos);
// A small human-readable table: one row per demo and the mean.
std::string FormatMetricsTable(const EvaluationReport& report);

// A deep copy of a model (through its JSON form, so nothing is left out).
Model CopyModel(const Model& model);

}  // namespace diffeoflow
