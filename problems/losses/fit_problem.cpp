#include "problems/losses/fit_problem.hpp"

#include <numeric>

namespace diffeoflow {

bool FitProblem::CostAndGradient(const std::vector<int>& blocks, const double* theta,
                                 double* cost, double* gradient) const {
  std::vector<int> all;
  if (blocks.empty()) {
    all.resize(NumBlocks());
    std::iota(all.begin(), all.end(), 0);
  }
  const std::vector<int>& chosen = blocks.empty() ? all : blocks;
  const int P = NumParameters();
  Eigen::Map<Eigen::VectorXd> grad(gradient, P);
  grad.setZero();
  *cost = 0.0;
  Eigen::VectorXd r;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> J;
  for (int b : chosen) {
    r.resize(BlockSize(b));
    J.resize(BlockSize(b), P);
    if (!EvaluateBlock(b, theta, r.data(), J.data())) return false;
    *cost += 0.5 * r.squaredNorm();
    grad.noalias() += J.transpose() * r;
  }
  return true;
}

int FitProblem::NumResiduals() const {
  int n = 0;
  for (int b = 0; b < NumBlocks(); ++b) n += BlockSize(b);
  return n;
}

bool FitProblem::Cost(const double* theta, double* cost) const {
  *cost = 0.0;
  Eigen::VectorXd r;
  for (int b = 0; b < NumBlocks(); ++b) {
    r.resize(BlockSize(b));
    if (!EvaluateBlock(b, theta, r.data(), nullptr)) return false;
    *cost += 0.5 * r.squaredNorm();
  }
  return true;
}

}  // namespace diffeoflow
