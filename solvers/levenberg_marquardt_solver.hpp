#pragma once
// Levenberg-Marquardt on any FitProblem, through Ceres (TRUST_REGION +
// LEVENBERG_MARQUARDT). Each residual block b of the problem becomes one
// ceres::CostFunction of size BlockSize(b) on ONE shared parameter block
// theta (P entries), so Ceres evaluates blocks in parallel (num_threads).
// Per iteration Ceres solves
//
//   (J^T J + mu diag(J^T J)) delta = -J^T r,   J = dr/dtheta (sum_b rows),
//
// with the linear solver chosen below, and accepts the step when the cost
// decreases (mu adapts; 1/mu is the trust-region radius).
// dense_normal_cholesky with LAPACK instead makes the whole problem ONE cost
// function that hands Ceres a square root of the same Gauss-Newton model
// ((P + 1) rows; J^T J formed here by BLAS, threaded on num_threads): the
// same steps to rounding at a fraction of Ceres's cost of forming J^T J
// (docs/design.md §4.3).
//
// Tolerances (Ceres semantics and defaults):
//   function:  |dC| / C          <= function_tolerance   (1e-6)
//   gradient:  max|P(x - g) - x| <= gradient_tolerance   (1e-10)
//   parameter: |delta|           <= parameter_tolerance * (|theta| + parameter_tolerance) (1e-8)
//
// On a Ceres FAILURE or USER_FAILURE theta is the last accepted iterate
// (recorded by an iteration callback), never a rejected trial point.
#include <array>
#include <Eigen/Core>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "problems/losses/fit_problem.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

enum class LinearSolverType {
  kDenseQr,               // Ceres DENSE_QR: QR of the Jacobian, never squares its condition
  kDenseNormalCholesky,   // Ceres DENSE_NORMAL_CHOLESKY: J^T J + Cholesky, exact steps
  kSparseNormalCholesky,  // Ceres SPARSE_NORMAL_CHOLESKY (SuiteSparse CHOLMOD): only for
                          // Jacobians that are actually sparse (docs/design.md §4.3; the
                          // per-iteration costs: BM_LevenbergMarquardt_* in results/benchmarks)
  kCgnr,                  // Ceres CGNR, conjugate gradients on the normal equations,
                          // IDENTITY preconditioner; inexact steps
};
template <>
struct EnumNames<LinearSolverType> {
  static constexpr std::string_view kWhat = "linear_solver";
  static constexpr std::array<std::pair<LinearSolverType, std::string_view>, 4> kValues = {
      {{LinearSolverType::kDenseQr, "dense_qr"},
       {LinearSolverType::kDenseNormalCholesky, "dense_normal_cholesky"},
       {LinearSolverType::kSparseNormalCholesky, "sparse_normal_cholesky"},
       {LinearSolverType::kCgnr, "cgnr"}}};
};

// The dense factorisations behind dense_qr and dense_normal_cholesky.
enum class DenseLinearAlgebra {
  kAuto,    // kLapack when the loaded BLAS is OpenBLAS, else kEigen: the reference
            // BLAS would make LAPACK far slower than Eigen
  kEigen,   // Ceres's Eigen path: single-threaded, the vector ISA Ceres was compiled for
  kLapack,  // LAPACK/BLAS (dgeqrf; for the normal equations dsyrk/dgemm and dpstrf
            // here, dpotrf in Ceres): whatever libblas.so.3 / liblapack.so.3 the
            // system selects; OpenBLAS runs on num_threads threads (dense_qr) or
            // in tiles on num_threads threads (dense_normal_cholesky)
};
template <>
struct EnumNames<DenseLinearAlgebra> {
  static constexpr std::string_view kWhat = "dense_linear_algebra";
  static constexpr std::array<std::pair<DenseLinearAlgebra, std::string_view>, 3> kValues = {
      {{DenseLinearAlgebra::kAuto, "auto"},
       {DenseLinearAlgebra::kEigen, "eigen"},
       {DenseLinearAlgebra::kLapack, "lapack"}}};
};
// kAuto made concrete for this process (eigen or lapack).
DenseLinearAlgebra ResolveDenseLinearAlgebra(DenseLinearAlgebra library);

struct LevenbergMarquardtOptions {
  int max_iterations = 50;
  double function_tolerance = 1e-6;    // Ceres default
  double gradient_tolerance = 1e-10;   // Ceres default
  double parameter_tolerance = 1e-8;   // Ceres default
  // Default: exact steps (DENSE_NORMAL_CHOLESKY). Each LM iteration then
  // solves the damped model exactly, so iteration counts and final costs are
  // reproducible and do not depend on conditioning. CGNR (IDENTITY
  // preconditioner) is faster per iteration at P = 1800 but takes
  // truncated steps that stall on ill-conditioned fits. Measured by
  // solvers_benchmark (LatentEulerProblem N = 1645, RFF m = 900, lambda =
  // 1e-3, 5090 x 1800 Jacobian; the times per iteration and to convergence
  // are in results/benchmarks/README.md, BM_LevenbergMarquardt_Iteration
  // and BM_LevenbergMarquardt_Solve): dense normal Cholesky reached the
  // ridge minimum (relative excess 2e-8) in 7 iterations, while CGNR was
  // still 9e-4 above it after 30 iterations (its CG runs lengthen as the
  // trust region grows).
  // Pick CGNR only for well-conditioned problems (e.g. larger lambda).
  LinearSolverType linear_solver = LinearSolverType::kDenseNormalCholesky;
  DenseLinearAlgebra dense_linear_algebra = DenseLinearAlgebra::kAuto;
  int num_threads = 1;  // residual/Jacobian evaluation threads (and BLAS's, see above)
  double initial_trust_region_radius = 1e4;     // Ceres default (1/mu_0)
  int max_linear_solver_iterations = 500;       // CGNR only (Ceres default)
  IterationObserver on_iteration;               // empty: none

  bool IsValid(std::string* error) const;
};

// Minimises problem's cost starting from *theta (P entries) and leaves the
// solution in *theta. Throws InputError if the options are invalid or theta
// has the wrong size. glog output is silenced (logging_type = SILENT);
// google::InitGoogleLogging is the caller's (the CLI's) business.
SolverSummary SolveLevenbergMarquardt(const FitProblem& problem,
                                      const LevenbergMarquardtOptions& options,
                                      Eigen::VectorXd* theta);

}  // namespace diffeoflow
