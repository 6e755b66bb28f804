#pragma once
// A fit config small enough for a unit test: the embedded synthetic shape,
// m = 100 RFF features, l = 10, 10 LM iterations, an 11 x 11 certificate.
#include "experiments/fitting/fit_config.hpp"

namespace diffeoflow::testing {

inline FitConfig SmallSyntheticConfig() {
  FitConfig config;
  config.shape = "synthetic";
  config.features = 100;
  config.width = 10.0;
  config.iterations = 10;
  config.threads = 2;
  config.certify_resolution = 11;
  return config;
}

}  // namespace diffeoflow::testing
