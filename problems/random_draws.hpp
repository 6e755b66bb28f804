#pragma once
// The seeded draws every random choice of a fit is made from (RFF features,
// MLP initial weights, start augmentation's shifts): formulas of the
// generator's raw bits rather than std:: distributions, whose output the
// standard leaves to the library, so that a seed means the same model
// everywhere.
#include <random>

namespace diffeoflow {

// U in (0, 1) from the top 53 bits: never 0 or 1, so log(U) is finite.
inline double OpenUniform(std::mt19937_64& rng) {
  return (static_cast<double>(rng() >> 11) + 0.5) * 0x1p-53;
}

}  // namespace diffeoflow
