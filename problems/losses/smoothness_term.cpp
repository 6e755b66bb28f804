#include "problems/losses/smoothness_term.hpp"

#include <cmath>
#include <utility>

namespace diffeoflow {

SmoothnessTerm::SmoothnessTerm(Eigen::MatrixXd points, const CollocationOptions& collocation,
                               double c, int points_per_block)
    : points_(std::move(points), points_per_block),
      dv_weight_(collocation.dv_weight),
      v_weight_(collocation.v_weight),
      c_(c) {}

int SmoothnessTerm::RowsPerPoint() const {
  const int d = static_cast<int>(points_.All().rows());
  return (dv_weight_ > 0.0 ? d * d : 0) + (v_weight_ > 0.0 ? d : 0);
}

std::string SmoothnessTerm::BlockName(int, int global_block) const {
  return IndexedBlockName("smoothness", global_block);
}

void SmoothnessTerm::EvaluateBlock(int block, const TermInput& input, double* residuals,
                                   Eigen::MatrixXd* jacobian) const {
  const PointRange& range = points_.Range(block);
  const VectorField& field = *input.field;
  const int d = field.Dim();
  const int P = input.num_parameters;
  const int P_field = field.NumParameters();
  const int rows_per_point = RowsPerPoint();
  const double dv_scale = std::sqrt(dv_weight_ * c_);
  const double v_scale = std::sqrt(v_weight_ * c_);
  const bool with_dv = dv_weight_ > 0.0;
  const bool with_v = v_weight_ > 0.0;
  auto workspace = field.NewWorkspace();
  Eigen::VectorXd v(d);
  Eigen::MatrixXd DV(d, d);
  Eigen::MatrixXd dV_dtheta, dDV_dtheta;
  if (jacobian) {
    jacobian->setZero(range.count * rows_per_point, P);
    dV_dtheta.resize(d, P_field);
    dDV_dtheta.resize(d * d, P_field);
  }
  for (int k = 0; k < range.count; ++k) {
    const double* s = points_.All().col(range.begin + k).data();
    field.Evaluate(s, v.data(), DV.data(), nullptr, *workspace);
    double* r = residuals + k * rows_per_point;
    int row = k * rows_per_point;
    if (jacobian) {
      field.ParameterJacobian(s, with_v ? dV_dtheta.data() : nullptr,
                              with_dv ? dDV_dtheta.data() : nullptr, *workspace);
    }
    if (with_dv) {
      for (int ab = 0; ab < d * d; ++ab) r[ab] = dv_scale * DV.data()[ab];
      if (jacobian) jacobian->block(row, 0, d * d, P_field) = dv_scale * dDV_dtheta;
      r += d * d;
      row += d * d;
    }
    if (with_v) {
      for (int a = 0; a < d; ++a) r[a] = v_scale * v[a];
      if (jacobian) jacobian->block(row, 0, d, P_field) = v_scale * dV_dtheta;
    }
  }
}

void SmoothnessTerm::AddCostAndFieldGradient(const std::vector<int>& blocks,
                                             const VectorField& field, double* cost,
                                             double* theta_bar) const {
  const int d = field.Dim();
  const double dv_weight = dv_weight_ * c_;
  const double v_weight = v_weight_ * c_;
  auto workspace = field.NewWorkspace();
  Eigen::VectorXd v(d), v_bar(d);
  Eigen::MatrixXd DV(d, d), DV_bar(d, d);
  for (int block : blocks) {
    const PointRange& range = points_.Range(block);
    for (int k = 0; k < range.count; ++k) {
      const double* s = points_.All().col(range.begin + k).data();
      field.Evaluate(s, v.data(), DV.data(), nullptr, *workspace);
      *cost += 0.5 * (dv_weight * DV.squaredNorm() + v_weight * v.squaredNorm());
      v_bar = v_weight * v;
      DV_bar = dv_weight * DV;
      field.AccumulateParameterGradient(s, v_bar.data(), DV_bar.data(), theta_bar, *workspace);
    }
  }
}

}  // namespace diffeoflow
