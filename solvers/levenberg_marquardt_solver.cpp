#include "solvers/levenberg_marquardt_solver.hpp"

#include <ceres/ceres.h>
#include <dlfcn.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <limits>
#include <exception>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"

// Not every cblas.h the system may select (ATLAS's) declares C linkage.
extern "C" {
#include <cblas.h>
}

// LAPACK's pivoted Cholesky of a positive semidefinite matrix (Fortran
// interface; the trailing argument is the hidden length of uplo).
extern "C" void dpstrf_(const char* uplo, const int* n, double* a, const int* lda, int* piv,
                        int* rank, const double* tol, double* work, int* info,
                        std::size_t uplo_length);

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

// The whole problem as ONE Ceres cost function that hands Ceres a square
// root of the Gauss-Newton model instead of r and J (dense_normal_cholesky
// with LAPACK). Ceres's dense normal Cholesky forms J^T J on one thread with
// the vector ISA it was compiled for, once per trial step; here J^T J is
// formed once per Jacobian by BLAS on num_threads threads (FormGram), and
// Ceres forms the normal equations of a (P + 1) x P matrix instead of N x P.
//
// With G = J^T J = Pi U^T U Pi^T (LAPACK's pivoted Cholesky, rank k, U k x P)
// and g = J^T r:
//   J~ = [U Pi^T; 0],  r~ = [y; 0; rho],  U_11^T y = (Pi^T g)_(1..k),
//   rho^2 = |r|^2 - |y|^2,
// so J~^T J~ = G, J~^T r~ = g and |r~|^2 = |r|^2: |r~ + J~ delta|^2 =
// |r + J delta|^2 for every step delta. Ceres's LM sees the same cost, the
// same quadratic model and the same Jacobi scaling (the column norms of J~
// and J agree), so it takes the same steps up to rounding. J~ is not the
// derivative of r~: nothing in Ceres's LM asks it to be.
// A cost-only evaluation (a trial point) returns r~ = (|r|, 0, ..., 0).
// Rank: dpstrf stops at pivots below P eps max diag(G); the directions it
// drops carry a gradient of at most sqrt(P eps max diag(G)) |r|.
//
// Ceres evaluates its single residual block on one thread at a time, so the
// buffers are members; the blocks of `problem` are evaluated here, on
// num_threads threads taking blocks one at a time.
class GaussNewtonSquareRootCost final : public ceres::CostFunction {
 public:
  // The buffers are made here, at their fixed sizes (the caller has checked
  // N x P and (P + 1) x P against its limit).
  GaussNewtonSquareRootCost(const FitProblem& problem, int num_threads, EvaluationErrors* errors)
      : problem_(problem), num_threads_(num_threads), errors_(errors) {
    const int P = problem.NumParameters();
    offsets_.resize(problem.NumBlocks() + 1, 0);
    for (int b = 0; b < problem.NumBlocks(); ++b) {
      offsets_[b + 1] = offsets_[b] + problem.BlockSize(b);
    }
    set_num_residuals(P + 1);
    mutable_parameter_block_sizes()->push_back(P);
    residuals_.resize(offsets_.back());
    jacobian_.resize(static_cast<std::size_t>(offsets_.back()) * P);
    gram_.resize(static_cast<std::size_t>(P) * P);
    pivots_.resize(P);
    work_.resize(2 * static_cast<std::size_t>(P));
    // The upper triangle's tiles (I, J), I <= J, in row-major order.
    const int num_tiles = (P + kGramTile - 1) / kGramTile;
    for (int I = 0; I < num_tiles; ++I) {
      for (int J = I; J < num_tiles; ++J) gram_tiles_.emplace_back(I, J);
    }
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    try {
      return jacobians && jacobians[0] ? EvaluateModel(parameters[0], residuals, jacobians[0])
                                       : EvaluateCost(parameters[0], residuals);
    } catch (...) {
      errors_->Record(std::current_exception());
      return false;
    }
  }

  // Time spent forming and factoring J^T J (inside Ceres's Jacobian
  // evaluations): the solve books it as linear solver time.
  double normal_equations_seconds() const { return normal_equations_seconds_; }

 private:
  // r (and J, row-major N x P, when jacobian is non-null) from every block.
  bool EvaluateBlocks(const double* theta, double* jacobian) const {
    const int P = problem_.NumParameters();
    std::atomic<bool> ok{true};
    // A failed block fails the evaluation: the others are not started (as
    // Ceres does; a trial point far off can make every block slow to fail).
    ParallelForEach(problem_.NumBlocks(), num_threads_, [&](int b) {
      if (!ok) return;
      double* rows = jacobian ? jacobian + static_cast<std::ptrdiff_t>(offsets_[b]) * P : nullptr;
      if (!problem_.EvaluateBlock(b, theta, residuals_.data() + offsets_[b], rows)) ok = false;
    });
    return ok && residuals_.allFinite();
  }

  // The upper triangle of G = J^T J, one single-threaded BLAS call per
  // kGramTile x kGramTile tile (dsyrk on the diagonal, dgemm above it),
  // taken by num_threads threads one at a time. The tiles do not depend on
  // the thread count, so neither do the bits; and OpenBLAS's own threads,
  // which spin for a while after each call, never compete with the
  // evaluation threads.
  void FormGram(int P, int N) const {
    const double* Jt = jacobian_.data();
    ParallelForEach(static_cast<int>(gram_tiles_.size()), num_threads_, [&](int k) {
      const auto [I, J] = gram_tiles_[k];
      const int i0 = I * kGramTile, j0 = J * kGramTile;
      const int ni = std::min(kGramTile, P - i0), nj = std::min(kGramTile, P - j0);
      double* tile = gram_.data() + i0 + static_cast<std::ptrdiff_t>(j0) * P;
      if (I == J) {
        cblas_dsyrk(CblasColMajor, CblasUpper, CblasNoTrans, ni, N, 1.0, Jt + i0, P, 0.0, tile, P);
      } else {
        cblas_dgemm(CblasColMajor, CblasNoTrans, CblasTrans, ni, nj, N, 1.0, Jt + i0, P, Jt + j0,
                    P, 0.0, tile, P);
      }
    });
  }

  bool EvaluateCost(const double* theta, double* residuals) const {
    if (!EvaluateBlocks(theta, nullptr)) return false;
    const int P = problem_.NumParameters();
    std::fill(residuals, residuals + P + 1, 0.0);
    residuals[0] = residuals_.norm();
    return true;
  }

  bool EvaluateModel(const double* theta, double* residuals, double* jacobian) const {
    const int P = problem_.NumParameters();
    const int N = offsets_.back();
    if (!EvaluateBlocks(theta, jacobian_.data())) return false;
    const Stopwatch stopwatch;
    // Column-major, the row-major N x P Jacobian is J^T (P x N): G = J^T J
    // in the upper triangle, g = J^T r.
    FormGram(P, N);
    Eigen::VectorXd g(P);
    cblas_dgemv(CblasColMajor, CblasNoTrans, P, N, 1.0, jacobian_.data(), P, residuals_.data(), 1,
                0.0, g.data(), 1);
    int rank = 0, info = 0;
    const double tolerance = -1.0;  // LAPACK's default: P eps max diag(G)
    dpstrf_("U", &P, gram_.data(), &P, pivots_.data(), &rank, &tolerance, work_.data(), &info, 1);
    if (info < 0 || !g.allFinite()) return false;
    // y from U_11^T y = (Pi^T g)_(1..k); PIV(j) = column of G in pivot j (1-based).
    Eigen::VectorXd y(rank);
    for (int j = 0; j < rank; ++j) y[j] = g[pivots_[j] - 1];
    if (rank > 0) {
      cblas_dtrsv(CblasColMajor, CblasUpper, CblasTrans, CblasNonUnit, rank, gram_.data(), P,
                  y.data(), 1);
    }
    std::fill(residuals, residuals + P + 1, 0.0);
    for (int j = 0; j < rank; ++j) residuals[j] = y[j];
    residuals[P] = std::sqrt(std::max(0.0, residuals_.squaredNorm() - y.squaredNorm()));
    // Row j of J~ (row-major): U(j, l) in column PIV(l) - 1, for l >= j.
    std::fill(jacobian, jacobian + static_cast<std::size_t>(P + 1) * P, 0.0);
    for (int l = 0; l < P; ++l) {
      const int column = pivots_[l] - 1;
      for (int j = 0; j <= std::min(l, rank - 1); ++j) {
        jacobian[static_cast<std::size_t>(j) * P + column] =
            gram_[static_cast<std::size_t>(l) * P + j];
      }
    }
    normal_equations_seconds_ += stopwatch.Seconds();
    return std::isfinite(residuals[P]) && y.allFinite();
  }

  static constexpr int kGramTile = 128;

  const FitProblem& problem_;
  int num_threads_;
  EvaluationErrors* errors_;
  std::vector<int> offsets_;  // block b: rows [offsets_[b], offsets_[b + 1])
  std::vector<std::pair<int, int>> gram_tiles_;
  mutable Eigen::VectorXd residuals_;
  mutable std::vector<double> jacobian_, gram_, work_;
  mutable std::vector<int> pivots_;
  mutable double normal_equations_seconds_ = 0.0;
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

  // Ceres holds the whole Jacobian (the square-root model below: the fit's
  // N x P here and Ceres's (P + 1) x P); its size is checked before it is made.
  constexpr double kMaxJacobianEntries = 1u << 30;
  if (static_cast<double>(std::max(summary.num_residuals, P + 1)) * P > kMaxJacobianEntries) {
    throw InputError("the fit has " + std::to_string(summary.num_residuals) + " residuals and " +
                     std::to_string(P) +
                     " parameters, a Jacobian larger than the limit of 2^30 entries: use fewer "
                     "features (or smaller layers) or fewer collocation points");
  }

  const DenseLinearAlgebra dense_linear_algebra =
      ResolveDenseLinearAlgebra(options.dense_linear_algebra);
  const bool square_root_model = options.linear_solver == LinearSolverType::kDenseNormalCholesky &&
                                 dense_linear_algebra == DenseLinearAlgebra::kLapack;
  EvaluationErrors evaluation_errors;
  ceres::Problem::Options problem_options;
  // The Ceres problem must not outlive `problem`; it owns only the wrappers.
  ceres::Problem ceres_problem(problem_options);
  const GaussNewtonSquareRootCost* square_root_cost = nullptr;
  if (square_root_model) {
    auto* cost = new GaussNewtonSquareRootCost(problem, options.num_threads, &evaluation_errors);
    square_root_cost = cost;
    ceres_problem.AddResidualBlock(cost, nullptr, x.data());
  } else {
    for (int b = 0; b < problem.NumBlocks(); ++b) {
      ceres_problem.AddResidualBlock(new FitProblemBlockCost(problem, b, &evaluation_errors),
                                     nullptr, x.data());
    }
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
  if (dense_linear_algebra == DenseLinearAlgebra::kLapack) {
    solver_options.dense_linear_algebra_library_type = ceres::LAPACK;
    // The square-root model threads its BLAS calls itself (FormGram).
    SetOpenBlasThreads(square_root_model ? 1 : options.num_threads);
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
  const double normal_equations_seconds =
      square_root_cost ? square_root_cost->normal_equations_seconds() : 0.0;
  summary.evaluation_seconds = ceres_summary.residual_evaluation_time_in_seconds +
                               ceres_summary.jacobian_evaluation_time_in_seconds -
                               normal_equations_seconds;
  summary.linear_solver_seconds =
      ceres_summary.linear_solver_time_in_seconds + normal_equations_seconds;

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
