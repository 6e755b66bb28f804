#pragma once
// The closed-form ridge: the latent loss R2 with one explicit Euler step and a
// linear field (LatentEulerProblem, docs/design.md §4.2). With A = I the normal
// equations share one m x m matrix across the d output columns:
//
//   (h^2 Psi^T Psi + lambda I + sum_k w_k G_k^T G_k) W = -h Psi^T Y
//
// Psi: N x m, rows psi_i^T = (a_i + b_i)^T; Y: N x d, rows y_i^T;
// W: m x d, theta = vec(W^T). Cost O(N m^2 + m^3), Eigen LLT.
// For a general fixed A, R2 is still linear in W but A mixes the output
// columns (r_i = yA_i + h (a_i^T (x) I + b_i^T (x) A) theta), giving one
// (d m) x (d m) system with Kronecker blocks from the Gram matrix of
// [Pa Pb] (N x 2m):
//   K = h^2 (Saa (x) I + Sab (x) A + Sba (x) A^T + Sbb (x) A^T A)
//       + (lambda I_m + sum_k w_k G_k^T G_k) (x) I_d
//   rhs = -h vec(YA Pa + A^T YA Pb),   YA = [xdot_i + A (x_i - x*)]  (d x N)
// (S (x) B has entry S_jl B_ef at row d*j + e, column d*l + f.)
//
// Learnable A ("alternating the two closed forms"): each round
//   A-step: with W fixed, r_i = u_i + A e_i (u_i = J_i xdot_i,
//           e_i = d(x_i) - z*); the least-squares A over SYMMETRIC
//           matrices solves the Lyapunov equation
//             A C + C A = -(B + B^T),  C = E E^T, B = E U^T,
//           in C's eigenbasis; then A is projected onto {A >= eps I}
//           (eigenvalues clamped to latent_min_eigenvalue: the nearest
//           such matrix in Frobenius norm, not the constrained
//           minimiser, so a round can raise the cost when the clamp is
//           active — the log shows it);
//   W-step: the (d m) system above with the new A.
// It stops after alternation_rounds rounds or when the relative cost
// decrease of a round is below alternation_tolerance.
//
// Determinism: Psi^T Psi (or the [Pa Pb] Gram) is formed by fixed
// 64-column tiles of the upper triangle, each one Eigen GEMM computed
// entirely by one thread; the tile partition does not depend on
// num_threads, so results are bit-identical for any thread count.
#include <Eigen/Core>
#include <string>

#include "problems/losses/fit_problem.hpp"
#include "problems/fields/linear_field.hpp"
#include "solvers/latent_euler_problem.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

struct RidgeOptions {
  int num_threads = 1;  // Gram matrix tiles; results do not depend on it
  bool learn_latent_matrix = false;
  int alternation_rounds = 20;
  double alternation_tolerance = 1e-12;  // relative cost decrease per round
  double latent_min_eigenvalue = 1e-3;   // eps in A >= eps I

  bool IsValid(std::string* error) const;
};

// Solves the problem's R2 in closed form; *theta (resized to P) receives W.
// With learn_latent_matrix the problem's latent matrix is the starting A and
// is replaced by the learned one (so the problem can be handed to LM next);
// the first A-step uses the W in *theta when it has P entries, else W = 0.
// A factorisation failure (normal matrix not positive definite, e.g.
// lambda = 0 with rank-deficient Psi) returns kNumericalFailure and leaves
// *theta unchanged.
SolverSummary SolveRidge(LatentEulerProblem* problem, const RidgeOptions& options,
                         Eigen::VectorXd* theta);

// Convenience: builds the LatentEulerProblem for `field` and `data`, solves
// it and sets the field's parameters. *A (may be null): in, the latent
// matrix (empty = I); out, the matrix used (learned when requested).
SolverSummary SolveRidge(const LatentEulerData& data, const RidgeOptions& options,
                         LinearField* field, Eigen::MatrixXd* A = nullptr);

// Upper-and-lower symmetric Gram matrix X^T X, formed as described above
// (exposed for the tests and the benchmark).
void DeterministicGram(const Eigen::MatrixXd& X, int num_threads, Eigen::MatrixXd* gram);

}  // namespace diffeoflow
