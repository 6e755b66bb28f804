#pragma once
// The smoothness term on collocation points s_k (docs/design.md §2.4), for fields that are not
// linear in their parameters (for a LinearField it is quadratic and joins QuadraticTerm):
//
//   dv_weight c/2 sum_k |DV(s_k)|_F^2 + v_weight c/2 sum_k |V(s_k)|^2,   c = N / n,
//
// as rows sqrt(dv_weight c) DV(s_k) (d^2, column-major) then sqrt(v_weight c) V(s_k) (d) per
// point, each only when its weight is positive, in blocks of points_per_block points
// ("smoothness[k]"). It reads the field alone, not the flow: Jacobians from
// VectorField::ParameterJacobian; gradient (FieldGradient) from
// VectorField::AccumulateParameterGradient with v_bar = v_weight c V, DV_bar = dv_weight c DV,
// which forms no d x P Jacobian.
#include <Eigen/Core>
#include <string>
#include <vector>

#include "problems/losses/collocation.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class SmoothnessTerm final : public ResidualTerm, public FieldGradient {
 public:
  // points: d x n collocation points; c = N / n.
  SmoothnessTerm(Eigen::MatrixXd points, const CollocationOptions& collocation, double c,
                 int points_per_block);

  int NumBlocks() const override { return points_.NumBlocks(); }
  int BlockSize(int block) const override { return points_.Count(block) * RowsPerPoint(); }
  std::string BlockName(int block, int global_block) const override;
  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;
  const FieldGradient* AsFieldGradient() const override { return this; }

  void AddCostAndFieldGradient(const std::vector<int>& blocks, const VectorField& field,
                               double* cost, double* theta_bar) const override;

 private:
  int RowsPerPoint() const;

  PointBlocks points_;  // d x n
  double dv_weight_;
  double v_weight_;
  double c_;
};

}  // namespace diffeoflow
