#include "problems/losses/residual_term.hpp"

#include <algorithm>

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

}  // namespace diffeoflow
