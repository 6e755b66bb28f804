#include "problems/model/model.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <random>

#include "integrators/base/errors.hpp"
#include "problems/model/learned_system.hpp"
#include "tests/support/test_model.hpp"

namespace diffeoflow {
namespace {

class ModelRoundTripTest : public ::testing::TestWithParam<std::string> {};

TEST_P(ModelRoundTripTest, LoadedModelEvaluatesTheSameVelocityBitForBit) {
  Model original = testing::MakeTestModel(GetParam(), "rk4");
  const std::string path = ::testing::TempDir() + "model_" + GetParam() + ".json";
  {
    std::ofstream file(path);
    file << original.ToJson().dump(1);
  }
  LearnedSystem loaded = LearnedSystem::Load(path);
  LearnedSystem direct(testing::MakeTestModel(GetParam(), "rk4"));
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

TEST(ModelFormatTest, TheLatentRateRoundTripsInAVersion2FileAndOtherModelsStayVersion1) {
  Model model = testing::MakeTestModel("rff", "rk4");
  EXPECT_EQ(model.ToJson().at("version"), 1);
  EXPECT_FALSE(model.ToJson().at("latent").contains("rate"));
  model.latent.EnableRate(7.5, 0.5);
  const nlohmann::json json = model.ToJson();
  EXPECT_EQ(json.at("version"), 2);
  const Model loaded = Model::FromJson(json, "rate.json");
  ASSERT_TRUE(loaded.latent.has_rate());
  // c and rho are written, log c and log rho fitted: equal to rounding.
  EXPECT_TRUE(loaded.latent.Parameters().isApprox(model.latent.Parameters(), 1e-15));
  LearnedSystem with_rate(Model::FromJson(json, "rate.json"));
  LearnedSystem without(testing::MakeTestModel("rff", "rk4"));
  const double x[2] = {0.3, -0.2};
  double f[2], f_without[2];
  with_rate.Velocity(x, f);
  without.Velocity(x, f_without);
  EXPECT_NE(f[0], f_without[0]);  // the rate is read, not dropped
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
  nlohmann::json good = testing::MakeTestModel("rff", "rk4").ToJson();

  nlohmann::json missing = good;
  missing["field"].erase("beta");
  ExpectLoadError(WriteFile("missing.json", missing.dump()), "field.beta");

  nlohmann::json short_weights = good;
  short_weights["field"]["weights"].erase(0);
  ExpectLoadError(WriteFile("short.json", short_weights.dump()), "field.weights");

  nlohmann::json bad_integrator = good;
  bad_integrator["flow"]["integrator"] = "leapfrog";
  ExpectLoadError(WriteFile("integrator.json", bad_integrator.dump()),
                  "key 'flow.integrator': expected one of euler, rk4, cvodes, got 'leapfrog'");

  nlohmann::json bad_type = good;
  bad_type["field"]["type"] = "gp";
  ExpectLoadError(WriteFile("type.json", bad_type.dump()),
                  "key 'field.type': expected one of rff, igk, mlp, got 'gp'");

  nlohmann::json bad_convention = good;
  bad_convention["field"]["convention"] = 3;
  ExpectLoadError(WriteFile("convention.json", bad_convention.dump()),
                  "key 'field.convention': expected a string");

  nlohmann::json bad_version = good;
  bad_version["version"] = 99;
  ExpectLoadError(WriteFile("version.json", bad_version.dump()), "version");

  // The latent rate: only in version 2 files, which must have it; c in (0, 1e6], rho > 0.
  nlohmann::json rate_in_v1 = good;
  rate_in_v1["latent"]["rate"] = {{"c", 1.0}, {"rho", 0.1}};
  ExpectLoadError(WriteFile("rate_v1.json", rate_in_v1.dump()), "key 'latent.rate': expected no rate in a version 1 file");
  nlohmann::json v2_without_rate = good;
  v2_without_rate["version"] = 2;
  ExpectLoadError(WriteFile("v2_no_rate.json", v2_without_rate.dump()), "missing key 'latent.rate'");
  nlohmann::json huge_c = v2_without_rate;
  huge_c["latent"]["rate"] = {{"c", 1e7}, {"rho", 0.1}};
  ExpectLoadError(WriteFile("huge_c.json", huge_c.dump()), "key 'latent.rate.c'");
  nlohmann::json bad_rho = v2_without_rate;
  bad_rho["latent"]["rate"] = {{"c", 1.0}, {"rho", -0.1}};
  ExpectLoadError(WriteFile("bad_rho.json", bad_rho.dump()), "key 'latent.rate.rho'");

  nlohmann::json bad_goal = good;
  bad_goal["goal"] = {0.0, "x"};
  ExpectLoadError(WriteFile("goal.json", bad_goal.dump()), "goal");
}

}  // namespace
}  // namespace diffeoflow
