#include "problems/losses/quadratic_term.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <utility>

namespace diffeoflow {

QuadraticTerm::QuadraticTerm(int num_field_parameters, double tikhonov, int dim,
                             Eigen::MatrixXd factor)
    : num_field_parameters_(num_field_parameters),
      tikhonov_(tikhonov),
      dim_(dim),
      factor_(std::move(factor)) {}

std::unique_ptr<QuadraticTerm> QuadraticTerm::Tikhonov(int num_field_parameters,
                                                       double tikhonov) {
  return std::unique_ptr<QuadraticTerm>(
      new QuadraticTerm(num_field_parameters, tikhonov, 0, Eigen::MatrixXd()));
}

std::unique_ptr<QuadraticTerm> QuadraticTerm::LinearSmoothness(
    const LinearField& field, const Eigen::MatrixXd& points,
    const CollocationOptions& collocation, double c, double tikhonov) {
  Eigen::MatrixXd Q = SmoothnessGram(field, points, collocation, c);
  Q.diagonal().array() += tikhonov;
  Eigen::MatrixXd factor;
  Eigen::LLT<Eigen::MatrixXd> llt(Q);
  if (llt.info() == Eigen::Success) {
    factor = llt.matrixL();
  } else {
    // Semi-definite (tikhonov = 0 and fewer collocation rows than
    // features): Q = U S U^T = (U S^1/2)(U S^1/2)^T.
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(Q);
    factor = eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  }
  return std::unique_ptr<QuadraticTerm>(
      new QuadraticTerm(field.NumParameters(), tikhonov, field.Dim(), std::move(factor)));
}

void QuadraticTerm::EvaluateBlock(int, const TermInput& input, double* residuals,
                                  Eigen::MatrixXd* jacobian) const {
  const double* theta = input.theta;
  const int P = input.num_parameters;
  const int P_field = num_field_parameters_;
  if (factor_.size() == 0) {
    const double weight = std::sqrt(tikhonov_);
    for (int p = 0; p < P_field; ++p) residuals[p] = weight * theta[p];
    if (jacobian) {
      jacobian->setZero(P_field, P);
      jacobian->leftCols(P_field).diagonal().setConstant(weight);
    }
    return;
  }
  const int d = dim_;
  const int m = static_cast<int>(factor_.rows());
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d, m);
  // Residual d*j + c = (W^T L)(c, j) = sum_i L(i, j) W(i, c).
  Eigen::Map<Eigen::MatrixXd>(residuals, d, m).noalias() = Wt * factor_;
  if (jacobian) {
    jacobian->setZero(P_field, P);
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < m; ++i) {
        const double value = factor_(i, j);
        if (value == 0.0) continue;
        for (int c = 0; c < d; ++c) (*jacobian)(d * j + c, d * i + c) = value;
      }
    }
  }
}

void QuadraticTerm::AddCostAndGradient(int block, const double* theta, double* cost,
                                       double* gradient) const {
  const int P_field = num_field_parameters_;
  Eigen::VectorXd r(P_field);
  EvaluateBlock(block, TermInput{theta, P_field, nullptr, nullptr}, r.data(), nullptr);
  *cost += 0.5 * r.squaredNorm();
  Eigen::Map<Eigen::VectorXd> grad(gradient, P_field);
  if (factor_.size() == 0) {
    grad += std::sqrt(tikhonov_) * r;
  } else {
    const int m = static_cast<int>(factor_.rows());
    Eigen::Map<Eigen::MatrixXd>(gradient, dim_, m).noalias() +=
        Eigen::Map<const Eigen::MatrixXd>(r.data(), dim_, m) * factor_.transpose();
  }
}

}  // namespace diffeoflow
