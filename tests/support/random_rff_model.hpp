#pragma once
// A model on a demonstration set whose field is 20 RFF features (width 6,
// seed 11) with weights drawn uniformly from [-amplitude, amplitude] (seeded):
// a gentle deformation of the identity for small amplitudes, a fold for
// large ones (tests/experiments/figures_command_test.cpp, eval_command_test.cpp).
#include <Eigen/Core>
#include <memory>
#include <random>
#include <string>

#include "problems/data/demonstrations.hpp"
#include "problems/model/model.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow::testing {

inline Model RandomRffModel(const DemonstrationSet& demos, double amplitude,
                            const std::string& integrator, int steps) {
  Model model;
  model.shape = demos.shape;
  model.field = std::make_unique<RffField>(2, 20, 6.0, 11);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> uniform(-amplitude, amplitude);
  Eigen::VectorXd theta(model.field->NumParameters());
  for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = uniform(rng);
  model.field->SetParameters(theta);
  model.flow.integrator = FromString<Integrator>(integrator);
  model.flow.steps = steps;
  model.flow.horizon = 1.0;
  model.goal = demos.goal;
  model.normalisation = demos.normalisation;
  return model;
}

}  // namespace diffeoflow::testing
