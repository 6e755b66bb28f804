#include "solvers/latent_euler_problem.hpp"

#include <cmath>
#include <memory>

#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"

namespace diffeoflow {

namespace {

void Require(bool condition, const std::string& message) {
  if (!condition) throw InputError("latent_euler: " + message);
}

using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace

LatentEulerProblem::LatentEulerProblem(const LinearField& field, LatentEulerData data,
                                       const Eigen::MatrixXd& A, int points_per_block,
                                       int num_threads)
    : d_(field.Dim()),
      m_(field.NumFeatures()),
      n_(static_cast<int>(data.x.cols())),
      data_(std::move(data)) {
  Require(data_.x.rows() == d_, "x must have " + std::to_string(d_) + " rows (the field's dimension), has " +
                                    std::to_string(data_.x.rows()));
  Require(n_ >= 1, "x has no points");
  Require(data_.xdot.rows() == d_ && data_.xdot.cols() == n_, "xdot must be the same shape as x");
  Require(data_.goal.size() == d_, "goal must have " + std::to_string(d_) + " entries");
  Require(data_.x.allFinite() && data_.xdot.allFinite() && data_.goal.allFinite(),
          "x, xdot and goal must be finite");
  Require(std::isfinite(data_.h) && data_.h != 0.0, "h must be finite and nonzero");
  Require(std::isfinite(data_.lambda) && data_.lambda >= 0.0, "lambda must be >= 0");
  for (std::size_t k = 0; k < data_.penalties.size(); ++k) {
    const auto& penalty = data_.penalties[k];
    Require(penalty.G.cols() == m_, "penalties[" + std::to_string(k) + "].G must have " +
                                        std::to_string(m_) + " columns (the feature count)");
    Require(penalty.G.allFinite() && std::isfinite(penalty.weight) && penalty.weight >= 0.0,
            "penalties[" + std::to_string(k) + "] must be finite with weight >= 0");
  }
  Require(points_per_block >= 1, "points_per_block must be >= 1");
  Require(num_threads >= 1, "num_threads must be >= 1");
  SetLatentMatrix(A.size() == 0 ? Eigen::MatrixXd::Identity(d_, d_) : A);

  offsets_ = data_.x.colwise() - data_.goal;

  // Features: each point writes only its own row, so F is identical for any
  // thread count.
  features_.resize(n_, 2 * m_);
  auto goal_workspace = field.NewWorkspace();
  Eigen::VectorXd phi_goal(m_);
  field.Features(data_.goal.data(), phi_goal.data(), nullptr, nullptr, *goal_workspace);
  ParallelFor(n_, num_threads, [&](int begin, int end, int) {
    auto workspace = field.NewWorkspace();
    Eigen::VectorXd phi(m_);
    Eigen::MatrixXd Dphi(m_, d_);
    Eigen::VectorXd a(m_);
    for (int i = begin; i < end; ++i) {
      field.Features(data_.x.col(i).data(), phi.data(), Dphi.data(), nullptr, *workspace);
      a.noalias() = Dphi * data_.xdot.col(i);
      features_.row(i).head(m_) = a.transpose();
      features_.row(i).tail(m_) = (phi - phi_goal).transpose();
    }
  });

  for (int begin = 0; begin < n_; begin += points_per_block) {
    blocks_.push_back({BlockKind::kPoints, begin, d_ * std::min(points_per_block, n_ - begin)});
  }
  if (data_.lambda > 0.0) blocks_.push_back({BlockKind::kTikhonov, 0, d_ * m_});
  for (std::size_t k = 0; k < data_.penalties.size(); ++k) {
    if (data_.penalties[k].weight > 0.0) {
      blocks_.push_back({BlockKind::kPenalty, static_cast<int>(k),
                         d_ * static_cast<int>(data_.penalties[k].G.rows())});
    }
  }
}

void LatentEulerProblem::SetLatentMatrix(const Eigen::MatrixXd& A) {
  Require(A.rows() == d_ && A.cols() == d_ && A.allFinite(),
          "latent matrix A must be a finite " + std::to_string(d_) + " x " + std::to_string(d_) +
              " matrix");
  A_ = A;
}

std::string LatentEulerProblem::BlockName(int block) const {
  const Block& b = blocks_[block];
  switch (b.kind) {
    case BlockKind::kPoints: return "latent_euler[" + std::to_string(b.begin) + "]";
    case BlockKind::kTikhonov: return "tikhonov";
    case BlockKind::kPenalty: return "penalty[" + std::to_string(b.begin) + "]";
  }
  return "unknown";
}

bool LatentEulerProblem::EvaluateBlock(int block, const double* theta, double* residuals,
                                       double* jacobian_row_major) const {
  const Block& b = blocks_[block];
  const int P = d_ * m_;
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d_, m_);
  if (b.kind == BlockKind::kTikhonov) {
    const double s = std::sqrt(data_.lambda);
    Eigen::Map<Eigen::VectorXd>(residuals, P) = s * Eigen::Map<const Eigen::VectorXd>(theta, P);
    if (jacobian_row_major) {
      Eigen::Map<RowMajorMatrix> J(jacobian_row_major, P, P);
      J.setZero();
      J.diagonal().setConstant(s);
    }
    return std::isfinite(Eigen::Map<Eigen::VectorXd>(residuals, P).squaredNorm());
  }
  if (b.kind == BlockKind::kPenalty) {
    const QuadraticPenalty& penalty = data_.penalties[b.begin];
    const int rows = static_cast<int>(penalty.G.rows());
    const double s = std::sqrt(penalty.weight);
    // (G W)^T = W^T G^T, d x rows, column-major = entry d*row + c.
    Eigen::Map<Eigen::MatrixXd>(residuals, d_, rows).noalias() = s * Wt * penalty.G.transpose();
    if (jacobian_row_major) {
      Eigen::Map<RowMajorMatrix> J(jacobian_row_major, d_ * rows, P);
      J.setZero();
      for (int k = 0; k < rows; ++k)
        for (int j = 0; j < m_; ++j)
          for (int c = 0; c < d_; ++c) J(d_ * k + c, d_ * j + c) = s * penalty.G(k, j);
    }
    return std::isfinite(Eigen::Map<Eigen::VectorXd>(residuals, d_ * rows).squaredNorm());
  }

  const int count = b.size / d_;
  const double h = data_.h;
  const auto Pa = features_.block(b.begin, 0, count, m_);
  const auto Pb = features_.block(b.begin, m_, count, m_);
  Eigen::Map<Eigen::MatrixXd> R(residuals, d_, count);
  R.noalias() = data_.xdot.middleCols(b.begin, count);
  R.noalias() += A_ * offsets_.middleCols(b.begin, count);
  R.noalias() += h * Wt * Pa.transpose();
  const Eigen::MatrixXd WtPb = Wt * Pb.transpose();
  R.noalias() += h * A_ * WtPb;
  if (jacobian_row_major) {
    Eigen::Map<RowMajorMatrix> J(jacobian_row_major, b.size, P);
    for (int k = 0; k < count; ++k) {
      for (int c = 0; c < d_; ++c) {
        double* row = J.row(d_ * k + c).data();
        for (int j = 0; j < m_; ++j) {
          const double a = h * Pa(k, j);
          const double bb = h * Pb(k, j);
          for (int e = 0; e < d_; ++e) row[d_ * j + e] = (c == e ? a : 0.0) + bb * A_(c, e);
        }
      }
    }
  }
  return R.allFinite();
}

bool LatentEulerProblem::CostAndGradient(const std::vector<int>& blocks, const double* theta,
                                         double* cost, double* gradient) const {
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d_, m_);
  Eigen::Map<Eigen::MatrixXd> grad(gradient, d_, m_);
  grad.setZero();
  *cost = 0.0;
  Eigen::MatrixXd R;
  const int count = blocks.empty() ? NumBlocks() : static_cast<int>(blocks.size());
  for (int k = 0; k < count; ++k) {
    const Block& b = blocks_[blocks.empty() ? k : blocks[k]];
    if (b.kind == BlockKind::kTikhonov) {
      *cost += 0.5 * data_.lambda * Wt.squaredNorm();
      grad += data_.lambda * Wt;
    } else if (b.kind == BlockKind::kPenalty) {
      const QuadraticPenalty& penalty = data_.penalties[b.begin];
      const Eigen::MatrixXd WtGt = Wt * penalty.G.transpose();
      *cost += 0.5 * penalty.weight * WtGt.squaredNorm();
      grad.noalias() += penalty.weight * WtGt * penalty.G;
    } else {
      const int n = b.size / d_;
      const double h = data_.h;
      const auto Pa = features_.block(b.begin, 0, n, m_);
      const auto Pb = features_.block(b.begin, m_, n, m_);
      R = data_.xdot.middleCols(b.begin, n);
      R.noalias() += A_ * offsets_.middleCols(b.begin, n);
      R.noalias() += h * Wt * Pa.transpose();
      R.noalias() += h * A_ * (Wt * Pb.transpose());
      *cost += 0.5 * R.squaredNorm();
      grad.noalias() += h * R * Pa;
      grad.noalias() += h * A_.transpose() * (R * Pb);
    }
  }
  return std::isfinite(*cost) && grad.allFinite();
}

void LatentEulerProblem::LatentParts(const double* theta, Eigen::MatrixXd* U,
                                     Eigen::MatrixXd* E) const {
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d_, m_);
  *U = data_.xdot;
  U->noalias() += data_.h * Wt * features_.leftCols(m_).transpose();
  *E = offsets_;
  E->noalias() += data_.h * Wt * features_.rightCols(m_).transpose();
}

double LatentEulerProblem::CostWith(const double* theta, const Eigen::MatrixXd& A) const {
  Eigen::MatrixXd U, E;
  LatentParts(theta, &U, &E);
  U.noalias() += A * E;
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d_, m_);
  double cost = 0.5 * U.squaredNorm() + 0.5 * data_.lambda * Wt.squaredNorm();
  for (const auto& penalty : data_.penalties) {
    cost += 0.5 * penalty.weight * (penalty.G * Wt.transpose()).squaredNorm();
  }
  return cost;
}

}  // namespace diffeoflow
