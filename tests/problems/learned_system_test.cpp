// LearnedSystem, the controller's query: f(x) = -s J(x)^-1 A (d(x) - z*), in
// the model's coordinates and in data units, and the map it queries.
#include "problems/model/learned_system.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/model/natural_gradient_system.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/test_model.hpp"

namespace diffeoflow {
namespace {

class LearnedSystemAgreementTest : public ::testing::TestWithParam<bool> {};  // with the latent rate

TEST_P(LearnedSystemAgreementTest, AgreesWithTheNaturalGradientSystem) {
  Model test_model = testing::MakeTestModel("rff", "rk4");
  if (GetParam()) test_model.latent.EnableRate(5.0, 0.3);
  LearnedSystem system(std::move(test_model));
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

INSTANTIATE_TEST_SUITE_P(Rate, LearnedSystemAgreementTest, ::testing::Bool());

// f in data units is the time derivative of the trajectory mapped to data
// units: along the closed-form rollout x(t) (normalised), x_data(t) =
// ToDataset(x(t)), and (x_data(t + h) - x_data(t - h)) / 2h ~ f_data(x_data(t)).
// h = 1e-4: the trajectory's third derivative is O(1) per unit of time
// here, so the truncation error is ~h^2 = 1e-8 and rounding ~1e-16 / h =
// 1e-12 relative; tolerance 1e-6 of |f_data|, whose entries are O(10) (the
// ranges are 43 and 35).
TEST(LearnedSystemTest, VelocityInDataUnitsIsTheDerivativeOfTheDataUnitTrajectory) {
  LearnedSystem system(testing::MakeTestModel("rff", "rk4"));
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
  Model bare = testing::MakeTestModel("rff", "rk4");
  bare.normalisation = Normalisation{};
  LearnedSystem without(std::move(bare));
  double x[2] = {0, 0}, f[2];
  EXPECT_THROW(without.VelocityInDataUnits(x, f), InputError);
}

// J from Map against central differences of Map's z, for every field and
// both fixed-step integrators. h = 1e-5: the map's third derivatives are
// O(10) here (weights up to 0.05 on features of width 6-8 through T = 2),
// so truncation is ~1e-9 and rounding ~1e-16 / 1e-5 = 1e-11; tolerance 1e-7
// relative to the largest entry of J (about 1).
class LearnedSystemMapTest : public ::testing::TestWithParam<std::tuple<std::string, std::string>> {};

TEST_P(LearnedSystemMapTest, TheJacobianOfTheMapMatchesCentralDifferences) {
  const auto& [field, integrator] = GetParam();
  LearnedSystem system(testing::MakeTestModel(field, integrator));
  const auto z_of = [&](const Eigen::VectorXd& x) {
    Eigen::VectorXd z(2);
    system.Map(x.data(), z.data());
    return z;
  };
  for (const Eigen::Vector2d& x : {Eigen::Vector2d(0.2, -0.1), Eigen::Vector2d(-0.45, 0.3)}) {
    Eigen::Vector2d z;
    Eigen::Matrix2d J;
    system.Map(x.data(), z.data(), J.data());
    EXPECT_EQ(z, z_of(x));
    EXPECT_TRUE(testing::DerivativesNear(J, testing::CentralDifferenceJacobian(z_of, x, 1e-5), 1e-7));
  }
}

INSTANTIATE_TEST_SUITE_P(FieldsAndIntegrators, LearnedSystemMapTest,
                         ::testing::Combine(::testing::Values("rff", "igk", "mlp"),
                                            ::testing::Values("euler", "rk4")));

// The stability argument in the query itself: with e = d(x) - z*, the latent
// velocity J f is -A e, so V(z) = |e|^2 / 2 decreases at the rate e^T A e.
// Equal to rounding (one LU solve and one product: 1e-13 of |A e|^2).
TEST(LearnedSystemTest, TheLatentVelocityIsMinusAeSoTheLatentDistanceDecreases) {
  LearnedSystem system(testing::MakeTestModel("rff", "rk4"));
  const Eigen::MatrixXd A = system.model().latent.A();
  for (const Eigen::Vector2d& x : {Eigen::Vector2d(0.3, 0.2), Eigen::Vector2d(-0.6, -0.4), Eigen::Vector2d(2.0, -1.5)}) {
    Eigen::Vector2d z, f;
    Eigen::Matrix2d J;
    system.Map(x.data(), z.data(), J.data());
    system.Velocity(x.data(), f.data());
    const Eigen::Vector2d e = z - system.LatentGoal();
    const Eigen::Vector2d latent_velocity = J * f;
    EXPECT_LT((latent_velocity + A * e).norm(), 1e-13 * (1.0 + (A * e).norm()));
    EXPECT_LT(e.dot(latent_velocity), 0.0);
  }
}

TEST(LearnedSystemTest, LoadNamesTheFileItCannotRead) {
  const std::string path = ::testing::TempDir() + "no_such_learned_system.json";
  try {
    LearnedSystem::Load(path);
    FAIL() << "no error for a missing file";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find(path), std::string::npos) << error.what();
  }
}

}  // namespace
}  // namespace diffeoflow
