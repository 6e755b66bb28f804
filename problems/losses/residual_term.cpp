#include "problems/losses/residual_term.hpp"

#include <algorithm>
#include <utility>

namespace diffeoflow {

std::vector<PointRange> SplitIntoBlocks(int n, int per_block) {
  std::vector<PointRange> blocks;
  for (int begin = 0; begin < n; begin += per_block) {
    blocks.push_back({begin, std::min(per_block, n - begin)});
  }
  return blocks;
}

std::string IndexedBlockName(const std::string& name, int global_block) {
  return name + std::string("[").append(std::to_string(global_block)).append("]");
}

DemonstrationPointTerm::DemonstrationPointTerm(std::string name, Eigen::MatrixXd x,
                                               Eigen::MatrixXd x_dot, Eigen::VectorXd goal,
                                               const Flow& flow, int points_per_block)
    : name_(std::move(name)),
      x_(std::move(x)),
      x_dot_(std::move(x_dot)),
      goal_(std::move(goal)),
      flow_(flow),
      blocks_(SplitIntoBlocks(static_cast<int>(x_.cols()), points_per_block)) {}

int DemonstrationPointTerm::BlockSize(int block) const {
  return blocks_[block].count * static_cast<int>(x_.rows());
}

std::string DemonstrationPointTerm::BlockName(int, int global_block) const {
  return IndexedBlockName(name_, global_block);
}

}  // namespace diffeoflow
