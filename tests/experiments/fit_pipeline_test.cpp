// Each solver on the embedded synthetic problem (known ground truth: its
// demos are exact trajectories of the true system), and the fit -> model
// file -> eval round trip through the command line. The keys' own tests are
// in fit_config_test.cpp.
#include "experiments/fitting/fit_pipeline.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <vector>
#include <sys/wait.h>

#include "experiments/analysis/evaluation.hpp"
#include "problems/data/start_augmentation.hpp"
#include "problems/losses/demonstration_fit_problem.hpp"
#include "integrators/base/errors.hpp"
#include "tests/support/small_synthetic_config.hpp"

namespace diffeoflow {
namespace {

using testing::SmallSyntheticConfig;

struct SolverCase {
  std::string name;
  std::vector<std::pair<std::string, std::string>> keys;
  double rmse_tolerance = 1e-3;
};

class FitPipelineSolverTest : public ::testing::TestWithParam<SolverCase> {};

TEST_P(FitPipelineSolverTest, RolloutsMatchTheGroundTruth) {
  FitConfig config = SmallSyntheticConfig();
  // Without the default smoothness term: the true map deforms the whole box,
  // so |DV|^2 there biases the fit (measured: the trajectory loss's RMSE
  // 1.2e-3 with it against 2.2e-4 without).
  config.collocation.dv_weight = 0.0;
  for (const auto& [key, value] : GetParam().keys) config.SetKey(key, value);
  const FitOutcome outcome = RunFit(config);
  ASSERT_TRUE(outcome.summary.IsSolutionUsable()) << outcome.summary.BriefReport();
  EXPECT_LE(outcome.summary.final_cost, outcome.summary.initial_cost);
  const EvaluationReport report = EvaluateModel(outcome.model, outcome.demonstrations, 2);
  // The synthetic demos span ~0.6 normalised units; a fit that follows the
  // true system stays within 1e-3 of it (measured: 1e-4 to 3e-4 for ridge
  // and LM; 1.1e-3 for 100 Adam epochs from W = 0, hence its 3e-3).
  EXPECT_LE(report.mean.rmse, GetParam().rmse_tolerance) << GetParam().name;
  EXPECT_LE(report.mean.final_distance, 1e-3) << GetParam().name;
  // The true system's speeds, so the largest commanded one is the largest
  // demonstrated one, to the fit's accuracy.
  EXPECT_NEAR(report.speed_ratio, 1.0, 0.1) << GetParam().name;
  for (const auto& method : report.rollout_methods) EXPECT_EQ(method, "closed-form");
}

INSTANTIATE_TEST_SUITE_P(
    Solvers, FitPipelineSolverTest,
    ::testing::Values(
        SolverCase{"ridge", {{"solver", "ridge"}, {"integrator", "euler"}, {"steps", "1"}, {"loss", "latent"}}},
        SolverCase{"lm_velocity", {}},
        SolverCase{"lm_latent", {{"loss", "latent"}, {"iterations", "5"}}},
        SolverCase{"lm_trajectory", {{"loss", "trajectory"}, {"iterations", "5"}}},
        SolverCase{"lm_trajectory_learned_a",
                   {{"loss", "trajectory"}, {"learn_a", "true"}, {"iterations", "5"}}},
        SolverCase{"lm_trajectory_cvodes",
                   {{"loss", "trajectory"}, {"integrator", "cvodes"}, {"iterations", "3"},
                    {"features", "50"}, {"certify", "false"}}},
        SolverCase{"lm_velocity_and_trajectory",
                   {{"trajectory_weight", "1"}, {"iterations", "5"}}},
        SolverCase{"lm_velocity_and_trajectory_latent_rate",
                   {{"trajectory_weight", "1"}, {"iterations", "5"}, {"latent_rate", "learned"}}},
        SolverCase{"adam",
                   {{"solver", "adam"}, {"warm_start", "none"}, {"features", "64"},
                    {"epochs", "100"}, {"learning_rate", "1e-2"}},
                   3e-3}),
    [](const ::testing::TestParamInfo<SolverCase>& info) { return info.param.name; });

TEST(FitPipelineTest, LevenbergMarquardtLowersTheLossFromTheRidgeWarmStart) {
  for (const Loss loss : {Loss::kVelocity, Loss::kLatent, Loss::kTrajectory}) {
    FitConfig config = SmallSyntheticConfig();
    config.loss = loss;
    config.iterations = 3;
    const FitOutcome outcome = RunFit(config);
    ASSERT_TRUE(outcome.warm_start.has_value());
    EXPECT_LT(outcome.summary.final_cost, outcome.summary.initial_cost) << ToString(loss);
  }
}

TEST(FitPipelineTest, TheCertificateIsReportedAndStoredInTheModel) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 3;
  const FitOutcome outcome = RunFit(config);
  ASSERT_TRUE(outcome.certificate.has_value());
  EXPECT_NE(outcome.certificate->verdict, Verdict::kViolated) << outcome.certificate->VerdictLine();
  EXPECT_EQ(outcome.certificate->grid_points, 11 * 11);
  ASSERT_TRUE(outcome.model.provenance.contains("certificate"));
  EXPECT_EQ(outcome.model.provenance["certificate"]["verdict"], ToString(outcome.certificate->verdict));
  config.certify = false;
  EXPECT_FALSE(RunFit(config).certificate.has_value());
}

// The stage times add up: the warm start's is its summary's, the solver's
// is at least the last solve's, LM's evaluation and linear solves fit
// inside it, and the stages fit inside data-to-model.
TEST(FitPipelineTest, StageTimesAreTheSolvesAndChecksTheFitMade) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 3;
  const FitOutcome outcome = RunFit(config);
  const FitStageSeconds& stages = outcome.stage_seconds;
  ASSERT_TRUE(outcome.warm_start.has_value());
  EXPECT_EQ(stages.warm_start, outcome.warm_start->wall_time_seconds);
  EXPECT_GE(stages.solver, outcome.summary.wall_time_seconds);
  EXPECT_GT(stages.solver_evaluation, 0.0);
  EXPECT_GT(stages.solver_linear, 0.0);
  EXPECT_LE(stages.solver_evaluation + stages.solver_linear, stages.solver * 1.01 + 1e-3);
  // Barrier refinement ran its check, which is also the certificate.
  EXPECT_FALSE(outcome.barrier_refinement_log.is_null());
  EXPECT_GT(stages.checks, 0.0);
  EXPECT_EQ(stages.certificate, 0.0);
  EXPECT_LE(stages.warm_start + stages.solver + stages.checks, outcome.total_seconds * 1.01 + 1e-3);
  EXPECT_EQ(outcome.model.provenance.at("stage_seconds"), stages.ToJson());
  EXPECT_EQ(outcome.model.provenance.at("stage_seconds").at("checks").get<double>(), stages.checks);
}

// The observer sees every stage in order and each LM iteration; an
// observer that leaves the fit alone changes nothing, and one that says stop
// ends the fit at that iteration with FitStopped.
TEST(FitPipelineTest, TheObserverSeesStagesAndIterationsAndCanStopTheFit) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 3;
  std::vector<FitProgress> reports;
  const FitOutcome observed = RunFit(config, [&](const FitProgress& report) {
    reports.push_back(report);
    return true;
  });
  ASSERT_GE(reports.size(), 4u);
  EXPECT_EQ(reports.front().stage, "warm_start");
  EXPECT_EQ(reports[1].stage, "solver");
  std::vector<int> iterations;
  for (const FitProgress& report : reports) {
    if (report.stage == "solver" && report.iteration.iteration > 0) {
      iterations.push_back(report.iteration.iteration);
    }
  }
  // Each LM iteration of the first solve once, in order (iteration 0 is the initial state).
  ASSERT_GE(iterations.size(), static_cast<size_t>(observed.summary.iterations));
  for (size_t k = 1; k < static_cast<size_t>(observed.summary.iterations); ++k) {
    EXPECT_EQ(iterations[k], iterations[k - 1] + 1);
  }
  EXPECT_EQ(reports.back().stage, "checks");  // barrier refinement's check is the certificate
  const FitOutcome plain = RunFit(config);
  EXPECT_EQ(observed.model.field->Parameters(), plain.model.field->Parameters());

  int solver_reports = 0;
  EXPECT_THROW(RunFit(config, [&](const FitProgress& report) {
                 if (report.stage == "solver" && report.iteration.iteration == 1) ++solver_reports;
                 return solver_reports == 0;
               }),
               FitStopped);
  EXPECT_EQ(solver_reports, 1);
  EXPECT_THROW(RunFit(config, [](const FitProgress& report) { return report.stage != "checks"; }),
               FitStopped);
}

TEST(FitPipelineTest, StepsRuleRaisesKToTheSmallestTheBoundCertifies) {
  FitConfig config = SmallSyntheticConfig();
  config.integrator = Integrator::kEuler;
  config.steps = 1;
  config.iterations = 3;
  config.steps_rule = StepsRule::kBound;
  config.certify = false;
  const FitOutcome outcome = RunFit(config);
  ASSERT_TRUE(outcome.summary.IsSolutionUsable()) << outcome.summary.BriefReport();
  const nlohmann::json& log = outcome.steps_rule_log;
  ASSERT_GE(log.size(), 2u) << outcome.steps_rule_message;  // K = 1 is not certified: a refit
  EXPECT_EQ(log.front()["steps"], 1);
  EXPECT_EQ(log[1]["steps"], log.front()["smallest_certified_steps"]);
  const std::optional<int> smallest = SmallestCertifiedSteps(
      *outcome.model.field, *FixedStepScheme(config.integrator), config.horizon, config.max_steps);
  if (log.size() <= 3) {  // the rule stopped because the bound held
    ASSERT_TRUE(smallest.has_value()) << outcome.steps_rule_message;
    EXPECT_LE(*smallest, outcome.model.flow.steps) << outcome.steps_rule_message;
  }
  EXPECT_EQ(outcome.model.provenance["steps_rule"]["message"], outcome.steps_rule_message);
  config.integrator = Integrator::kCvodes;
  EXPECT_THROW(config.Validate(), InputError);
}

TEST(FitPipelineTest, RidgeWithSmoothnessMinimisesTheSameCostAsTheFitProblem) {
  // The ridge's penalty rows and DemonstrationFitProblem's quadratic block
  // are two forms of one cost: at the ridge solution the fit problem's
  // gradient (latent loss, one Euler step, tikhonov = ridge_lambda) vanishes.
  FitConfig config = SmallSyntheticConfig();
  config.solver = SolverType::kRidge;
  config.integrator = Integrator::kEuler;
  config.steps = 1;
  config.loss = Loss::kLatent;
  config.certify = false;
  config.collocation.points_per_dim = 8;
  config.collocation.dv_weight = 0.3;
  config.collocation.v_weight = 0.1;
  const FitOutcome outcome = RunFit(config);
  const std::unique_ptr<Flow> flow = MakeFlow(outcome.model.flow, 1);
  DemonstrationFitOptions options;
  options.loss = Loss::kLatent;
  options.tikhonov = config.ridge_lambda;
  options.collocation = config.collocation;
  const DemonstrationFitProblem problem(outcome.demonstrations, *outcome.model.field, *flow,
                                        outcome.model.latent, options);
  const Eigen::VectorXd theta = problem.InitialParameters();
  double cost = 0.0;
  Eigen::VectorXd gradient(theta.size());
  ASSERT_TRUE(problem.CostAndGradient({}, theta.data(), &cost, gradient.data()));
  // Relative to the gradient at W = 0, the LLT solve leaves ~cond * eps.
  Eigen::VectorXd gradient_at_zero(theta.size());
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(theta.size());
  ASSERT_TRUE(problem.CostAndGradient({}, zero.data(), &cost, gradient_at_zero.data()));
  EXPECT_LE(gradient.norm(), 1e-8 * gradient_at_zero.norm());
  // And the smoothness changed the solution.
  config.collocation.dv_weight = config.collocation.v_weight = 0.0;
  EXPECT_GT((RunFit(config).model.field->Parameters() - theta).norm(), 1e-3 * theta.norm());
}

// Each demo in turn: the held-out fit is RunFit on the other demos, and its
// score is the evaluation of demo i alone.
TEST(FitPipelineTest, LeaveOneOutScoresEachDemoByTheFitWithoutIt) {
  FitConfig config = SmallSyntheticConfig();
  config.features = 50;
  config.iterations = 2;
  config.certify = false;
  config.holdout = Holdout::kLeaveOneOut;
  const FitOutcome outcome = RunFit(config);
  const DemonstrationSet& demos = outcome.demonstrations;
  ASSERT_TRUE(outcome.holdout.is_object());
  const nlohmann::json& per_demo = outcome.holdout.at("per_demo");
  ASSERT_EQ(per_demo.size(), demos.demos.size());
  EXPECT_EQ(outcome.model.provenance.at("holdout"), outcome.holdout);

  const int left_out = 2;
  FitConfig plain = config;
  plain.holdout = Holdout::kNone;
  DemonstrationSet training = demos;
  training.demos.erase(training.demos.begin() + left_out);
  const FitOutcome without = RunFit(plain, training);
  DemonstrationSet test = demos;
  test.demos = {demos.demos[left_out]};
  const EvaluationReport report = EvaluateModel(without.model, test, 1);
  EXPECT_EQ(per_demo[left_out].at("metrics").at("rmse").get<double>(), report.mean.rmse);
  // Not the training fit's score of that demo.
  const EvaluationReport trained = EvaluateModel(outcome.model, demos, 1);
  EXPECT_NE(report.mean.rmse, trained.per_demo[left_out].rmse);
  double sum = 0.0;
  for (const auto& entry : per_demo) sum += entry.at("metrics").at("rmse").get<double>();
  EXPECT_NEAR(outcome.holdout.at("mean").at("rmse").get<double>(), sum / per_demo.size(), 1e-15);
}

TEST(FitPipelineTest, StartAugmentationFitsTheCopiesAndKeepsTheDemosForScoring) {
  FitConfig config = SmallSyntheticConfig();
  config.features = 50;
  config.iterations = 2;
  config.certify = false;
  config.trajectory_weight = 1.0;
  config.start_augmentation = 2;
  config.start_augmentation_scale = 0.5;
  const FitOutcome augmented = RunFit(config);
  // The same fit as on the copies handed over as demos.
  FitConfig plain = config;
  plain.start_augmentation = 0;
  const DemonstrationSet demos = augmented.demonstrations;
  const FitOutcome on_copies = RunFit(plain, AugmentStarts(demos, 2, 0.5, 1, config.seed));
  EXPECT_EQ(augmented.model.field->Parameters(), on_copies.model.field->Parameters());
  EXPECT_EQ(augmented.model.latent.Parameters(), on_copies.model.latent.Parameters());
  EXPECT_NE(augmented.model.field->Parameters(), RunFit(plain, demos).model.field->Parameters());
  // Recorded and scored: the demos, not the copies.
  EXPECT_EQ(augmented.demonstrations.demos.size(), RunFit(plain).demonstrations.demos.size());
  EXPECT_EQ(augmented.model.provenance.at("data_sha256"), RunFit(plain).model.provenance.at("data_sha256"));

  DemonstrationSet one = demos;
  one.demos.resize(1);
  EXPECT_THROW(RunFit(config, one), InputError);
}

TEST(FitPipelineTest, CombinedLossAddsTheTrajectoryTermToTheVelocityLoss) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 0;
  config.certify = false;
  // No quadratic block, so that each loss's cost is its data term alone.
  config.tikhonov = 0.0;
  config.collocation.dv_weight = 0.0;
  // A fixed and no latent rate, so that the three fits share the warm start.
  config.learn_a = false;
  config.latent_rate = LatentRateKind::kConstant;
  // No goal weight, which the combined fit has by default and the
  // trajectory loss alone has not: R3 is then the same in both.
  config.goal_weight = 0.0;
  config.trajectory_weight = 0.0;
  const double velocity_only = RunFit(config).summary.initial_cost;
  config.trajectory_weight = 2.0;
  const double combined = RunFit(config).summary.initial_cost;
  config.trajectory_weight = 0.0;
  config.loss = Loss::kTrajectory;
  const double trajectory_only = RunFit(config).summary.initial_cost;
  // The same warm start: the costs add, R3 with its weight.
  EXPECT_GT(trajectory_only, 0.0);
  EXPECT_NEAR(combined, velocity_only + 2.0 * trajectory_only, 1e-12 * combined);
}

int RunCommand(const std::string& command) {
  const int status = std::system((command + " > /dev/null 2>&1").c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

bool Exists(const std::string& path) { return std::ifstream(path).good(); }

TEST(FitCommandTest, FitThenEvalWritesModelMetricsAndRollouts) {
  const std::string dir = ::testing::TempDir();
  const std::string model = dir + "cli_model.json", metrics = dir + "cli_eval.json",
                    rollouts = dir + "cli_rollouts.csv";
  std::remove(model.c_str());
  const std::string cli = DIFFEOFLOW_CLI;
  ASSERT_EQ(RunCommand(cli + " fit --features 64 --width 10 --iterations 2 --out " + model), 0);
  ASSERT_TRUE(Exists(model));
  ASSERT_EQ(RunCommand(cli + " eval " + model + " --json " + metrics + " --rollouts " + rollouts), 0);
  EXPECT_TRUE(Exists(metrics));
  std::ifstream csv(rollouts);
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "demo,index,t,x1,x2");
}

TEST(FitCommandTest, BadInputExitsNonZeroAndWritesNothing) {
  const std::string model = ::testing::TempDir() + "cli_bad_model.json";
  std::remove(model.c_str());
  const std::string cli = DIFFEOFLOW_CLI;
  EXPECT_NE(RunCommand(cli + " fit --steps abc --out " + model), 0);
  EXPECT_NE(RunCommand(cli + " fit --shape NoSuchShape --out " + model), 0);
  EXPECT_NE(RunCommand(cli + " fit --solver ridge --out " + model), 0);
  EXPECT_FALSE(Exists(model));
  EXPECT_NE(RunCommand(cli + " eval " + ::testing::TempDir() + "no_such_model.json"), 0);
}

}  // namespace
}  // namespace diffeoflow
