#include "solvers/ridge_solver.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstdio>
#include <limits>

#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"

namespace diffeoflow {

bool RidgeOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (num_threads < 1) return fail("num_threads must be >= 1");
  if (alternation_rounds < 1) return fail("alternation_rounds must be >= 1");
  if (!(alternation_tolerance >= 0)) return fail("alternation_tolerance must be >= 0");
  if (!(latent_min_eigenvalue > 0) || !std::isfinite(latent_min_eigenvalue))
    return fail("latent_min_eigenvalue must be positive and finite");
  return true;
}

void DeterministicGram(const Eigen::MatrixXd& X, int num_threads, Eigen::MatrixXd* gram) {
  constexpr int kTile = 64;
  const int n = static_cast<int>(X.cols());
  gram->resize(n, n);
  const int num_tiles = (n + kTile - 1) / kTile;
  // Tile t costs ~ t (upper triangle); ordering 0, T-1, 1, T-2, ... gives
  // ParallelFor's contiguous chunks similar work. The partition into tiles
  // is fixed, so each entry's arithmetic never depends on num_threads.
  ParallelFor(num_tiles, num_threads, [&](int begin, int end, int) {
    for (int k = begin; k < end; ++k) {
      const int tile = (k % 2 == 0) ? k / 2 : num_tiles - 1 - k / 2;
      const int c0 = tile * kTile;
      const int w = std::min(kTile, n - c0);
      gram->block(0, c0, c0 + w, w).noalias() =
          X.leftCols(c0 + w).transpose() * X.middleCols(c0, w);
    }
  });
  for (int j = 0; j < n; ++j)
    for (int i = j + 1; i < n; ++i) (*gram)(i, j) = (*gram)(j, i);
}

namespace {

// lambda I + sum_k w_k G_k^T G_k (m x m).
Eigen::MatrixXd Regulariser(const LatentEulerProblem& problem) {
  const int m = problem.NumFeatures();
  Eigen::MatrixXd reg = problem.Data().lambda * Eigen::MatrixXd::Identity(m, m);
  for (const auto& penalty : problem.Data().penalties) {
    reg.noalias() += penalty.weight * penalty.G.transpose() * penalty.G;
  }
  return reg;
}

// |grad C|_2 at theta with latent matrix A, from the closed form
// grad (d x m) = h (R Pa + A^T R Pb) + lambda W^T + sum_k w_k W^T G_k^T G_k.
double GradientNorm(const LatentEulerProblem& problem, const Eigen::VectorXd& theta,
                    const Eigen::MatrixXd& A) {
  const int d = problem.Dim(), m = problem.NumFeatures();
  Eigen::MatrixXd U, E;
  problem.LatentParts(theta.data(), &U, &E);
  U.noalias() += A * E;  // R
  const auto& F = problem.Features();
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta.data(), d, m);
  Eigen::MatrixXd grad = problem.Data().h * (U * F.leftCols(m));
  grad.noalias() += problem.Data().h * A.transpose() * (U * F.rightCols(m));
  grad += problem.Data().lambda * Wt;
  for (const auto& penalty : problem.Data().penalties) {
    grad.noalias() += penalty.weight * (Wt * penalty.G.transpose()) * penalty.G;
  }
  return grad.norm();
}

// W-step for A = I: one m x m system shared by the d columns. Returns false
// if the factorisation fails.
bool SolveIdentityW(const LatentEulerProblem& problem, int num_threads, Eigen::VectorXd* theta) {
  const int d = problem.Dim(), m = problem.NumFeatures();
  const double h = problem.Data().h;
  const auto& F = problem.Features();
  const Eigen::MatrixXd Psi = F.leftCols(m) + F.rightCols(m);
  Eigen::MatrixXd M;
  DeterministicGram(Psi, num_threads, &M);
  M *= h * h;
  M += Regulariser(problem);
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(d * m);
  Eigen::MatrixXd U, E;
  problem.LatentParts(zero.data(), &U, &E);
  U += E;  // Y^T (d x N)
  const Eigen::MatrixXd rhs = -h * (Psi.transpose() * U.transpose());  // m x d
  Eigen::LLT<Eigen::MatrixXd> llt(M);
  if (llt.info() != Eigen::Success) return false;
  const Eigen::MatrixXd W = llt.solve(rhs);
  if (!W.allFinite()) return false;
  theta->resize(d * m);
  Eigen::Map<Eigen::MatrixXd>(theta->data(), d, m) = W.transpose();
  return true;
}

// W-step for a general A: the (d m) x (d m) Kronecker system. S is the Gram
// matrix of [Pa Pb] (2m x 2m).
bool SolveGeneralW(const LatentEulerProblem& problem, const Eigen::MatrixXd& S,
                   const Eigen::MatrixXd& reg, const Eigen::MatrixXd& A, Eigen::VectorXd* theta) {
  const int d = problem.Dim(), m = problem.NumFeatures();
  const double h = problem.Data().h, h2 = h * h;
  const Eigen::MatrixXd AtA = A.transpose() * A;
  Eigen::MatrixXd K(d * m, d * m);
  for (int l = 0; l < m; ++l) {
    for (int j = 0; j < m; ++j) {
      const double saa = S(j, l), sab = S(j, m + l), sba = S(m + j, l), sbb = S(m + j, m + l);
      for (int f = 0; f < d; ++f)
        for (int e = 0; e < d; ++e)
          K(d * j + e, d * l + f) =
              h2 * ((e == f ? saa : 0.0) + sab * A(e, f) + sba * A(f, e) + sbb * AtA(e, f)) +
              (e == f ? reg(j, l) : 0.0);
    }
  }
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(d * m);
  Eigen::MatrixXd U, E;
  problem.LatentParts(zero.data(), &U, &E);
  U.noalias() += A * E;  // YA (d x N)
  const auto& F = problem.Features();
  Eigen::MatrixXd rhs = -h * (U * F.leftCols(m));
  rhs.noalias() += -h * A.transpose() * (U * F.rightCols(m));
  Eigen::LLT<Eigen::MatrixXd> llt(K);
  if (llt.info() != Eigen::Success) return false;
  *theta = llt.solve(Eigen::Map<const Eigen::VectorXd>(rhs.data(), d * m));
  return theta->allFinite();
}

// A-step: least-squares symmetric A for fixed W (Lyapunov equation in C's
// eigenbasis), then eigenvalues clamped to >= eps.
bool SolveLatentMatrix(const LatentEulerProblem& problem, const Eigen::VectorXd& theta, double eps,
                       Eigen::MatrixXd* A) {
  Eigen::MatrixXd U, E;
  problem.LatentParts(theta.data(), &U, &E);
  const Eigen::MatrixXd C = E * E.transpose();
  const Eigen::MatrixXd B = E * U.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig_c(C);
  if (eig_c.info() != Eigen::Success) return false;
  const Eigen::VectorXd c = eig_c.eigenvalues();
  const Eigen::MatrixXd& Q = eig_c.eigenvectors();
  // E E^T must be positive definite (the offsets d(x_i) - z* span R^d).
  if (!(c.minCoeff() > 1e-14 * std::max(1.0, c.maxCoeff()))) return false;
  Eigen::MatrixXd At = -(Q.transpose() * (B + B.transpose()) * Q);
  for (int p = 0; p < At.rows(); ++p)
    for (int q = 0; q < At.cols(); ++q) At(p, q) /= c[p] + c[q];
  Eigen::MatrixXd Asym = Q * At * Q.transpose();
  Asym = 0.5 * (Asym + Asym.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig_a(Asym);
  if (eig_a.info() != Eigen::Success) return false;
  const Eigen::VectorXd clamped = eig_a.eigenvalues().cwiseMax(eps);
  *A = eig_a.eigenvectors() * clamped.asDiagonal() * eig_a.eigenvectors().transpose();
  *A = 0.5 * (*A + A->transpose());
  return A->allFinite();
}

}  // namespace

SolverSummary SolveRidge(LatentEulerProblem* problem, const RidgeOptions& options,
                         Eigen::VectorXd* theta) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("ridge options: " + error);
  if (problem == nullptr || theta == nullptr) throw InputError("ridge: null problem or theta");
  const Stopwatch stopwatch;
  const int P = problem->NumParameters();

  SolverSummary summary;
  summary.solver = options.learn_latent_matrix ? "ridge_alternating" : "ridge";
  summary.num_parameters = P;
  summary.num_residuals = problem->NumResiduals();

  Eigen::VectorXd x = theta->size() == P ? *theta : Eigen::VectorXd::Zero(P);
  Eigen::MatrixXd A = problem->LatentMatrix();
  summary.initial_cost = problem->CostWith(x.data(), A);
  summary.log.push_back(
      {0, summary.initial_cost, GradientNorm(*problem, x, A), 0.0, stopwatch.Seconds()});

  auto finish = [&](TerminationType type, std::string message, int rounds) {
    return summary.Finish(type, std::move(message), rounds, stopwatch.Seconds());
  };
  char buffer[256];
  auto factorisation_failure = [&](int round) {
    std::snprintf(buffer, sizeof(buffer),
                  "round %d: the normal matrix is not positive definite (lambda = %g); "
                  "increase lambda",
                  round, problem->Data().lambda);
    summary.final_cost = summary.initial_cost;
    return finish(TerminationType::kNumericalFailure, buffer, round);
  };

  const bool identity = A.isIdentity(0.0);
  if (!options.learn_latent_matrix && identity) {
    Eigen::VectorXd solution;
    if (!SolveIdentityW(*problem, options.num_threads, &solution)) return factorisation_failure(1);
    const double step = (solution - x).norm();
    *theta = solution;
    summary.final_cost = problem->CostWith(theta->data(), A);
    summary.log.push_back({1, summary.final_cost, GradientNorm(*problem, *theta, A), step,
                           stopwatch.Seconds()});
    return finish(TerminationType::kConverged, "closed form (A = I, shared m x m system)", 1);
  }

  Eigen::MatrixXd S;
  DeterministicGram(problem->Features(), options.num_threads, &S);
  const Eigen::MatrixXd reg = Regulariser(*problem);
  double cost = summary.initial_cost;
  const int rounds = options.learn_latent_matrix ? options.alternation_rounds : 1;
  for (int round = 1; round <= rounds; ++round) {
    if (options.learn_latent_matrix) {
      if (!SolveLatentMatrix(*problem, x, options.latent_min_eigenvalue, &A)) {
        std::snprintf(buffer, sizeof(buffer),
                      "round %d: the A-step failed (the offsets d(x_i) - z* do not span R^d)",
                      round);
        *theta = x;
        summary.final_cost = cost;
        return finish(TerminationType::kNumericalFailure, buffer, round - 1);
      }
    }
    Eigen::VectorXd solution;
    if (!SolveGeneralW(*problem, S, reg, A, &solution)) {
      *theta = x;
      summary.final_cost = cost;
      if (round == 1) return factorisation_failure(round);
      std::snprintf(buffer, sizeof(buffer),
                    "round %d: the normal matrix is not positive definite (lambda = %g)", round,
                    problem->Data().lambda);
      return finish(TerminationType::kNumericalFailure, buffer, round - 1);
    }
    const double step = (solution - x).norm();
    x = solution;
    const double new_cost = problem->CostWith(x.data(), A);
    summary.log.push_back(
        {round, new_cost, GradientNorm(*problem, x, A), step, stopwatch.Seconds()});
    const double decrease = (cost - new_cost) / std::max(cost, std::numeric_limits<double>::min());
    cost = new_cost;
    if (options.learn_latent_matrix) problem->SetLatentMatrix(A);
    if (options.learn_latent_matrix && round < rounds &&
        decrease < options.alternation_tolerance) {
      *theta = x;
      summary.final_cost = cost;
      std::snprintf(buffer, sizeof(buffer),
                    "alternation stopped at round %d: relative cost decrease %.3e < %.3e", round,
                    decrease, options.alternation_tolerance);
      return finish(TerminationType::kConverged, buffer, round);
    }
  }
  *theta = x;
  summary.final_cost = cost;
  if (!options.learn_latent_matrix) {
    return finish(TerminationType::kConverged, "closed form (fixed A, (d m) x (d m) system)", 1);
  }
  std::snprintf(buffer, sizeof(buffer), "alternation used all %d rounds", rounds);
  return finish(TerminationType::kMaxIterations, buffer, rounds);
}

SolverSummary SolveRidge(const LatentEulerData& data, const RidgeOptions& options,
                         LinearField* field, Eigen::MatrixXd* A) {
  if (field == nullptr) throw InputError("ridge: null field");
  LatentEulerProblem problem(*field, data, A ? *A : Eigen::MatrixXd(), 100, options.num_threads);
  Eigen::VectorXd theta = field->Parameters();
  SolverSummary summary = SolveRidge(&problem, options, &theta);
  if (summary.IsSolutionUsable()) field->SetParameters(theta);
  if (A) *A = problem.LatentMatrix();
  return summary;
}

}  // namespace diffeoflow
