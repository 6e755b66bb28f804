#pragma once
// The one block "quadratic", 1/2 |r|^2 quadratic in theta_field and evaluated without the flow
// (docs/design.md §2.4, §2.5):
//
//   Tikhonov         r = sqrt(tikhonov) theta_field,   1/2 |r|^2 = tikhonov/2 |theta_field|^2
//   linear field     r = W^T L (d x m entries),        tikhonov I + Q = L L^T,
//   with smoothness  1/2 |W^T L|_F^2 = tikhonov/2 |W|^2 + 1/2 sum_c W_c^T Q W_c
//
// where W (m x d, theta_field column-major as d x m W^T) holds a LinearField's weights and Q is
// the collocation Gram (SmoothnessGram): for such a field the smoothness term is quadratic in W
// and joins the Tikhonov term here, at the Tikhonov block's P_field rows, instead of blocks
// that run the field at every collocation point. L is the Cholesky factor, or U S^1/2 from the
// symmetric eigendecomposition Q = U S U^T when the Cholesky fails (tikhonov = 0 and fewer
// collocation rows than features make Q only semi-definite).
//
// Gradient in closed form (ThetaGradient): sqrt(tikhonov) r, or (the d x m map of) r L^T.
#include <Eigen/Core>
#include <memory>
#include <string>

#include "problems/fields/linear_field.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class QuadraticTerm final : public ResidualTerm, public ThetaGradient {
 public:
  // tikhonov/2 |theta_field|^2 (theta_field: the first num_field_parameters entries).
  static std::unique_ptr<QuadraticTerm> Tikhonov(int num_field_parameters, double tikhonov);
  // Tikhonov and the smoothness term of collocation at points (d x n, scale c) for field.
  static std::unique_ptr<QuadraticTerm> LinearSmoothness(const LinearField& field,
                                                         const Eigen::MatrixXd& points,
                                                         const CollocationOptions& collocation,
                                                         double c, double tikhonov);

  int NumBlocks() const override { return 1; }
  int BlockSize(int) const override { return num_field_parameters_; }
  std::string BlockName(int, int) const override { return "quadratic"; }
  bool NeedsModel() const override { return false; }
  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;
  const ThetaGradient* AsThetaGradient() const override { return this; }

  void AddCostAndGradient(int block, const double* theta, double* cost,
                          double* gradient) const override;

 private:
  QuadraticTerm(int num_field_parameters, double tikhonov, int dim, Eigen::MatrixXd factor);

  int num_field_parameters_;
  double tikhonov_;
  int dim_;                  // d (linear form)
  Eigen::MatrixXd factor_;   // L (m x m); empty for sqrt(tikhonov) theta_field
};

}  // namespace diffeoflow
