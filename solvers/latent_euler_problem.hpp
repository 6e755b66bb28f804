#pragma once
// The latent (equation) loss R2 for a linear field V = W^T phi(s) (RFF, IGK;
// W: m x d) and ONE explicit Euler step, d(x) = x + h W^T phi(x), so that
// J(x) = I + h W^T Dphi(x) and z* = d(x*) (docs/design.md §2.1, §4.2):
//
//   r_i = J(x_i) xdot_i + A (d(x_i) - z*)
//       = xdot_i + A (x_i - x*) + h (W^T a_i + A W^T b_i)
//   a_i = Dphi(x_i) xdot_i,   b_i = phi(x_i) - phi(x*)        (m each)
//
// With A = I this is r_i = y_i + h W^T psi_i, y_i = xdot_i + x_i - x*,
// psi_i = a_i + b_i. The problem is linear least squares in W:
//
//   C(W) = 1/2 sum_i |r_i|^2 + lambda/2 |W|_F^2 + sum_k weight_k/2 |G_k W|_F^2
//
// (the G_k terms: optional quadratic regularisers, e.g. collocation rows).
//
// Parameters: theta[d*j + c] = W(j, c) (LinearField's layout), P = d m.
// Residual blocks, in order:
//   point blocks   chunks of `points_per_block` points; residual d*k + c is
//                  component c of r_i for the k-th point i of the chunk;
//                  Jacobian row d*k + c, column d*j + e:
//                  h (a_ij [c == e] + b_ij A_ce)
//   "tikhonov"     sqrt(lambda) theta (only when lambda > 0)
//   "penalty[k]"   sqrt(weight_k) (G_k W), entry d*row + c (only weight_k > 0)
//
// The feature matrix F = [Pa Pb] (N x 2m; row i is [a_i^T b_i^T]) is formed
// once at construction (in parallel over points, bit-identical for any thread
// count) and shared with the closed-form ridge solver (ridge_solver.hpp).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "problems/losses/fit_problem.hpp"
#include "problems/fields/linear_field.hpp"

namespace diffeoflow {

// Adds weight/2 |G W|_F^2 to the cost; G is (rows x m).
struct QuadraticPenalty {
  Eigen::MatrixXd G;
  double weight = 1.0;
};

struct LatentEulerData {
  Eigen::MatrixXd x;     // d x N positions
  Eigen::MatrixXd xdot;  // d x N velocities
  Eigen::VectorXd goal;  // d, x*
  double h = 1.0;        // Euler step (= T for one step)
  double lambda = 0.0;   // Tikhonov weight on |W|_F^2
  std::vector<QuadraticPenalty> penalties;
};

class LatentEulerProblem final : public FitProblem {
 public:
  // Computes the features of `field` at the data (the field's parameters are
  // not used). A: latent matrix (d x d); empty means the identity. Throws
  // InputError naming the member for inconsistent sizes or non-finite data.
  LatentEulerProblem(const LinearField& field, LatentEulerData data,
                     const Eigen::MatrixXd& A = Eigen::MatrixXd(), int points_per_block = 100,
                     int num_threads = 1);

  int NumParameters() const override { return d_ * m_; }
  int NumBlocks() const override { return static_cast<int>(blocks_.size()); }
  int BlockSize(int block) const override { return blocks_[block].size; }
  std::string BlockName(int block) const override;
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian_row_major) const override;
  // Closed form, no Jacobian: grad (d x m view of theta) =
  //   h (R Pa + A^T R Pb) over the chosen point blocks + lambda W^T
  //   + w_k (W^T G_k^T) G_k for the chosen penalty blocks.
  bool CostAndGradient(const std::vector<int>& blocks, const double* theta, double* cost,
                       double* gradient) const override;

  int Dim() const { return d_; }
  int NumFeatures() const { return m_; }
  int NumPoints() const { return n_; }
  const LatentEulerData& Data() const { return data_; }
  // F = [Pa Pb], N x 2m.
  const Eigen::MatrixXd& Features() const { return features_; }
  const Eigen::MatrixXd& LatentMatrix() const { return A_; }
  // Throws InputError unless A is d x d and finite.
  void SetLatentMatrix(const Eigen::MatrixXd& A);

  // Columns of the residual matrix R (d x N, column i = r_i) and the parts
  // U = [J_i xdot_i] and E = [d(x_i) - z*] (d x N each) at theta; R = U + A E.
  void LatentParts(const double* theta, Eigen::MatrixXd* U, Eigen::MatrixXd* E) const;
  // C(theta) with latent matrix A, in closed form (matrix products).
  double CostWith(const double* theta, const Eigen::MatrixXd& A) const;

 private:
  enum class BlockKind { kPoints, kTikhonov, kPenalty };
  struct Block {
    BlockKind kind;
    int begin;  // first point (kPoints) or penalty index (kPenalty)
    int size;   // residual count
  };

  int d_;
  int m_;
  int n_;
  LatentEulerData data_;
  Eigen::MatrixXd A_;
  Eigen::MatrixXd offsets_;   // d x N, x_i - x*
  Eigen::MatrixXd features_;  // N x 2m
  std::vector<Block> blocks_;
};

}  // namespace diffeoflow
