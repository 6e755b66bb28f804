// Each solver on the embedded synthetic problem (known ground truth: its
// demos are exact trajectories of the true system), config errors, and the
// fit -> model file -> eval round trip through the command line.
#include "experiments/fit_pipeline.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <vector>
#include <sys/wait.h>

#include "experiments/evaluation.hpp"
#include "problems/demonstration_fit_problem.hpp"
#include "integrators/errors.hpp"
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
        SolverCase{"adam",
                   {{"solver", "adam"}, {"warm_start", "none"}, {"features", "64"},
                    {"epochs", "100"}, {"learning_rate", "1e-2"}},
                   3e-3}),
    [](const ::testing::TestParamInfo<SolverCase>& info) { return info.param.name; });

TEST(FitPipelineTest, LevenbergMarquardtLowersTheLossFromTheRidgeWarmStart) {
  for (const std::string loss : {"velocity", "latent", "trajectory"}) {
    FitConfig config = SmallSyntheticConfig();
    config.loss = loss;
    config.iterations = 3;
    const FitOutcome outcome = RunFit(config);
    ASSERT_TRUE(outcome.warm_start.has_value());
    EXPECT_LT(outcome.summary.final_cost, outcome.summary.initial_cost) << loss;
  }
}

TEST(FitPipelineTest, TheCertificateIsReportedAndStoredInTheModel) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 3;
  const FitOutcome outcome = RunFit(config);
  ASSERT_TRUE(outcome.certificate.has_value());
  EXPECT_NE(outcome.certificate->verdict, "violated") << outcome.certificate->VerdictLine();
  EXPECT_EQ(outcome.certificate->grid_points, 11 * 11);
  ASSERT_TRUE(outcome.model.provenance.contains("certificate"));
  EXPECT_EQ(outcome.model.provenance["certificate"]["verdict"], outcome.certificate->verdict);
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
  config.integrator = "euler";
  config.steps = 1;
  config.iterations = 3;
  config.steps_rule = "bound";
  config.certify = false;
  const FitOutcome outcome = RunFit(config);
  ASSERT_TRUE(outcome.summary.IsSolutionUsable()) << outcome.summary.BriefReport();
  const nlohmann::json& log = outcome.steps_rule_log;
  ASSERT_GE(log.size(), 2u) << outcome.steps_rule_message;  // K = 1 is not certified: a refit
  EXPECT_EQ(log.front()["steps"], 1);
  EXPECT_EQ(log[1]["steps"], log.front()["smallest_certified_steps"]);
  const std::optional<int> smallest = SmallestCertifiedSteps(
      *outcome.model.field, config.integrator, config.horizon, config.max_steps);
  if (log.size() <= 3) {  // the rule stopped because the bound held
    ASSERT_TRUE(smallest.has_value()) << outcome.steps_rule_message;
    EXPECT_LE(*smallest, outcome.model.flow.steps) << outcome.steps_rule_message;
  }
  EXPECT_EQ(outcome.model.provenance["steps_rule"]["message"], outcome.steps_rule_message);
  config.integrator = "cvodes";
  EXPECT_THROW(config.Validate(), InputError);
}

TEST(FitPipelineTest, RidgeWithSmoothnessMinimisesTheSameCostAsTheFitProblem) {
  // The ridge's penalty rows and DemonstrationFitProblem's quadratic block
  // are two forms of one cost: at the ridge solution the fit problem's
  // gradient (latent loss, one Euler step, tikhonov = ridge_lambda) vanishes.
  FitConfig config = SmallSyntheticConfig();
  config.solver = "ridge";
  config.integrator = "euler";
  config.steps = 1;
  config.loss = "latent";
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
  config.holdout = "leave_one_out";
  const FitOutcome outcome = RunFit(config);
  const DemonstrationSet& demos = outcome.demonstrations;
  ASSERT_TRUE(outcome.holdout.is_object());
  const nlohmann::json& per_demo = outcome.holdout.at("per_demo");
  ASSERT_EQ(per_demo.size(), demos.demos.size());
  EXPECT_EQ(outcome.model.provenance.at("holdout"), outcome.holdout);

  const int left_out = 2;
  FitConfig plain = config;
  plain.holdout = "none";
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

TEST(FitPipelineTest, CombinedLossAddsTheTrajectoryTermToTheVelocityLoss) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 0;
  config.certify = false;
  // No quadratic block, so that each loss's cost is its data term alone.
  config.tikhonov = 0.0;
  config.collocation.dv_weight = 0.0;
  // A fixed, so that the three fits share the warm start.
  config.learn_a = false;
  config.trajectory_weight = 0.0;
  const double velocity_only = RunFit(config).summary.initial_cost;
  config.trajectory_weight = 2.0;
  const double combined = RunFit(config).summary.initial_cost;
  config.trajectory_weight = 0.0;
  config.loss = "trajectory";
  const double trajectory_only = RunFit(config).summary.initial_cost;
  // The same warm start: the costs add, R3 with its weight.
  EXPECT_GT(trajectory_only, 0.0);
  EXPECT_NEAR(combined, velocity_only + 2.0 * trajectory_only, 1e-12 * combined);
}

TEST(FitConfigTest, BadKeysAndValuesAreNamed) {
  FitConfig config;
  auto expect_error = [&](const std::string& key, const std::string& value, const std::string& fragment) {
    try {
      config.SetKey(key, value);
      ADD_FAILURE() << key << " = " << value << " accepted";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find(fragment), std::string::npos) << error.what();
    }
  };
  expect_error("bogus", "1", "unknown key 'bogus'");
  expect_error("steps", "0", "key 'steps'");
  expect_error("steps", "4.5", "key 'steps'");
  expect_error("width", "-1", "key 'width'");
  expect_error("width", "nan", "key 'width'");
  expect_error("field", "gp", "key 'field'");
  expect_error("learn_a", "yes", "key 'learn_a'");
  expect_error("mlp_hidden", "50,x", "key 'mlp_hidden'");
  expect_error("collocation", "hexagonal", "key 'collocation'");
  expect_error("collocation_points", "1", "key 'collocation_points'");
  expect_error("barrier_weight", "-1", "key 'barrier_weight'");
  expect_error("det_floor", "0", "key 'det_floor'");
  expect_error("steps_rule", "auto", "key 'steps_rule'");
  expect_error("certify", "maybe", "key 'certify'");
  expect_error("demos_smoothing_window", "4", "key 'demos_smoothing_window'");
  expect_error("demos_smoothing_window", "-1", "key 'demos_smoothing_window'");
  expect_error("demos_velocities", "guess", "key 'demos_velocities'");
  expect_error("demos_goal", "1,x", "key 'demos_goal'");
  expect_error("demos_goal", "", "key 'demos_goal'");
  expect_error("demos_goal_tolerance", "-0.1", "key 'demos_goal_tolerance'");
  expect_error("demos_normalisation", "minmax", "key 'demos_normalisation'");
  config.solver = "ridge";
  EXPECT_THROW(config.Validate(), InputError);  // ridge needs euler, 1 step, latent
}

TEST(FitConfigTest, EveryKeyRoundTripsThroughText) {
  const FitConfig defaults;
  FitConfig copy;
  for (const auto& [key, value] : defaults.ToMap()) copy.SetKey(key, value);
  EXPECT_EQ(copy.ToMap(), defaults.ToMap());
}

// Setting a key to a value other than its default changes that key, and only
// that key, and the changed config round-trips through its text: a setter
// that does nothing, or writes the wrong member, fails here. A new key
// without a value below fails too.
TEST(FitConfigTest, EveryKeySetsItsOwnValueAndNoOther) {
  const std::map<std::string, std::string> other = {
      {"atol", "0.125"}, {"barrier_check_points", "21"}, {"barrier_rounds", "2"},
      {"barrier_schedule", "from_start"}, {"barrier_weight", "5"}, {"batch_blocks", "3"},
      {"certify", "false"}, {"certify_resolution", "11"}, {"collocation", "random"},
      {"collocation_box_scale", "2"}, {"collocation_points", "9"}, {"data", "some/folder"},
      {"demos", "my/demos.csv"}, {"demos_goal", "1.5,-2"}, {"demos_goal_tolerance", "0.25"},
      {"demos_normalisation", "uniform"}, {"demos_smoothing_window", "7"},
      {"demos_velocities", "differences"},
      {"dense_linear_algebra", "eigen"}, {"det_floor", "0.5"}, {"epochs", "7"},
      {"features", "30"}, {"field", "mlp"}, {"goal_weight", "4"},
      {"holdout", "leave_one_out"}, {"horizon", "1.5"}, {"igk_margin", "0.25"},
      {"initial_trust_region_radius", "2"}, {"integrator", "cvodes"}, {"iterations", "3"},
      {"learn_a", "false"}, {"learning_rate", "0.5"}, {"linear_solver", "cgnr"},
      {"loss", "trajectory"}, {"max_steps", "9"}, {"mlp_hidden", "8,6,4"},
      {"rff_frequencies", "seed-document"}, {"ridge_lambda", "0.25"}, {"rtol", "0.001"},
      {"seed", "17"}, {"shape", "Angle"}, {"smoothness_weight", "0.5"},
      {"solver", "adam"}, {"steps", "5"}, {"steps_rule", "bound"}, {"threads", "1"},
      {"tikhonov", "0.75"}, {"trajectory_weight", "2"}, {"value_weight", "3"},
      {"warm_start", "none"}, {"width", "12"}};
  const std::map<std::string, std::string> defaults = FitConfig().ToMap();
  for (const auto& [key, value] : defaults) {
    ASSERT_EQ(other.count(key), 1u) << "no test value for key " << key;
    ASSERT_NE(other.at(key), value) << key;
    FitConfig config;
    config.SetKey(key, other.at(key));
    const std::map<std::string, std::string> changed = config.ToMap();
    EXPECT_EQ(changed.at(key), other.at(key)) << key;
    // Keys whose default follows another key's value.
    const std::map<std::string, std::set<std::string>> follows = {
        {"field", {"tikhonov", "features", "trajectory_weight", "learn_a"}},
        {"demos", {"shape"}},
        {"solver", {"trajectory_weight", "learn_a"}},
        {"loss", {"trajectory_weight", "learn_a"}},
        {"trajectory_weight", {"learn_a"}}};
    for (const auto& [name, default_value] : defaults) {
      if (name == key || (follows.count(key) && follows.at(key).count(name))) continue;
      EXPECT_EQ(changed.at(name), default_value) << "setting " << key << " changed " << name;
    }
    FitConfig copy;
    for (const auto& [name, text] : changed) copy.SetKey(name, text);
    EXPECT_EQ(copy.ToMap(), changed) << key;
  }
  EXPECT_EQ(other.size(), defaults.size()) << "a test value for a key that does not exist";
}

// The plain fit's objective (results/accuracy) applies where it was studied:
// RFF, LM, velocity loss; elsewhere the keys keep their earlier defaults.
TEST(FitConfigTest, PlainFitDefaultsFollowFieldSolverAndLoss) {
  auto resolved = [](const std::vector<std::pair<std::string, std::string>>& keys) {
    FitConfig config;
    for (const auto& [key, value] : keys) config.SetKey(key, value);
    const auto map = config.ToMap();
    return map.at("features") + " " + map.at("trajectory_weight") + " " + map.at("learn_a");
  };
  EXPECT_EQ(resolved({}), "300 1 true");
  EXPECT_EQ(resolved({{"field", "igk"}}), "900 0 false");
  EXPECT_EQ(resolved({{"solver", "adam"}}), "300 0 false");
  EXPECT_EQ(resolved({{"loss", "latent"}}), "300 0 false");
  EXPECT_EQ(resolved({{"loss", "trajectory"}}), "300 0 false");
  EXPECT_EQ(resolved({{"trajectory_weight", "0"}}), "300 0 false");
  // Set, a key holds whatever the others say, in either order.
  EXPECT_EQ(resolved({{"features", "900"}, {"learn_a", "false"}}), "900 1 false");
  EXPECT_EQ(resolved({{"trajectory_weight", "2"}, {"field", "igk"}}), "900 2 true");
  EXPECT_EQ(resolved({{"field", "igk"}, {"trajectory_weight", "2"}}), "900 2 true");
  // The trajectory loss alone is valid with the defaults; adding R3 to it is not.
  FitConfig trajectory;
  trajectory.SetKey("loss", "trajectory");
  EXPECT_NO_THROW(trajectory.Validate());
  trajectory.SetKey("trajectory_weight", "1");
  EXPECT_THROW(trajectory.Validate(), InputError);
}

TEST(FitConfigTest, TikhonovDefaultsByFieldUnlessSet) {
  FitConfig config;
  EXPECT_EQ(config.Tikhonov(), 1e-2);
  config.SetKey("field", "igk");
  EXPECT_EQ(config.Tikhonov(), 1.0);
  EXPECT_EQ(config.ToMap().at("tikhonov"), "1");
  config.SetKey("field", "mlp");
  EXPECT_EQ(config.Tikhonov(), 1e-2);
  // Set, it holds for every field, in either order of the keys.
  config.SetKey("tikhonov", "0.5");
  config.SetKey("field", "igk");
  EXPECT_EQ(config.Tikhonov(), 0.5);
  EXPECT_EQ(config.ToMap().at("tikhonov"), "0.5");
}

TEST(FitConfigTest, TomlFilesNameTheFileAndTheKey) {
  const std::string path = ::testing::TempDir() + "fit_config_test.toml";
  std::ofstream(path) << "field = \"igk\"\nfeatures = 400\nwidth = 30.5\nmlp_hidden = [20, 20]\n";
  FitConfig config;
  ApplyTomlFile(path, &config);
  EXPECT_EQ(config.field, "igk");
  EXPECT_EQ(config.features, 400);
  EXPECT_EQ(config.width, 30.5);
  EXPECT_EQ(config.mlp_hidden, (std::vector<int>{20, 20}));
  std::ofstream(path) << "steps = \"four\"\n";
  try {
    ApplyTomlFile(path, &config);
    ADD_FAILURE();
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find(path + ": key 'steps'"), std::string::npos) << error.what();
  }
  std::ofstream(path) << "steps = = 4\n";
  EXPECT_THROW(ApplyTomlFile(path, &config), InputError);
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
