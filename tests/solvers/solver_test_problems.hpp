#pragma once
// Small FitProblems and a small linear field shared by the solver tests.
//
// LinearLeastSquaresTestProblem: r(theta) = M theta - b, M (n x P) and b
//   random N(0, 1) from a seed, rows split into blocks of `rows_per_block`.
//   Minimiser theta* = (M^T M)^-1 M^T b.
// RosenbrockProblem: r = (10 (x2 - x1^2), 1 - x1), minimum 0 at (1, 1).
// ExponentialFitProblem: r_j = a exp(b t_j) - y_j with y_j = 2 exp(-1.5 t_j),
//   t_j = j / 10, j = 0..19: minimum 0 at (a, b) = (2, -1.5).
// ShiftedQuadraticProblem: r_k = s_k (theta_k - t_k), one block per
//   coordinate; optionally the residual is NaN once theta_0 > nan_above
//   (returning `report_failure ? false : true`, to exercise both contracts).
// GaussianBumpField: V = W^T phi with phi_i(s) = exp(-l |s - c_i|^2),
//   Dphi_ib = -2 l (s - c_i)_b phi_i,
//   D2phi_ibc = (4 l^2 (s - c_i)_b (s - c_i)_c - 2 l [b == c]) phi_i,
//   centres on a g x g grid over [-0.5, 0.5]^2 (d = 2).
#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <string>

#include "problems/losses/fit_problem.hpp"
#include "problems/fields/linear_field.hpp"

namespace diffeoflow::testing {

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

class LinearLeastSquaresTestProblem final : public FitProblem {
 public:
  LinearLeastSquaresTestProblem(int rows, int parameters, int rows_per_block, unsigned seed)
      : M_(rows, parameters), b_(rows), rows_per_block_(rows_per_block) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> normal;
    for (Eigen::Index i = 0; i < M_.size(); ++i) M_.data()[i] = normal(rng);
    for (Eigen::Index i = 0; i < b_.size(); ++i) b_[i] = normal(rng);
  }
  int NumParameters() const override { return static_cast<int>(M_.cols()); }
  int NumBlocks() const override {
    return static_cast<int>((M_.rows() + rows_per_block_ - 1) / rows_per_block_);
  }
  int BlockSize(int block) const override {
    return std::min<int>(rows_per_block_, static_cast<int>(M_.rows()) - block * rows_per_block_);
  }
  std::string BlockName(int block) const override { return "rows[" + std::to_string(block) + "]"; }
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian) const override {
    const int begin = block * rows_per_block_, n = BlockSize(block), P = NumParameters();
    const Eigen::Map<const Eigen::VectorXd> x(theta, P);
    Eigen::Map<Eigen::VectorXd>(residuals, n) = M_.middleRows(begin, n) * x - b_.segment(begin, n);
    if (jacobian) Eigen::Map<RowMajorMatrix>(jacobian, n, P) = M_.middleRows(begin, n);
    return true;
  }
  Eigen::VectorXd Solution() const {
    return (M_.transpose() * M_).ldlt().solve(M_.transpose() * b_);
  }

 private:
  Eigen::MatrixXd M_;
  Eigen::VectorXd b_;
  int rows_per_block_;
};

class RosenbrockProblem final : public FitProblem {
 public:
  int NumParameters() const override { return 2; }
  int NumBlocks() const override { return 1; }
  int BlockSize(int) const override { return 2; }
  std::string BlockName(int) const override { return "rosenbrock"; }
  bool EvaluateBlock(int, const double* x, double* r, double* J) const override {
    r[0] = 10.0 * (x[1] - x[0] * x[0]);
    r[1] = 1.0 - x[0];
    if (J) {
      J[0] = -20.0 * x[0];
      J[1] = 10.0;
      J[2] = -1.0;
      J[3] = 0.0;
    }
    return true;
  }
};

class ExponentialFitProblem final : public FitProblem {
 public:
  int NumParameters() const override { return 2; }
  int NumBlocks() const override { return 2; }
  int BlockSize(int) const override { return 10; }
  std::string BlockName(int block) const override { return "exp[" + std::to_string(block) + "]"; }
  bool EvaluateBlock(int block, const double* x, double* r, double* J) const override {
    for (int k = 0; k < 10; ++k) {
      const double t = (10 * block + k) / 10.0;
      const double e = std::exp(x[1] * t);
      r[k] = x[0] * e - 2.0 * std::exp(-1.5 * t);
      if (J) {
        J[2 * k] = e;
        J[2 * k + 1] = x[0] * t * e;
      }
    }
    return true;
  }
};

class ShiftedQuadraticProblem final : public FitProblem {
 public:
  ShiftedQuadraticProblem(Eigen::VectorXd scale, Eigen::VectorXd target,
                          double nan_above = std::numeric_limits<double>::infinity(),
                          bool report_failure = true)
      : scale_(std::move(scale)), target_(std::move(target)), nan_above_(nan_above),
        report_failure_(report_failure) {}
  int NumParameters() const override { return static_cast<int>(target_.size()); }
  int NumBlocks() const override { return static_cast<int>(target_.size()); }
  int BlockSize(int) const override { return 1; }
  std::string BlockName(int block) const override { return "q[" + std::to_string(block) + "]"; }
  bool EvaluateBlock(int block, const double* x, double* r, double* J) const override {
    const int P = NumParameters();
    if (x[0] > nan_above_) {
      r[0] = std::numeric_limits<double>::quiet_NaN();
      if (J) for (int p = 0; p < P; ++p) J[p] = std::numeric_limits<double>::quiet_NaN();
      return !report_failure_;
    }
    r[0] = scale_[block] * (x[block] - target_[block]);
    if (J) {
      for (int p = 0; p < P; ++p) J[p] = 0.0;
      J[block] = scale_[block];
    }
    return true;
  }
  const Eigen::VectorXd& Target() const { return target_; }

 private:
  Eigen::VectorXd scale_;
  Eigen::VectorXd target_;
  double nan_above_;
  bool report_failure_;
};

class GaussianBumpField final : public LinearField {
 public:
  GaussianBumpField(int grid, double l)
      : LinearField(2, grid * grid), l_(l), centres_(grid * grid, 2) {
    for (int a = 0; a < grid; ++a)
      for (int b = 0; b < grid; ++b) {
        centres_(a * grid + b, 0) = grid == 1 ? 0.0 : -0.5 + a / double(grid - 1);
        centres_(a * grid + b, 1) = grid == 1 ? 0.0 : -0.5 + b / double(grid - 1);
      }
  }
  // Moves centre i (e.g. far away, so that feature i vanishes exactly).
  void SetCentre(int i, double c0, double c1) {
    centres_(i, 0) = c0;
    centres_(i, 1) = c1;
  }
  std::string Name() const override { return "gaussian-bump-test"; }
  std::unique_ptr<VectorField> Clone() const override {
    return std::make_unique<GaussianBumpField>(*this);
  }
  void Features(const double* s, double* phi, double* Dphi, double* D2phi,
                VectorField::Workspace&) const override {
    const int m = m_;
    for (int i = 0; i < m; ++i) {
      const double u0 = s[0] - centres_(i, 0), u1 = s[1] - centres_(i, 1);
      const double p = std::exp(-l_ * (u0 * u0 + u1 * u1));
      phi[i] = p;
      if (Dphi) {
        Dphi[i] = -2.0 * l_ * u0 * p;
        Dphi[i + m] = -2.0 * l_ * u1 * p;
      }
      if (D2phi) {
        const double u[2] = {u0, u1};
        for (int b = 0; b < 2; ++b)
          for (int c = 0; c < 2; ++c)
            D2phi[i + m * (b + 2 * c)] = (4.0 * l_ * l_ * u[b] * u[c] - (b == c ? 2.0 * l_ : 0.0)) * p;
      }
    }
  }

 private:
  double l_;
  Eigen::MatrixXd centres_;  // m x 2
};

// Points from the linear system xdot = -A0 (x - x*) on a jittered set in
// [-0.5, 0.5]^2 (d = 2), N points, fixed seed.
inline void LinearSystemData(const Eigen::Matrix2d& A0, const Eigen::Vector2d& goal, int N,
                             unsigned seed, Eigen::MatrixXd* x, Eigen::MatrixXd* xdot) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-0.5, 0.5);
  x->resize(2, N);
  for (int i = 0; i < N; ++i) x->col(i) = Eigen::Vector2d(uniform(rng), uniform(rng));
  *xdot = -A0 * (x->colwise() - goal);
}

}  // namespace diffeoflow::testing
