#pragma once
// A small 2-D model for the model-file and learned-system tests: a field of
// the given type ("rff", "igk", "mlp") with seeded, irrational-looking
// weights (a round trip must keep every bit), RK4 or Euler with 4 steps over
// T = 2, a learned A, a goal off the origin and LASA-like ranges.
#include <Eigen/Core>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "problems/fields/igk_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/model/model.hpp"
#include "problems/fields/rff_field.hpp"

namespace diffeoflow::testing {

inline std::unique_ptr<VectorField> MakeTestField(const std::string& type) {
  std::unique_ptr<VectorField> field;
  if (type == "rff") field = std::make_unique<RffField>(2, 40, 6.0, 17);
  if (type == "igk") {
    field = std::make_unique<IgkField>(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 5, 8.0, 0.1);
  }
  if (type == "mlp") field = std::make_unique<MlpField>(std::vector<int>{2, 8, 8, 2}, 3);
  // Random, irrational-looking weights: the round trip must keep every bit.
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> uniform(-0.05, 0.05);
  Eigen::VectorXd theta(field->NumParameters());
  for (Eigen::Index p = 0; p < theta.size(); ++p) theta[p] = uniform(rng);
  field->SetParameters(theta);
  return field;
}

inline Model MakeTestModel(const std::string& type, const std::string& integrator) {
  Model model;
  model.shape = "test";
  model.field = MakeTestField(type);
  model.flow.integrator = FromString<Integrator>(integrator);
  model.flow.steps = 4;
  model.flow.horizon = 2.0;
  Eigen::MatrixXd L(2, 2);
  L << 1.1, 0.0, 0.3, 0.9;
  model.latent = LatentDynamics(L, 0.01);
  model.goal = Eigen::Vector2d(0.01, -0.02);
  model.normalisation.min = Eigen::Vector2d(-40.0, -10.0);
  model.normalisation.max = Eigen::Vector2d(3.0, 25.0);
  model.provenance = {{"note", "test"}};
  return model;
}

}  // namespace diffeoflow::testing
