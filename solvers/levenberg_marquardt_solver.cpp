#include "solvers/levenberg_marquardt_solver.hpp"

#include <ceres/ceres.h>
#include <dlfcn.h>

#include <cmath>
#include <limits>
#include <exception>
#include <memory>
#include <mutex>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

namespace {
// Ceres reaches LAPACK through the shared libraries the system selects, so
// OpenBLAS is present only when it is the selected BLAS.
void* OpenBlasSetThreads() { return dlsym(RTLD_DEFAULT, "openblas_set_num_threads"); }
}  // namespace

DenseLinearAlgebra ResolveDenseLinearAlgebra(DenseLinearAlgebra library) {
  if (library != DenseLinearAlgebra::kAuto) return library;
  return OpenBlasSetThreads() != nullptr ? DenseLinearAlgebra::kLapack : DenseLinearAlgebra::kEigen;
}

bool LevenbergMarquardtOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (!(function_tolerance >= 0)) return fail("function_tolerance must be >= 0");
  if (!(gradient_tolerance >= 0)) return fail("gradient_tolerance must be >= 0");
  if (!(parameter_tolerance >= 0)) return fail("parameter_tolerance must be >= 0");
  if (num_threads < 1) return fail("num_threads must be >= 1");
  if (!(initial_trust_region_radius > 0) || !std::isfinite(initial_trust_region_radius))
    return fail("initial_trust_region_radius must be positive and finite");
  if (max_linear_solver_iterations < 1) return fail("max_linear_solver_iterations must be >= 1");
  return true;
}

namespace {

// OpenBLAS would otherwise start one thread per core, whatever the fit's
// `threads` says.
void SetOpenBlasThreads(int num_threads) {
  using SetThreads = void (*)(int);
  if (void* symbol = OpenBlasSetThreads()) reinterpret_cast<SetThreads>(symbol)(num_threads);
}

// One FitProblem block as a Ceres cost function; the row-major block
// Jacobian layout of FitProblem is exactly Ceres's jacobians[0].
// Ceres evaluates blocks on its own worker threads, where an exception
// (std::bad_alloc from a workspace, an InputError) would reach
// std::terminate. The first one is kept here, the evaluation reports
// failure, and the solve rethrows it on the calling thread.
class EvaluationErrors {
 public:
  void Record(std::exception_ptr error) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!first_) first_ = std::move(error);
  }
  void RethrowFirst() const {
    std::lock_guard<std::mutex> lock(mutex_);
    if (first_) std::rethrow_exception(first_);
  }

 private:
  mutable std::mutex mutex_;
  std::exception_ptr first_;
};

class FitProblemBlockCost final : public ceres::CostFunction {
 public:
  FitProblemBlockCost(const FitProblem& problem, int block, EvaluationErrors* errors)
      : problem_(problem), block_(block), errors_(errors) {
    set_num_residuals(problem.BlockSize(block));
    mutable_parameter_block_sizes()->push_back(problem.NumParameters());
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    try {
      return problem_.EvaluateBlock(block_, parameters[0], residuals,
                                    jacobians ? jacobians[0] : nullptr);
    } catch (...) {
      errors_->Record(std::current_exception());
      return false;
    }
  }

 private:
  const FitProblem& problem_;
  int block_;
  EvaluationErrors* errors_;
};

// Records the per-iteration log and the last accepted iterate. With
// update_state_every_iteration the parameter block holds the current
// (accepted) iterate whenever the callback runs.
class RecordingCallback final : public ceres::IterationCallback {
 public:
  RecordingCallback(const double* state, Eigen::VectorXd* last_good, SolverSummary* summary,
                    const IterationObserver& observer)
      : state_(state), last_good_(last_good), summary_(summary), observer_(observer) {}

  ceres::CallbackReturnType operator()(const ceres::IterationSummary& it) override {
    SolverIterationLog entry;
    entry.iteration = it.iteration;
    // Ceres reports the rejected candidate's cost for an unsuccessful step;
    // the log holds C(theta) of the iterate, which that step left unchanged.
    if (it.iteration == 0 || it.step_is_successful) accepted_cost_ = it.cost;
    entry.cost = accepted_cost_;
    entry.gradient_norm = it.gradient_norm;
    entry.step_norm = it.iteration == 0 ? 0.0 : it.step_norm;
    entry.elapsed_seconds = it.cumulative_time_in_seconds;
    summary_->log.push_back(entry);
    if (it.iteration == 0 || it.step_is_successful) {
      *last_good_ = Eigen::Map<const Eigen::VectorXd>(state_, last_good_->size());
    }
    if (observer_ && !observer_(entry)) return ceres::SOLVER_ABORT;
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const double* state_;
  Eigen::VectorXd* last_good_;
  SolverSummary* summary_;
  const IterationObserver& observer_;
  double accepted_cost_ = 0.0;
};

ceres::LinearSolverType ToCeres(LinearSolverType type) {
  switch (type) {
    case LinearSolverType::kDenseQr: return ceres::DENSE_QR;
    case LinearSolverType::kDenseNormalCholesky: return ceres::DENSE_NORMAL_CHOLESKY;
    case LinearSolverType::kSparseNormalCholesky: return ceres::SPARSE_NORMAL_CHOLESKY;
    case LinearSolverType::kCgnr: return ceres::CGNR;
  }
  return ceres::DENSE_NORMAL_CHOLESKY;
}

TerminationType FromCeres(ceres::TerminationType type) {
  switch (type) {
    case ceres::CONVERGENCE:
    case ceres::USER_SUCCESS: return TerminationType::kConverged;
    case ceres::NO_CONVERGENCE: return TerminationType::kMaxIterations;
    case ceres::USER_FAILURE: return TerminationType::kUserFailure;
    case ceres::FAILURE: return TerminationType::kNumericalFailure;
  }
  return TerminationType::kNumericalFailure;
}

}  // namespace

SolverSummary SolveLevenbergMarquardt(const FitProblem& problem,
                                      const LevenbergMarquardtOptions& options,
                                      Eigen::VectorXd* theta) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("levenberg_marquardt options: " + error);
  const int P = problem.NumParameters();
  if (theta == nullptr || theta->size() != P) {
    throw InputError("levenberg_marquardt: theta must have " + std::to_string(P) + " entries");
  }

  SolverSummary summary;
  summary.solver = "levenberg_marquardt";
  summary.num_parameters = P;
  summary.num_residuals = problem.NumResiduals();

  // Ceres works on its own copy so that a failed solve cannot leave a
  // half-updated theta behind.
  Eigen::VectorXd x = *theta;
  Eigen::VectorXd last_good = x;

  // Ceres holds the whole Jacobian; its size is checked before it is made.
  constexpr double kMaxJacobianEntries = 1u << 30;
  if (static_cast<double>(summary.num_residuals) * P > kMaxJacobianEntries) {
    throw InputError("the fit has " + std::to_string(summary.num_residuals) + " residuals and " +
                     std::to_string(P) +
                     " parameters, a Jacobian larger than the limit of 2^30 entries: use fewer "
                     "features (or smaller layers) or fewer collocation points");
  }

  EvaluationErrors evaluation_errors;
  ceres::Problem::Options problem_options;
  // The Ceres problem must not outlive `problem`; it owns only the wrappers.
  ceres::Problem ceres_problem(problem_options);
  for (int b = 0; b < problem.NumBlocks(); ++b) {
    ceres_problem.AddResidualBlock(new FitProblemBlockCost(problem, b, &evaluation_errors), nullptr, x.data());
  }

  ceres::Solver::Options solver_options;
  solver_options.minimizer_type = ceres::TRUST_REGION;
  solver_options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver_options.linear_solver_type = ToCeres(options.linear_solver);
  if (options.linear_solver == LinearSolverType::kCgnr) {
    solver_options.preconditioner_type = ceres::IDENTITY;
  }
  if (options.linear_solver == LinearSolverType::kSparseNormalCholesky) {
    solver_options.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  }
  const DenseLinearAlgebra dense_linear_algebra =
      ResolveDenseLinearAlgebra(options.dense_linear_algebra);
  if (dense_linear_algebra == DenseLinearAlgebra::kLapack) {
    solver_options.dense_linear_algebra_library_type = ceres::LAPACK;
    SetOpenBlasThreads(options.num_threads);
  } else {
    solver_options.dense_linear_algebra_library_type = ceres::EIGEN;
  }
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.function_tolerance = options.function_tolerance;
  solver_options.gradient_tolerance = options.gradient_tolerance;
  solver_options.parameter_tolerance = options.parameter_tolerance;
  solver_options.num_threads = options.num_threads;
  solver_options.initial_trust_region_radius = options.initial_trust_region_radius;
  solver_options.max_linear_solver_iterations = options.max_linear_solver_iterations;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  solver_options.update_state_every_iteration = true;
  RecordingCallback callback(x.data(), &last_good, &summary, options.on_iteration);
  solver_options.callbacks.push_back(&callback);

  if (!solver_options.IsValid(&error)) {
    throw InputError("levenberg_marquardt options rejected by Ceres: " + error);
  }

  ceres::Solver::Summary ceres_summary;
  ceres::Solve(solver_options, &ceres_problem, &ceres_summary);
  evaluation_errors.RethrowFirst();

  // Ceres counts iteration 0 (the initial evaluation) in `iterations`.
  summary.Finish(FromCeres(ceres_summary.termination_type),
                 ceres_summary.message + " (linear solver " + ToString(options.linear_solver) +
                     ", " + ToString(dense_linear_algebra) + ", " +
                     std::to_string(ceres_summary.num_successful_steps) + " accepted / " +
                     std::to_string(ceres_summary.num_unsuccessful_steps) + " rejected steps)",
                 std::max(0, static_cast<int>(ceres_summary.iterations.size()) - 1),
                 ceres_summary.total_time_in_seconds);
  summary.initial_cost = ceres_summary.initial_cost;
  summary.final_cost = ceres_summary.final_cost;
  summary.evaluation_seconds = ceres_summary.residual_evaluation_time_in_seconds +
                               ceres_summary.jacobian_evaluation_time_in_seconds;
  summary.linear_solver_seconds = ceres_summary.linear_solver_time_in_seconds;

  if (ceres_summary.IsSolutionUsable()) {
    *theta = x;
  } else {
    *theta = last_good;
    if (summary.log.empty()) {
      // The initial evaluation failed: nothing was accepted.
      summary.initial_cost = std::numeric_limits<double>::quiet_NaN();
      summary.final_cost = std::numeric_limits<double>::quiet_NaN();
    } else {
      double best = summary.log.front().cost;
      for (const auto& entry : summary.log) best = std::min(best, entry.cost);
      summary.final_cost = best;
    }
  }
  return summary;
}

}  // namespace diffeoflow
