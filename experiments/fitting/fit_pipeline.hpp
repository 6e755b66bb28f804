#pragma once
// One fit, end to end: config -> demonstrations -> field + flow -> warm
// start -> solver -> Model. The fit command and the sweep both run this.
//
//   1. the demonstrations: the shape's (LoadShape), or the file `demos`
//      (LoadDemonstrationFile, problems/data/demonstration_file.hpp);
//   2. the field: rff (m features, width l, seeded), igk (a grid of
//      round(m^(1/d)) points per coordinate over the data box plus
//      igk_margin), mlp ([d, mlp_hidden..., d], seeded);
//   3. warm start: "ridge" solves the latent loss through one Euler step of
//      length T in closed form (rff, igk; the MLP keeps its seeded
//      initialisation), "none" starts from W = 0, anything else is a model
//      file whose field weights are copied (same field type and size);
//   4. the solver on the configured loss (DemonstrationFitProblem) with the
//      off-data regularisation, unless the solver is ridge itself (whose
//      normal equations take the smoothness term but not the barrier);
//      with barrier_schedule = on_demand (default) without the barrier;
//   5. barrier refinement (barrier_rounds > 0, lm and adam with a barrier):
//      while det J <= 0 on a finer check grid or the certificate is
//      violated, the check points below det_floor and the failed rollouts'
//      end points join the barrier, refit; up to barrier_rounds times;
//   6. steps_rule = bound: K raised to the smallest certified by the step
//      bound, refitting (up to 3 times);
//   7. certify = true: the certificate of the model (CertifyModel), also
//      stored in the model's provenance;
//   8. holdout = leave_one_out: one more fit per demonstration, on the
//      others, with the same keys (certified as configured), scored by the
//      rollout from the left-out demonstration's start against it; stored
//      in FitOutcome::holdout and the provenance.
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>

#include "experiments/analysis/certificate.hpp"
#include "experiments/fitting/fit_config.hpp"
#include "problems/data/demonstrations.hpp"
#include "problems/model/model.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

// Where a fit's time went, summed over every solve and check it made
// (refits of barrier refinement and the steps rule included; the
// leave-one-out fits excluded).
struct FitStageSeconds {
  double warm_start = 0.0;         // the ridge warm start
  double solver = 0.0;             // the configured solver, every call
  double solver_evaluation = 0.0;  // of which residuals and Jacobians (LM)
  double solver_linear = 0.0;      // of which linear solves (LM)
  double checks = 0.0;             // barrier refinement's checks (det J grid, rollouts)
  double certificate = 0.0;        // the certificate, when not the last check's

  void AddSolve(const SolverSummary& summary);
  nlohmann::json ToJson() const;
};

struct FitOutcome {
  Model model;
  DemonstrationSet demonstrations;
  std::optional<SolverSummary> warm_start;  // the ridge warm start, when run
  SolverSummary summary;                    // the configured solver
  double total_seconds = 0.0;               // data loading to fitted model
  FitStageSeconds stage_seconds;
  // The fitted model's stability certificate (config key certify, default
  // true; empty when off).
  std::optional<Certificate> certificate;
  // steps_rule = bound: what the rule did, and K with the smallest
  // certified K per round.
  std::string steps_rule_message;
  nlohmann::json steps_rule_log;
  // latent_rate = learned: non-empty when a solve drove the rate's c so low
  // that s = 1 everywhere and the model went on without the rate.
  std::string latent_rate_message;
  // Barrier refinement (barrier_rounds): the points it added to the
  // barrier (d x n), and per round the check grid's points below det_floor,
  // its min det J, the certificate's failed rollouts and verdict, and the
  // refit.
  Eigen::MatrixXd barrier_points_added;
  nlohmann::json barrier_refinement_log;
  // holdout = leave_one_out: {"per_demo": [metrics of demo i's rollout by
  // the fit without it, with that fit's verdict], "mean": metrics}; null
  // otherwise.
  nlohmann::json holdout;
};

// What a running fit reports to its observer: the stage that starts
// ("warm_start", "solver", "checks", "certificate", "holdout"), and within
// "solver" each logged iteration of the solver (LM iterations, Adam's logged
// epochs; the stage's own report has a default entry).
struct FitProgress {
  std::string stage;
  SolverIterationLog iteration;
};
// Called on the fitting thread; returning false stops the fit: the running
// solve ends at its next iteration and RunFit throws FitStopped.
using FitObserver = std::function<bool(const FitProgress&)>;

class FitStopped : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

std::unique_ptr<VectorField> MakeField(const FitConfig& config, const DemonstrationSet& demos);

// Barrier refinement (step 5) on outcome->model, fitted to demos: adds to
// outcome->barrier_points_added, refits, fills barrier_refinement_log, and
// leaves the final model's certificate (config.certify_resolution) in
// outcome->certificate.
void RefineBarrier(const FitConfig& config, const DemonstrationSet& demos, FitOutcome* outcome,
                   const FitObserver& observer = {});

// Throws InputError for bad configs or data. A solver that fails is not an
// exception: its summary says so (termination type and message).
FitOutcome RunFit(const FitConfig& config, const FitObserver& observer = {});
// The same on given demonstrations (config's shape and data are not read).
FitOutcome RunFit(const FitConfig& config, DemonstrationSet demonstrations,
                  const FitObserver& observer = {});

}  // namespace diffeoflow
