#include "experiments/fitting/fit_pipeline.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <tuple>
#include <vector>

#include "experiments/analysis/evaluation.hpp"
#include "experiments/fitting/provenance.hpp"
#include "integrators/base/errors.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/data/demonstration_file.hpp"
#include "problems/losses/demonstration_fit_problem.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"
#include "problems/data/shape_catalog.hpp"
#include "problems/data/start_augmentation.hpp"
#include "problems/size_limits.hpp"
#include "solvers/ridge_solver.hpp"
#include "solvers/solver.hpp"

namespace diffeoflow {
namespace {

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Tells the observer that a stage starts; throws FitStopped when it says stop.
void ReportStage(const FitObserver& observer, const char* stage) {
  if (observer && !observer(FitProgress{stage, SolverIterationLog{}})) {
    throw FitStopped("the fit was stopped by the caller");
  }
}

std::optional<std::string> DataDir(const FitConfig& config) {
  if (config.data_dir.empty()) return std::nullopt;
  return config.data_dir;
}

LinearField* AsLinear(VectorField* field) { return dynamic_cast<LinearField*>(field); }

SolverSummary RidgeSolve(const FitConfig& config, const DemonstrationSet& demos, LinearField* field,
                         LatentDynamics* latent) {
  LatentEulerData data;
  data.x = demos.StackedPositions();
  data.xdot = demos.StackedVelocities();
  data.goal = demos.goal;
  data.h = config.horizon;
  data.lambda = config.ridge_lambda;
  const CollocationOptions& collocation = config.collocation;
  if (collocation.HasSmoothness()) {
    // The smoothness term in the ridge's penalty form, with the same scale
    // c = N / n as in DemonstrationFitProblem.
    const Eigen::MatrixXd points = CollocationPoints(demos.Dim(), collocation);
    const double c = static_cast<double>(data.x.cols()) / static_cast<double>(points.cols());
    if (collocation.dv_weight > 0.0) {
      data.penalties.push_back({FeatureDerivativeRows(*field, points), collocation.dv_weight * c});
    }
    if (collocation.v_weight > 0.0) {
      data.penalties.push_back({FeatureValueRows(*field, points), collocation.v_weight * c});
    }
  }
  RidgeOptions options;
  options.num_threads = config.threads;
  options.learn_latent_matrix = config.LearnA();
  Eigen::MatrixXd A = latent->A();
  SolverSummary summary = SolveRidge(data, options, field, &A);
  if (config.LearnA()) {
    // Store the learned A as L L^T + eps I with eps below the ridge's
    // eigenvalue floor, so that A - eps I is positive definite.
    const double eps = 0.5 * options.latent_min_eigenvalue;
    const Eigen::MatrixXd shifted = A - eps * Eigen::MatrixXd::Identity(A.rows(), A.cols());
    *latent = LatentDynamics(Eigen::MatrixXd(shifted.llt().matrixL()), eps);
  }
  return summary;
}

// Runs the configured solver from the model's current parameters (the ridge
// closed form ignores them).
SolverSummary SolveFromCurrent(const FitConfig& config, const DemonstrationSet& demos,
                               const Eigen::MatrixXd& extra_barrier_points, Model* model,
                               const FitObserver& observer) {
  ReportStage(observer, "solver");
  if (config.solver == SolverType::kRidge) {
    return RidgeSolve(config, demos, AsLinear(model->field.get()), &model->latent);
  }
  SolverOptions options;
  options.type = config.solver;
  options.levenberg_marquardt.max_iterations = config.Iterations();
  options.levenberg_marquardt.linear_solver = config.linear_solver;
  options.levenberg_marquardt.dense_linear_algebra = config.dense_linear_algebra;
  options.levenberg_marquardt.initial_trust_region_radius = config.initial_trust_region_radius;
  options.levenberg_marquardt.num_threads = config.threads;
  options.adam.epochs = config.epochs;
  options.adam.learning_rate = config.learning_rate;
  options.adam.batch_blocks = config.batch_blocks;
  options.adam.seed = config.seed;
  options.adam.log_every = std::max(1, config.epochs / 100);
  bool stopped = false;
  if (observer) {
    const IterationObserver on_iteration = [&](const SolverIterationLog& entry) {
      stopped = !observer(FitProgress{"solver", entry});
      return !stopped;
    };
    options.levenberg_marquardt.on_iteration = on_iteration;
    options.adam.on_iteration = on_iteration;
  }
  // LM evaluates residual blocks on its own threads; Adam sums the
  // gradient block after block, so there the flow threads over points.
  const int flow_threads = options.type == SolverType::kAdam ? config.threads : 1;
  const std::unique_ptr<Flow> flow = MakeFlow(model->flow, flow_threads);
  DemonstrationFitOptions problem_options;
  problem_options.loss = config.loss;
  problem_options.trajectory_weight = config.TrajectoryWeight();
  problem_options.goal_weight = config.GoalWeight();
  problem_options.tikhonov = config.Tikhonov();
  problem_options.collocation = config.collocation;
  problem_options.collocation.seed = config.seed;
  problem_options.extra_barrier_points = extra_barrier_points;
  const DemonstrationFitProblem problem(demos, *model->field, *flow, model->latent,
                                        problem_options);
  Eigen::VectorXd theta = problem.InitialParameters();
  SolverSummary summary = Solve(problem, options, &theta);
  if (stopped) throw FitStopped("the fit was stopped by the caller");
  model->field->SetParameters(theta.head(problem.NumFieldParameters()));
  model->latent.SetParameters(theta.tail(model->latent.NumParameters()));
  // The model without the rate is then the same system, and the one a model
  // file (and so the certificate's copy of the model) can hold once c has
  // underflowed to 0; later solves start from it.
  if (model->latent.RateIsInert()) model->latent.DisableRate();
  return summary;
}

// steps_rule = bound: K grows to the smallest value whose analytic step
// bound certifies the fitted field, and the field is refitted from where it
// is, since the fit depends on K; a refit changes the field and so the
// bound, hence the loop. K never decreases, so the rule cannot cycle.
void ApplyStepsRule(const FitConfig& config, const DemonstrationSet& demos, FitOutcome* outcome,
                    const FitObserver& observer) {
  constexpr int kMaxRefits = 3;
  Model& model = outcome->model;
  nlohmann::json log = nlohmann::json::array();
  for (int refit = 0;; ++refit) {
    const std::optional<int> smallest =
        SmallestCertifiedSteps(*model.field, *FixedStepScheme(config.integrator), config.horizon,
                               config.max_steps);
    log.push_back({{"steps", model.flow.steps},
                   {"smallest_certified_steps", smallest ? nlohmann::json(*smallest) : nullptr}});
    if (!smallest) {
      outcome->steps_rule_message = "no K <= max_steps = " + std::to_string(config.max_steps) +
                                    " is certified by the step bound; kept K = " +
                                    std::to_string(model.flow.steps);
      break;
    }
    if (*smallest <= model.flow.steps) {
      outcome->steps_rule_message = "K = " + std::to_string(model.flow.steps) +
                                    " is certified by the step bound (the smallest such K is " +
                                    std::to_string(*smallest) + ")";
      break;
    }
    if (refit == kMaxRefits) {
      outcome->steps_rule_message = "the step bound still asks for K = " +
                                    std::to_string(*smallest) + " after " +
                                    std::to_string(kMaxRefits) + " refits; kept K = " +
                                    std::to_string(model.flow.steps);
      break;
    }
    model.flow.steps = *smallest;
    outcome->summary = SolveFromCurrent(config, demos, outcome->barrier_points_added, &model, observer);
    outcome->stage_seconds.AddSolve(outcome->summary);
    if (!outcome->summary.IsSolutionUsable()) break;
  }
  outcome->steps_rule_log = log;
}

// The certificate of a fit, as barrier refinement checks it and as the fit
// reports it.
CertificateOptions FitCertificateOptions(const FitConfig& config) {
  CertificateOptions options;
  options.resolution = config.certify_resolution;
  options.threads = config.threads;
  return options;
}

// One check of barrier refinement: det J on the check grid and the
// certificate's rollouts.
struct RefinementCheck {
  double min_det = 0.0;                    // on the check grid (NaN counts as -inf)
  std::vector<std::pair<double, int>> below_floor;  // (det J, check point), lowest first
  int folded = 0;                          // check points with det J <= 0
  Certificate certificate;

  int Failures() const {
    return folded + certificate.grid_points -
           static_cast<int>(std::lround(certificate.fraction_reaching_goal * certificate.grid_points));
  }
  bool Passes() const { return min_det > 0.0 && certificate.verdict != Verdict::kViolated; }
};

// Greedy thinning in order: a point is kept unless it lies within radius of
// one kept before it (the rollouts that get stuck on one fold end together).
Eigen::MatrixXd ThinPoints(const Eigen::MatrixXd& points, double radius, int max_points) {
  std::vector<Eigen::Index> kept;
  for (Eigen::Index p = 0; p < points.cols() && static_cast<int>(kept.size()) < max_points; ++p) {
    bool near = false;
    for (Eigen::Index k : kept) near = near || (points.col(p) - points.col(k)).norm() <= radius;
    if (!near) kept.push_back(p);
  }
  Eigen::MatrixXd thinned(points.rows(), static_cast<Eigen::Index>(kept.size()));
  for (size_t i = 0; i < kept.size(); ++i) thinned.col(static_cast<Eigen::Index>(i)) = points.col(kept[i]);
  return thinned;
}

}  // namespace

// Why a check both ways: the barrier only sees its points, and a map pushed
// above det_floor there can still fold between them (the check grid, 81 x 81
// by default, contains the certificate's 41 x 41 grid); and a map with
// det J > 0 on every grid point can still fold between them or off the box,
// where the certificate's rollouts get stuck. A stuck rollout ends at the
// fold, so its end point is where the barrier must act. A refit can also
// fold the map where the barrier has no points, so a round that does not
// improve the check is undone (the cases: results/invertibility_k8).
void RefineBarrier(const FitConfig& config, const DemonstrationSet& demos, FitOutcome* outcome,
                   const FitObserver& observer) {
  constexpr int kMaxPointsPerRound = 256;
  Model& model = outcome->model;
  const int d = demos.Dim();
  CollocationOptions grid = config.collocation;
  grid.layout = CollocationLayout::kGrid;
  grid.points_per_dim = config.barrier_check_points;
  const Eigen::MatrixXd points = CollocationPoints(d, grid);
  const double spacing = config.collocation.box_scale / (config.barrier_check_points - 1);
  const std::unique_ptr<Flow> flow = MakeFlow(model.flow, config.threads);
  const CertificateOptions certificate_options = FitCertificateOptions(config);
  auto check = [&] {
    ReportStage(observer, "checks");
    const auto start = std::chrono::steady_clock::now();
    RefinementCheck result;
    FlowOutputs out;
    flow->Evaluate(*model.field, points, FlowRequest{}, &out);
    result.min_det = std::numeric_limits<double>::infinity();
    for (int k = 0; k < points.cols(); ++k) {
      const double det = Eigen::Map<const Eigen::MatrixXd>(out.J.col(k).data(), d, d).determinant();
      const double value = std::isnan(det) ? -std::numeric_limits<double>::infinity() : det;
      result.min_det = std::min(result.min_det, value);
      if (!(value > 0.0)) ++result.folded;
      if (!(value >= config.collocation.det_floor)) result.below_floor.push_back({value, k});
    }
    std::sort(result.below_floor.begin(), result.below_floor.end(), [](const auto& a, const auto& b) {
      return std::tie(a.first, a.second) < std::tie(b.first, b.second);
    });
    result.certificate = CertifyModel(model, certificate_options);
    outcome->stage_seconds.checks += SecondsSince(start);
    return result;
  };
  nlohmann::json log = nlohmann::json::array();
  Eigen::MatrixXd& added = outcome->barrier_points_added;
  RefinementCheck current = check();
  for (int round = 1;; ++round) {
    nlohmann::json entry = {{"round", round},
                            {"check_points", points.cols()},
                            {"below_floor", current.below_floor.size()},
                            {"min_det_J", current.min_det},
                            {"failed_rollouts", current.certificate.failed_rollout_ends.cols()},
                            {"verdict", ToString(current.certificate.verdict)}};
    if (current.Passes() || round > config.barrier_rounds) {
      log.push_back(entry);
      break;
    }
    const int n_grid = std::min<int>(static_cast<int>(current.below_floor.size()), kMaxPointsPerRound);
    const Eigen::MatrixXd rollout_ends =
        ThinPoints(current.certificate.failed_rollout_ends, 0.5 * spacing, kMaxPointsPerRound);
    const Eigen::Index old_count = added.cols();
    added.conservativeResize(d, old_count + n_grid + rollout_ends.cols());
    for (int i = 0; i < n_grid; ++i) added.col(old_count + i) = points.col(current.below_floor[i].second);
    added.rightCols(rollout_ends.cols()) = rollout_ends;
    entry["added"] = n_grid + rollout_ends.cols();
    const Eigen::VectorXd field_before = model.field->Parameters();
    const LatentDynamics latent_before = model.latent;  // the refit may drop an inert rate
    const SolverSummary summary_before = outcome->summary;
    outcome->summary = SolveFromCurrent(config, demos, added, &model, observer);
    outcome->stage_seconds.AddSolve(outcome->summary);
    entry["final_cost"] = outcome->summary.final_cost;
    entry["solver_seconds"] = outcome->summary.wall_time_seconds;
    std::optional<RefinementCheck> next;
    if (outcome->summary.IsSolutionUsable()) next = check();
    // A round is kept only if it improves the check: fewer failures, or as
    // many with a higher min det J. A refit that leaves the check as it was
    // (LM stuck where it started) would otherwise repeat with the same
    // points until the rounds run out.
    if (!next || next->Failures() > current.Failures() ||
        (next->Failures() == current.Failures() && !(next->min_det > current.min_det))) {
      entry["rejected"] =
          next ? "the refit left " + std::to_string(next->Failures()) + " failures (min det J " +
                     std::to_string(next->min_det) + ") against " +
                     std::to_string(current.Failures()) + "; the round's parameters were discarded"
               : "the refit failed: " + outcome->summary.BriefReport();
      model.field->SetParameters(field_before);
      model.latent = latent_before;
      outcome->summary = summary_before;
      added.conservativeResize(d, old_count);
      log.push_back(entry);
      break;
    }
    current = std::move(*next);
    log.push_back(entry);
  }
  outcome->barrier_refinement_log = log;
  outcome->certificate = std::move(current.certificate);
}

void FitStageSeconds::AddSolve(const SolverSummary& summary) {
  solver += summary.wall_time_seconds;
  if (std::isfinite(summary.evaluation_seconds)) solver_evaluation += summary.evaluation_seconds;
  if (std::isfinite(summary.linear_solver_seconds)) solver_linear += summary.linear_solver_seconds;
}

nlohmann::json FitStageSeconds::ToJson() const {
  return {{"warm_start", warm_start},     {"solver", solver},
          {"solver_evaluation", solver_evaluation}, {"solver_linear", solver_linear},
          {"checks", checks},             {"certificate", certificate}};
}

std::unique_ptr<VectorField> MakeField(const FitConfig& config, const DemonstrationSet& demos) {
  const int d = demos.Dim();
  switch (config.field) {
    case FieldType::kRff:
      return std::make_unique<RffField>(d, config.Features(), config.Width(), config.seed,
                                        config.rff_frequencies);
    case FieldType::kIgk: {
      const Eigen::MatrixXd x = demos.StackedPositions();
      const int per_dim = std::max(
          1, static_cast<int>(std::lround(std::pow(static_cast<double>(config.Features()), 1.0 / d))));
      return std::make_unique<IgkField>(x.rowwise().minCoeff(), x.rowwise().maxCoeff(), per_dim,
                                        config.Width(), config.igk_margin);
    }
    case FieldType::kMlp: {
      std::vector<int> layers = {d};
      layers.insert(layers.end(), config.mlp_hidden.begin(), config.mlp_hidden.end());
      layers.push_back(d);
      return std::make_unique<MlpField>(layers, config.seed);
    }
  }
  throw InputError("unknown field type");
}

namespace {

// Fits without each demonstration in turn and scores the rollout from its
// start against it.
nlohmann::json LeaveOneOut(const FitConfig& config, const DemonstrationSet& demos,
                           const FitObserver& observer) {
  if (demos.demos.size() < 2) {
    throw InputError("holdout = leave_one_out needs at least 2 demonstrations (shape '" +
                     demos.shape + "' has " + std::to_string(demos.demos.size()) + ")");
  }
  FitConfig held_out_config = config;
  held_out_config.holdout = Holdout::kNone;
  nlohmann::json per_demo = nlohmann::json::array();
  std::vector<DemoMetrics> metrics;
  for (size_t left_out = 0; left_out < demos.demos.size(); ++left_out) {
    DemonstrationSet training = demos;
    training.demos.erase(training.demos.begin() + static_cast<std::ptrdiff_t>(left_out));
    ReportStage(observer, "holdout");
    const FitOutcome fit = RunFit(held_out_config, training, observer);
    nlohmann::json entry = {{"demo", left_out},
                            {"fit_termination", ToString(fit.summary.termination_type)},
                            {"verdict", fit.certificate ? ToString(fit.certificate->verdict) : "none"}};
    if (!fit.summary.IsSolutionUsable()) {
      throw NumericalError("holdout: the fit without demo " + std::to_string(left_out) +
                           " failed: " + fit.summary.BriefReport());
    }
    DemonstrationSet test = demos;
    test.demos = {demos.demos[left_out]};
    const EvaluationReport report = EvaluateModel(fit.model, test, config.threads);
    entry["metrics"] = report.mean;
    metrics.push_back(report.mean);
    per_demo.push_back(entry);
  }
  return {{"per_demo", per_demo}, {"mean", MeanMetrics(metrics)}};
}

// The learned rate starts at s = 2 on the goal, over a latent radius of a
// twentieth of the demos' mean latent distance from it at their starts: the
// demonstrations speed up their approach over about the last twentieth of
// their way (results/accuracy, the section on the final distance), and the
// fit moves c and rho from there.
void EnableLatentRate(const DemonstrationSet& demos, Model* model) {
  const int d = demos.Dim();
  const int n = static_cast<int>(demos.demos.size());
  Eigen::MatrixXd points(d, n + 1);
  for (int k = 0; k < n; ++k) points.col(k) = demos.demos[static_cast<size_t>(k)].x.col(0);
  points.col(n) = model->goal;
  FlowRequest request;
  request.jacobian = false;
  FlowOutputs out;
  MakeFlow(model->flow, 1)->Evaluate(*model->field, points, request, &out);
  double distance = 0.0;
  for (int k = 0; k < n; ++k) distance += (out.z.col(k) - out.z.col(n)).norm() / n;
  if (!(distance > 0.0) || !std::isfinite(distance)) {
    throw NumericalError("latent_rate = learned: the demos' starts map onto the goal (mean latent distance " +
                         std::to_string(distance) + ")");
  }
  model->latent.EnableRate(1.0, distance / 20.0);
}

// The grids are per_dim^d points: a size that was harmless at d = 2 can be
// out of reach at d = 3 or 4, so each is checked against the data's d,
// naming the key, before anything is allocated.
void CheckGridSizes(const FitConfig& config, int d) {
  const bool refinement =
      config.solver != SolverType::kRidge && config.collocation.HasBarrier() && config.barrier_rounds > 0;
  const bool collocation = config.collocation.HasSmoothness() || config.collocation.HasBarrier();
  for (const auto& [key, per_dim, used] :
       {std::tuple<const char*, int, bool>{"collocation_points", config.collocation.points_per_dim, collocation},
        {"barrier_check_points", config.barrier_check_points, refinement},
        {"certify_resolution", config.certify_resolution, config.certify}}) {
    if (!used) continue;
    const double total = std::pow(static_cast<double>(per_dim), d);
    if (total > kMaxCertificateGridPoints) {
      const int largest = static_cast<int>(std::floor(std::pow(kMaxCertificateGridPoints, 1.0 / d) + 1e-9));
      throw InputError("key '" + std::string(key) + "': " + std::to_string(per_dim) + "^" + std::to_string(d) +
                       " grid points for d = " + std::to_string(d) + ", more than the limit of " +
                       std::to_string(static_cast<long long>(kMaxCertificateGridPoints)) + "; set " + key +
                       " <= " + std::to_string(largest));
    }
  }
}

// The demos with config.start_augmentation shifted copies of each; none when 0.
std::optional<DemonstrationSet> StartAugmented(const FitConfig& config, const DemonstrationSet& demos) {
  if (config.start_augmentation == 0) return std::nullopt;
  if (demos.demos.size() < 2) {
    throw InputError("key 'start_augmentation': the shifts scale with the spread of the demos' starts, "
                     "which needs at least 2 demonstrations ('" + demos.shape + "' has " +
                     std::to_string(demos.demos.size()) + ")");
  }
  return AugmentStarts(demos, config.start_augmentation, config.start_augmentation_scale,
                       config.start_augmentation_stride, config.seed);
}

}  // namespace

FitOutcome RunFit(const FitConfig& config, const FitObserver& observer) {
  config.Validate();
  if (!config.demos.empty()) {
    return RunFit(config, LoadDemonstrationFile(config.demos, config.demos_options), observer);
  }
  return RunFit(config, LoadShape(config.shape, DataDir(config), config.lasa_options), observer);
}

FitOutcome RunFit(const FitConfig& config, DemonstrationSet demonstrations, const FitObserver& observer) {
  config.Validate();
  CheckGridSizes(config, demonstrations.Dim());
  const auto start = std::chrono::steady_clock::now();
  FitOutcome outcome;
  outcome.demonstrations = std::move(demonstrations);
  // What the fit sees: the demos and their shifted copies; what is recorded
  // and scored: the demos.
  const std::optional<DemonstrationSet> augmented = StartAugmented(config, outcome.demonstrations);
  const DemonstrationSet& demos = augmented ? *augmented : outcome.demonstrations;
  const int d = demos.Dim();

  Model& model = outcome.model;
  model.shape = demos.shape;
  model.field = MakeField(config, demos);
  model.flow.integrator = config.integrator;
  model.flow.steps = config.steps;
  model.flow.horizon = config.horizon;
  model.flow.rtol = config.rtol;
  model.flow.atol = config.atol;
  model.latent = config.LearnA() ? LatentDynamics(Eigen::MatrixXd::Identity(d, d), 1e-3)
                                : LatentDynamics(d);
  model.goal = demos.goal;
  model.normalisation = demos.normalisation;

  if (config.solver != SolverType::kRidge && config.warm_start == "ridge") {
    if (LinearField* linear = AsLinear(model.field.get())) {
      ReportStage(observer, "warm_start");
      outcome.warm_start = RidgeSolve(config, demos, linear, &model.latent);
      outcome.stage_seconds.warm_start = outcome.warm_start->wall_time_seconds;
      // LM from a failed ridge solve starts from whatever it left (zeros or
      // non-finite weights) and can end at a map that certifies trivially.
      if (!outcome.warm_start->IsSolutionUsable()) {
        throw NumericalError("the ridge warm start failed (" + outcome.warm_start->BriefReport() +
                             "); no model written");
      }
    }
  } else if (config.solver != SolverType::kRidge && config.warm_start != "none") {
    const Model start_model = Model::Load(config.warm_start);
    if (start_model.field->Name() != model.field->Name() ||
        start_model.field->NumParameters() != model.field->NumParameters()) {
      throw InputError(config.warm_start + ": its field (" + start_model.field->Name() + ", " +
                       std::to_string(start_model.field->NumParameters()) +
                       " parameters) does not match the configured one (" + model.field->Name() +
                       ", " + std::to_string(model.field->NumParameters()) + ")");
    }
    model.field->SetParameters(start_model.field->Parameters());
  }
  if (config.LatentRate() == LatentRateKind::kLearned) EnableLatentRate(demos, &model);
  const bool barrier = config.solver != SolverType::kRidge && config.collocation.HasBarrier();
  FitConfig first_fit = config;
  if (barrier && config.barrier_schedule == BarrierSchedule::kOnDemand) {
    first_fit.collocation.barrier_weight = 0.0;
  }
  outcome.summary = SolveFromCurrent(first_fit, demos, outcome.barrier_points_added, &model, observer);
  outcome.stage_seconds.AddSolve(outcome.summary);
  if (barrier && config.barrier_rounds > 0 && outcome.summary.IsSolutionUsable()) {
    RefineBarrier(config, demos, &outcome, observer);
  }
  if (config.steps_rule == StepsRule::kBound) {
    ApplyStepsRule(config, demos, &outcome, observer);
    outcome.certificate.reset();  // of the model before the rule
  }
  if (config.LatentRate() == LatentRateKind::kLearned && !model.latent.has_rate()) {
    outcome.latent_rate_message =
        "the fit drove the rate's c so low that 1 + c = 1 (s = 1 everywhere); the model has no rate";
  }
  if (model.latent.has_rate() && !(model.latent.rate_c() <= LatentDynamics::kMaxRateC)) {
    // Only the trajectory loss's path times bound c during the fit.
    throw NumericalError("the fitted latent rate has c = " + std::to_string(model.latent.rate_c()) +
                         ", above the 1e6 a model file may hold; no model written");
  }
  outcome.total_seconds = SecondsSince(start);

  model.provenance = {
      {"config", config.ToJson()},
      {"seed", config.seed},
      {"data_source", outcome.demonstrations.source},
      {"data_sha256", DataSha256(outcome.demonstrations)},
      {"fit_summary", outcome.summary},
      {"fit_seconds", outcome.total_seconds},
  };
  if (outcome.warm_start) model.provenance["warm_start_summary"] = *outcome.warm_start;
  if (!outcome.barrier_refinement_log.is_null()) {
    model.provenance["barrier_refinement"] = outcome.barrier_refinement_log;
  }
  if (!outcome.latent_rate_message.empty()) model.provenance["latent_rate_dropped"] = outcome.latent_rate_message;
  if (config.steps_rule == StepsRule::kBound) {
    model.provenance["steps_rule"] = {{"message", outcome.steps_rule_message},
                                      {"log", outcome.steps_rule_log}};
  }
  if (!config.certify || !outcome.summary.IsSolutionUsable()) {
    outcome.certificate.reset();
  } else {
    // Barrier refinement's last check is the certificate of the final model.
    const CertificateOptions certificate_options = FitCertificateOptions(config);
    if (!outcome.certificate) {
      ReportStage(observer, "certificate");
      const auto certificate_start = std::chrono::steady_clock::now();
      outcome.certificate = CertifyModel(model, certificate_options);
      outcome.stage_seconds.certificate = SecondsSince(certificate_start);
    }
    model.provenance["certificate"] = ToJson(*outcome.certificate);
    model.provenance["certificate"]["options"] = ToJson(certificate_options);
  }
  model.provenance["stage_seconds"] = outcome.stage_seconds.ToJson();
  if (config.holdout == Holdout::kLeaveOneOut && outcome.summary.IsSolutionUsable()) {
    outcome.holdout = LeaveOneOut(config, outcome.demonstrations, observer);
    model.provenance["holdout"] = outcome.holdout;
  }
  RecordRun(&model.provenance);
  return outcome;
}

}  // namespace diffeoflow
