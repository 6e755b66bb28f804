#include "problems/losses/residual_term.hpp"

#include <algorithm>
#include <utility>

namespace diffeoflow {

PointBlocks::PointBlocks(Eigen::MatrixXd points, int per_block) : points_(std::move(points)) {
  const int n = static_cast<int>(points_.cols());
  for (int begin = 0; begin < n; begin += per_block) {
    ranges_.push_back({begin, std::min(per_block, n - begin)});
  }
}

std::string IndexedBlockName(const std::string& name, int global_block) {
  return name + std::string("[").append(std::to_string(global_block)).append("]");
}

DemonstrationPointTerm::DemonstrationPointTerm(std::string name, Eigen::MatrixXd x,
                                               Eigen::MatrixXd x_dot, Eigen::VectorXd goal,
                                               const Flow& flow, int points_per_block)
    : name_(std::move(name)),
      x_(std::move(x), points_per_block),
      x_dot_(std::move(x_dot)),
      goal_(std::move(goal)),
      flow_(flow) {}

int DemonstrationPointTerm::BlockSize(int block) const {
  return x_.Count(block) * static_cast<int>(x_.All().rows());
}

std::string DemonstrationPointTerm::BlockName(int, int global_block) const {
  return IndexedBlockName(name_, global_block);
}

}  // namespace diffeoflow
