#pragma once
// n numbers drawn uniformly from [-1, 1], seeded, for kernel tests that
// compare against a reference written out in the test.
#include <cstddef>
#include <random>
#include <vector>

namespace diffeoflow::testing {

inline std::vector<double> RandomValues(size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<double> values(n);
  for (double& value : values) value = uniform(rng);
  return values;
}

}  // namespace diffeoflow::testing
