// Barrier refinement (RefineBarrier): a fit that folds (the fold of
// tests/support/folding_case.hpp) is found on the check grid, the barrier
// is put there and on the layout, and the refitted map no longer folds. A
// refit that folds the map more is undone. With barrier_schedule =
// on_demand a fit that passes the check is the unconstrained fit.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <memory>

#include "experiments/fitting/fit_config.hpp"
#include "experiments/fitting/fit_pipeline.hpp"
#include "integrators/base/errors.hpp"
#include "tests/support/folding_case.hpp"
#include "tests/support/small_synthetic_config.hpp"

namespace diffeoflow {
namespace {

using testing::FoldedModelData;
using testing::FoldingCase;
using testing::kDim;
using testing::MinDetJ;
using testing::SmallSyntheticConfig;

FitConfig RefinementConfig() {
  FitConfig config;
  config.solver = SolverType::kLevenbergMarquardt;
  // The velocity loss alone: the folding case's data are velocities.
  config.trajectory_weight = 0.0;
  config.learn_a = false;
  config.iterations = 100;
  config.threads = 1;
  config.tikhonov = 0.0;  // which alone would shrink the folding weight
  // Nor the default smoothness term: these tests are about what the barrier
  // alone does (with |DV|^2 the refit that must fold further unfolds).
  config.collocation.dv_weight = 0.0;
  config.barrier_check_points = 31;
  config.certify_resolution = 11;
  config.collocation.barrier_weight = 10.0;
  config.collocation.det_floor = 0.1;
  return config;
}

FitOutcome FoldedOutcome(const FoldingCase& c) {
  FitOutcome outcome;
  outcome.model.field = std::make_unique<IgkField>(c.field);
  outcome.model.flow.integrator = Integrator::kEuler;
  outcome.model.flow.steps = 1;
  outcome.model.flow.horizon = 1.0;
  outcome.model.latent = LatentDynamics(kDim);
  outcome.model.goal = Eigen::VectorXd::Zero(kDim);
  outcome.demonstrations = FoldedModelData(c);
  outcome.model.normalisation = outcome.demonstrations.normalisation;
  return outcome;
}

TEST(BarrierRefinementTest, FindsTheFoldOnItsCheckGridAndRemovesIt) {
  FoldingCase c;
  c.field.SetParameters(c.FoldingParameters());
  ASSERT_LT(MinDetJ(c.field, c.flow, 1.5, 31), 0.0) << "the case must fold on the 3x box";
  FitOutcome outcome = FoldedOutcome(c);
  const FitConfig config = RefinementConfig();
  RefineBarrier(config, outcome.demonstrations, &outcome);

  const nlohmann::json& log = outcome.barrier_refinement_log;
  ASSERT_TRUE(log.is_array());
  ASSERT_GE(log.size(), 2u) << log.dump();
  // Round 1 sees the fold (det J = -4.1 at the worst grid point) and adds
  // every check point below the floor.
  EXPECT_LT(log[0]["min_det_J"].get<double>(), 0.0);
  EXPECT_GT(log[0]["below_floor"].get<int>(), 0);
  EXPECT_GE(log[0]["added"].get<int>(), log[0]["below_floor"].get<int>());
  EXPECT_EQ(log[0]["verdict"], "violated");
  // Every round was kept (each raised min det J on the check grid); the
  // last entry is a check without a refit.
  for (const auto& entry : log) EXPECT_FALSE(entry.contains("rejected")) << log.dump();
  const nlohmann::json& last = log.back();
  EXPECT_FALSE(last.contains("added"));
  EXPECT_LE(static_cast<int>(log.size()), config.barrier_rounds + 1);
  EXPECT_EQ(outcome.barrier_points_added.rows(), kDim);
  int added = 0;
  for (const auto& entry : log) added += entry.value("added", 0);
  EXPECT_EQ(outcome.barrier_points_added.cols(), added);

  // The refitted map is unfolded on a grid twice as fine as the check grid,
  // so between the barrier's points too.
  const double min_det = MinDetJ(*outcome.model.field, c.flow, 1.5, 61);
  EXPECT_GT(min_det, 0.0) << log.dump();
  EXPECT_TRUE(outcome.summary.IsSolutionUsable()) << outcome.summary.BriefReport();
  // The last check's certificate is the final model's.
  ASSERT_TRUE(outcome.certificate.has_value());
  EXPECT_NE(outcome.certificate->verdict, Verdict::kViolated) << outcome.certificate->VerdictLine();
  EXPECT_EQ(outcome.certificate->grid_points, 11 * 11);
}

TEST(BarrierRefinementTest, ARefitThatFoldsTheMapFurtherIsUndone) {
  // Data from the folding map; the model starts from the same fold at
  // kStartScale of its strength (folded less), and a barrier too weak to
  // matter lets the refit follow the data into the full fold: the round
  // must be rejected and the start restored.
  constexpr double kStartScale = 0.6;
  FoldingCase c;
  c.field.SetParameters(c.FoldingParameters());
  const DemonstrationSet demos = FoldedModelData(c);
  const double full_min_det = MinDetJ(c.field, c.flow, 1.5, 31);
  c.field.SetParameters(kStartScale * c.FoldingParameters());
  const double start_min_det = MinDetJ(c.field, c.flow, 1.5, 31);
  ASSERT_LT(start_min_det, 0.0);
  ASSERT_GT(start_min_det, full_min_det);
  FitConfig config = RefinementConfig();
  config.collocation.barrier_weight = 1e-12;
  FitOutcome outcome = FoldedOutcome(c);
  outcome.demonstrations = demos;
  const Eigen::VectorXd before = outcome.model.field->Parameters();
  RefineBarrier(config, demos, &outcome);

  const nlohmann::json& log = outcome.barrier_refinement_log;
  ASSERT_EQ(log.size(), 1u) << log.dump();
  EXPECT_TRUE(log[0].contains("rejected")) << log.dump();
  EXPECT_EQ(outcome.model.field->Parameters(), before);
  EXPECT_EQ(outcome.barrier_points_added.cols(), 0);
  ASSERT_TRUE(outcome.certificate.has_value());
  EXPECT_EQ(outcome.certificate->verdict, Verdict::kViolated);  // of the restored start
}

TEST(BarrierRefinementTest, ARefitThatChangesNothingEndsRefinement) {
  // The model is the folding map its data came from (the data term's exact
  // minimum, no Tikhonov term) and the barrier weighs next to nothing, so LM
  // stops where it starts and the check after the refit equals the one
  // before. Such a round must end refinement instead of adding the same
  // points again for every remaining round (measured on LASA BendedLine with
  // IGK: five identical rounds).
  FoldingCase c;
  c.field.SetParameters(c.FoldingParameters());
  FitOutcome outcome = FoldedOutcome(c);
  FitConfig config = RefinementConfig();
  config.collocation.barrier_weight = 1e-300;
  ASSERT_GT(config.barrier_rounds, 1);
  const Eigen::VectorXd before = outcome.model.field->Parameters();
  RefineBarrier(config, outcome.demonstrations, &outcome);

  const nlohmann::json& log = outcome.barrier_refinement_log;
  ASSERT_EQ(log.size(), 1u) << log.dump();
  EXPECT_TRUE(log[0].contains("rejected")) << log.dump();
  EXPECT_EQ(outcome.model.field->Parameters(), before);
  EXPECT_EQ(outcome.barrier_points_added.cols(), 0);
}

TEST(BarrierRefinementTest, ACleanMapIsLeftAlone) {
  FoldingCase c;  // W = 0: the identity map, det J = 1 everywhere
  FitOutcome outcome = FoldedOutcome(c);
  const Eigen::VectorXd before = outcome.model.field->Parameters();
  RefineBarrier(RefinementConfig(), outcome.demonstrations, &outcome);
  ASSERT_EQ(outcome.barrier_refinement_log.size(), 1u);
  EXPECT_EQ(outcome.barrier_refinement_log[0]["below_floor"], 0);
  EXPECT_EQ(outcome.barrier_points_added.cols(), 0);
  EXPECT_EQ(outcome.model.field->Parameters(), before);  // no refit
}

TEST(BarrierRefinementTest, OnDemandWithoutRoundsIsAConfigError) {
  FitConfig config = RefinementConfig();
  config.barrier_rounds = 0;
  EXPECT_THROW(config.Validate(), InputError);
  config.barrier_schedule = BarrierSchedule::kFromStart;
  EXPECT_NO_THROW(config.Validate());
  EXPECT_THROW(config.SetKey("barrier_schedule", "sometimes"), InputError);
}

TEST(BarrierRefinementTest, OnDemandAFitThatPassesTheCheckIsTheUnconstrainedFit) {
  FitConfig config = SmallSyntheticConfig();
  config.iterations = 5;
  config.barrier_check_points = 21;
  // A floor above det J everywhere, so that the barrier is active wherever
  // it is applied: from the start it changes the fit.
  config.collocation.det_floor = 100.0;
  FitConfig unconstrained = config;
  unconstrained.collocation.barrier_weight = 0.0;
  FitConfig from_start = config;
  from_start.barrier_schedule = BarrierSchedule::kFromStart;

  const FitOutcome on_demand_fit = RunFit(config);
  const FitOutcome unconstrained_fit = RunFit(unconstrained);
  ASSERT_TRUE(on_demand_fit.summary.IsSolutionUsable()) << on_demand_fit.summary.BriefReport();
  const nlohmann::json& log = on_demand_fit.barrier_refinement_log;
  ASSERT_EQ(log.size(), 1u) << log.dump();
  EXPECT_NE(log[0]["verdict"], "violated") << log.dump();
  EXPECT_GT(log[0]["min_det_J"].get<double>(), 0.0);
  EXPECT_FALSE(log[0].contains("added"));
  EXPECT_EQ(on_demand_fit.model.field->Parameters(), unconstrained_fit.model.field->Parameters());
  EXPECT_NE(RunFit(from_start).model.field->Parameters(), unconstrained_fit.model.field->Parameters());
}

}  // namespace
}  // namespace diffeoflow
