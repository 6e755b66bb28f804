#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

Eigen::VectorXd Normalisation::ToDataset(const Eigen::VectorXd& x_norm) const {
  return ((x_norm.array() + 0.5) * (max - min).array() + min.array()).matrix();
}

Eigen::VectorXd Normalisation::FromDataset(const Eigen::VectorXd& x_shifted) const {
  return ((x_shifted - min).array() / (max - min).array() - 0.5).matrix();
}

int DemonstrationSet::NumPoints() const {
  int n = 0;
  for (const auto& demo : demos) n += static_cast<int>(demo.x.cols());
  return n;
}

namespace {
Eigen::MatrixXd Stack(const DemonstrationSet& set, Eigen::MatrixXd Demonstration::*member) {
  Eigen::MatrixXd stacked(set.Dim(), set.NumPoints());
  Eigen::Index column = 0;
  for (const auto& demo : set.demos) {
    const Eigen::MatrixXd& block = demo.*member;
    stacked.middleCols(column, block.cols()) = block;
    column += block.cols();
  }
  return stacked;
}
}  // namespace

Eigen::MatrixXd DemonstrationSet::StackedPositions() const {
  return Stack(*this, &Demonstration::x);
}

Eigen::MatrixXd DemonstrationSet::StackedVelocities() const {
  return Stack(*this, &Demonstration::x_dot);
}

}  // namespace diffeoflow
