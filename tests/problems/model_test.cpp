#include "problems/model.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <random>

#include "integrators/errors.hpp"
#include "problems/igk_field.hpp"
#include "problems/learned_system.hpp"
#include "problems/mlp_field.hpp"
#include "problems/rff_field.hpp"

namespace diffeoflow {
namespace {

std::unique_ptr<VectorField> MakeTestField(const std::string& type) {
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

Model MakeTestModel(const std::string& type, const std::string& integrator) {
  Model model;
  model.shape = "test";
  model.field = MakeTestField(type);
  model.flow.integrator = integrator;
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

class ModelRoundTripTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ModelRoundTripTest, LoadedModelEvaluatesTheSameVelocityBitForBit) {
  Model original = MakeTestModel(GetParam(), "rk4");
  const std::string path = ::testing::TempDir() + "model_" + GetParam() + ".json";
  {
    std::ofstream file(path);
    file << original.ToJson().dump(1);
  }
  LearnedSystem loaded = LearnedSystem::Load(path);
  LearnedSystem direct(MakeTestModel(GetParam(), "rk4"));
  EXPECT_EQ(loaded.model().field->Parameters(), direct.model().field->Parameters());
  EXPECT_EQ(loaded.model().latent.A(), direct.model().latent.A());
  for (double x1 : {-0.4, 0.0, 0.3, 2.5}) {
    for (double x2 : {-0.2, 0.1, -1.5}) {
      const double x[2] = {x1, x2};
      double f_loaded[2], f_direct[2];
      loaded.Velocity(x, f_loaded);
      direct.Velocity(x, f_direct);
      EXPECT_EQ(f_loaded[0], f_direct[0]);
      EXPECT_EQ(f_loaded[1], f_direct[1]);
    }
  }
  std::remove(path.c_str());
}

INSTANTIATE_TEST_SUITE_P(Fields, ModelRoundTripTest, ::testing::Values("rff", "igk", "mlp"));

TEST(LearnedSystemTest, AgreesWithTheNaturalGradientSystem) {
  LearnedSystem system(MakeTestModel("rff", "rk4"));
  const Model& model = system.model();
  const auto flow = MakeFlow(model.flow, 1);
  const NaturalGradientSystem reference(*model.field, *flow, model.goal, model.latent);
  Eigen::Matrix2Xd x(2, 3);
  x << 0.2, -0.3, 1.5, 0.1, 0.4, -2.0;
  const Eigen::MatrixXd expected = reference.Velocity(x);
  for (int i = 0; i < 3; ++i) {
    double f[2];
    system.Velocity(x.col(i).data(), f);
    // Closed-form 2x2 solve vs LU: equal to rounding.
    EXPECT_NEAR(f[0], expected(0, i), 1e-13 * (1 + expected.col(i).norm()));
    EXPECT_NEAR(f[1], expected(1, i), 1e-13 * (1 + expected.col(i).norm()));
  }
  double f_goal[2];
  system.Velocity(model.goal.data(), f_goal);
  EXPECT_EQ(f_goal[0], 0.0);
  EXPECT_EQ(f_goal[1], 0.0);
}

// f in data units is the time derivative of the trajectory mapped to data
// units: along the closed-form rollout x(t) (normalised), x_data(t) =
// ToDataset(x(t)), and (x_data(t + h) - x_data(t - h)) / 2h ~ f_data(x_data(t)).
// h = 1e-4: the trajectory's third derivative is O(1) per unit of time
// here, so the truncation error is ~h^2 = 1e-8 and rounding ~1e-16 / h =
// 1e-12 relative; tolerance 1e-6 of |f_data|, whose entries are O(10) (the
// ranges are 43 and 35).
TEST(LearnedSystemTest, VelocityInDataUnitsIsTheDerivativeOfTheDataUnitTrajectory) {
  LearnedSystem system(MakeTestModel("rff", "rk4"));
  const Model& model = system.model();
  const auto flow = MakeFlow(model.flow, 1);
  const NaturalGradientSystem reference(*model.field, *flow, model.goal, model.latent);
  const InverseMap inverse = [&](const Eigen::MatrixXd& z) { return flow->Inverse(*model.field, z); };
  const double h = 1e-4;
  for (const Eigen::Vector2d& x0 : {Eigen::Vector2d(0.3, -0.2), Eigen::Vector2d(-0.4, 0.35)}) {
    const Eigen::Vector3d t(0.5 - h, 0.5, 0.5 + h);
    const Eigen::MatrixXd path = reference.Rollout(x0, t, inverse);
    const Eigen::VectorXd before = model.normalisation.ToDataset(path.col(0));
    const Eigen::VectorXd at = model.normalisation.ToDataset(path.col(1));
    const Eigen::VectorXd after = model.normalisation.ToDataset(path.col(2));
    const Eigen::VectorXd numeric = (after - before) / (2 * h);
    Eigen::Vector2d f_data, f;
    system.VelocityInDataUnits(at.data(), f_data.data());
    EXPECT_LT((f_data - numeric).norm(), 1e-6 * numeric.norm()) << f_data.transpose() << " vs " << numeric.transpose();
    // And it is f scaled by the ranges, not f itself.
    system.Velocity(path.col(1).data(), f.data());
    EXPECT_GT((f_data - f).norm(), 0.5 * f_data.norm());
  }
  Model bare = MakeTestModel("rff", "rk4");
  bare.normalisation = Normalisation{};
  LearnedSystem without(std::move(bare));
  double x[2] = {0, 0}, f[2];
  EXPECT_THROW(without.VelocityInDataUnits(x, f), InputError);
}

std::string WriteFile(const std::string& name, const std::string& contents) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << contents;
  return path;
}

void ExpectLoadError(const std::string& path, const std::string& fragment) {
  try {
    Model::Load(path);
    ADD_FAILURE() << "no error for " << path;
  } catch (const InputError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(fragment), std::string::npos) << message;
  }
}

TEST(ModelLoadTest, BadFilesGiveErrorsNamingTheFileAndTheKey) {
  ExpectLoadError(::testing::TempDir() + "no_such_model.json", "cannot open");
  ExpectLoadError(WriteFile("not_json.json", "{ this is not json"), "not a valid JSON");
  nlohmann::json good = MakeTestModel("rff", "rk4").ToJson();

  nlohmann::json missing = good;
  missing["field"].erase("beta");
  ExpectLoadError(WriteFile("missing.json", missing.dump()), "field.beta");

  nlohmann::json short_weights = good;
  short_weights["field"]["weights"].erase(0);
  ExpectLoadError(WriteFile("short.json", short_weights.dump()), "field.weights");

  nlohmann::json bad_integrator = good;
  bad_integrator["flow"]["integrator"] = "leapfrog";
  ExpectLoadError(WriteFile("integrator.json", bad_integrator.dump()), "leapfrog");

  nlohmann::json bad_version = good;
  bad_version["version"] = 99;
  ExpectLoadError(WriteFile("version.json", bad_version.dump()), "version");

  nlohmann::json bad_goal = good;
  bad_goal["goal"] = {0.0, "x"};
  ExpectLoadError(WriteFile("goal.json", bad_goal.dump()), "goal");
}

}  // namespace
}  // namespace diffeoflow
