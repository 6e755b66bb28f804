#pragma once
// Inducing-state Gaussian kernel field (docs/design.md §1.4):
//   V(s)       = W^T k(s),     k_i(s) = exp(-l |s - c_i|^2),   e_i = s - c_i
//   Dk_ib      = -2 l e_ib k_i
//   D2k_ibc    = (4 l^2 e_ib e_ic - 2 l [b == c]) k_i
// The centres c_i sit on an equally spaced grid over a box enlarged by a
// margin fraction mu on every side:
//   lo_b = lower_b - mu (upper_b - lower_b),  hi_b = upper_b + mu (upper_b - lower_b)
//   coordinate b takes n_b values lo_b + j (hi_b - lo_b) / (n_b - 1), j = 0..n_b-1
//   (n_b = 1 puts the single value at the box centre).
// m = prod_b n_b; centre i has multi-index (j_0, ..., j_{d-1}) with
// i = j_0 + n_0 (j_1 + n_1 (j_2 + ...)): coordinate 0 varies fastest.
// The seed's field: 30 x 30 on [-0.5, 0.5]^2 (mu = 0), l = 60.
//
// Storage: centres m x d column-major (c(i, b) = centres[i + m*b]).
// Parameters as in LinearField: theta[d*i + c] = W(i, c).
//
// The full state (for a model file): d, m, centres (m x d), l, theta (d*m).
// The grid description (box, counts, margin) is metadata: GridSpec() returns
// it when the field was built from a grid (empty counts when it was built
// from explicit centres); restoring from the explicit centres is exact.
//
// Evaluate without D2V takes a fast path (one pass computing e, k, then the
// contraction of feature_contraction.hpp); k uses FastExp (fast_exp.hpp, <= 2 ulp from std::exp).
// AccumulateAdjoint (each stage of the flow's adjoint, e.g. Adam's
// gradient) computes e and k the same way and then one fused pass for
// d <= 3 (Dphi, D2phi never stored); for d > 3, and in ParameterJacobian /
// AccumulateParameterGradient, the LinearField formulas run on Features().
#include <Eigen/Core>
#include <string>
#include <vector>

#include "problems/fields/linear_field.hpp"

namespace diffeoflow {

struct IgkGrid {
  Eigen::VectorXd lower;    // d, the data box
  Eigen::VectorXd upper;    // d, upper > lower
  std::vector<int> counts;  // d, points per coordinate (>= 1)
  double margin = 0.0;      // mu >= 0: fraction of the box width added on each side

  // The grid's centres, m x d, in the order stated above. Throws InputError
  // on inconsistent sizes, upper <= lower, counts < 1 or margin < 0.
  Eigen::MatrixXd Centres() const;
};

class IgkField final : public LinearField {
 public:
  // Centres on the grid; l > 0. W = 0. Throws InputError on a bad grid or l.
  IgkField(const IgkGrid& grid, double l);
  // Convenience: n points per coordinate on the box [lower, upper].
  IgkField(const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, int n_per_dim, double l,
           double margin = 0.0);
  // Explicit centres, m x d (for restoring from a model file). W = 0.
  IgkField(Eigen::MatrixXd centres, double l);

  std::string Name() const override { return "igk"; }
  std::unique_ptr<VectorField> Clone() const override;
  std::unique_ptr<VectorField::Workspace> NewWorkspace() const override;
  std::optional<double> LipschitzBound() const override;

  const Eigen::MatrixXd& Centres() const { return centres_; }
  double L() const { return l_; }
  // The grid this field was built from; counts is empty for explicit centres.
  const IgkGrid& GridSpec() const { return grid_; }

  void Features(const double* s, double* phi, double* Dphi, double* D2phi,
                VectorField::Workspace& workspace) const override;
  void Evaluate(const double* s, double* v, double* DV, double* D2V,
                VectorField::Workspace& workspace) const override;
  void AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                         double* s_bar, double* theta_bar,
                         VectorField::Workspace& workspace) const override;

 private:
  // e = s - c (m x d) and k, into the workspace.
  void Kernels(const double* s, VectorField::Workspace& workspace) const;

  Eigen::MatrixXd centres_;
  double l_;
  IgkGrid grid_;
};

}  // namespace diffeoflow
