#include "problems/model/natural_gradient_system.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "integrators/base/errors.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/tanh_test_field.hpp"

namespace diffeoflow {
namespace {

using testing::CentralDifferenceJacobian;
using testing::DerivativesNear;
using testing::TanhTestField;

ExplicitRkFlow MakeRk4(int steps = 4, double horizon = 1.0) {
  ExplicitRkFlow::Options options;
  options.scheme = RkScheme::kRk4;
  options.steps = steps;
  options.horizon = horizon;
  return ExplicitRkFlow(options);
}

Eigen::MatrixXd TestPoints(int d) {
  // Near the data, far outside it (|x| ~ 3), and the goal itself.
  Eigen::MatrixXd x(d, 4);
  x.col(0) = Eigen::VectorXd::LinSpaced(d, -0.3, 0.2);
  x.col(1) = Eigen::VectorXd::LinSpaced(d, 0.4, -0.1);
  x.col(2) = Eigen::VectorXd::LinSpaced(d, 3.0, -2.5);
  x.col(3) = Eigen::VectorXd::Constant(d, 0.05);
  return x;
}

class NaturalGradientSystemTest : public ::testing::TestWithParam<int> {};

TEST_P(NaturalGradientSystemTest, VelocityVanishesOnlyAtTheGoal) {
  const int d = GetParam();
  TanhTestField field(d, 4, 11, 0.4);
  const ExplicitRkFlow flow = MakeRk4();
  const Eigen::VectorXd goal = Eigen::VectorXd::Constant(d, 0.05);
  const NaturalGradientSystem system(field, flow, goal, LatentDynamics(d));
  const Eigen::MatrixXd f = system.Velocity(TestPoints(d));
  EXPECT_LE(f.col(3).norm(), 1e-15);
  for (int i = 0; i < 3; ++i) EXPECT_GT(f.col(i).norm(), 1e-3);
}

// A learned A (and, with rate, the latent rate, its bump as wide as the
// test points' latent distances so that ds/de matters).
LatentDynamics TestLatent(int d, bool rate) {
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(d, d);
  L(d - 1, 0) = 0.3;
  LatentDynamics latent(L, 0.1);
  if (rate) latent.EnableRate(2.5, 0.4);
  return latent;
}

void ExpectParameterDerivativesMatchCentralDifferences(int d, bool rate) {
  TanhTestField field(d, 4, 3, 0.4);
  const ExplicitRkFlow flow = MakeRk4();
  const Eigen::VectorXd goal = Eigen::VectorXd::Constant(d, 0.05);
  const LatentDynamics latent = TestLatent(d, rate);
  const Eigen::MatrixXd x = TestPoints(d);
  const NaturalGradientSystem system(field, flow, goal, latent);
  Eigen::MatrixXd f, df;
  system.VelocityAndSensitivities(x, &f, &df);

  const int P_field = field.NumParameters();
  Eigen::VectorXd theta(system.NumParameters());
  theta << field.Parameters(), latent.Parameters();
  auto velocity = [&](const Eigen::VectorXd& p) {
    TanhTestField probe = field;
    probe.SetParameters(p.head(P_field));
    LatentDynamics probe_latent = latent;
    probe_latent.SetParameters(p.tail(latent.NumParameters()));
    const NaturalGradientSystem probe_system(probe, flow, goal, probe_latent);
    const Eigen::MatrixXd value = probe_system.Velocity(x);
    return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(value.data(), value.size()));
  };
  // h = 1e-6: truncation ~h^2 |f'''| ~1e-12, rounding ~eps |f| / h ~1e-10
  // (|f| up to ~10 far out) -> tol 1e-7 relative to the derivative's scale.
  EXPECT_TRUE(DerivativesNear(df, CentralDifferenceJacobian(velocity, theta, 1e-6), 1e-7))
      << "d = " << d << (rate ? ", with the latent rate" : "");
}

TEST_P(NaturalGradientSystemTest, ParameterDerivativesMatchCentralDifferences) {
  ExpectParameterDerivativesMatchCentralDifferences(GetParam(), /*rate=*/false);
}

TEST_P(NaturalGradientSystemTest, ParameterDerivativesWithTheLatentRateMatchCentralDifferences) {
  ExpectParameterDerivativesMatchCentralDifferences(GetParam(), /*rate=*/true);
}

TEST_P(NaturalGradientSystemTest, RolloutWithTheLatentRateFollowsFAndRunsAhead) {
  const int d = GetParam();
  TanhTestField field(d, 4, 5, 0.4);
  const ExplicitRkFlow flow = MakeRk4();
  const Eigen::VectorXd goal = Eigen::VectorXd::Zero(d);
  const NaturalGradientSystem system(field, flow, goal, TestLatent(d, /*rate=*/true));
  const NaturalGradientSystem without(field, flow, goal, TestLatent(d, /*rate=*/false));
  const Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(d, 0.4, -0.3);
  const Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(201, 0.0, 4.0);
  const InverseMap inverse = [&](const Eigen::MatrixXd& z) { return flow.Inverse(field, z); };
  const Eigen::MatrixXd path = system.Rollout(x0, t, inverse);
  const Eigen::MatrixXd slower = without.Rollout(x0, t, inverse);
  EXPECT_LE((path.col(0) - x0).norm(), 1e-10);
  // s > 1 runs ahead along the same path: nearer the goal at every time.
  for (int j = 20; j <= 200; j += 20) {
    EXPECT_LT((path.col(j) - goal).norm(), (slower.col(j) - goal).norm()) << "sample " << j;
  }
  // xdot = f(x) with f = -s J^-1 A e: central differences in time over
  // dt = 0.04 match f to O(dt^2) ~ 1e-3 |x'''|.
  const Eigen::MatrixXd f = system.Velocity(path);
  for (int j = 1; j < 200; ++j) {
    const Eigen::VectorXd rate = (path.col(j + 1) - path.col(j - 1)) / (t[j + 1] - t[j - 1]);
    EXPECT_LE((rate - f.col(j)).norm(), 5e-3 * (1.0 + f.col(j).norm())) << "sample " << j;
  }
}

TEST_P(NaturalGradientSystemTest, RolloutStartsAtX0FollowsFAndReachesTheGoal) {
  const int d = GetParam();
  TanhTestField field(d, 4, 5, 0.4);
  const ExplicitRkFlow flow = MakeRk4();
  const Eigen::VectorXd goal = Eigen::VectorXd::Zero(d);
  const NaturalGradientSystem system(field, flow, goal, LatentDynamics(d));
  const Eigen::VectorXd x0 = Eigen::VectorXd::LinSpaced(d, 0.4, -0.3);
  const Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(401, 0.0, 20.0);
  const InverseMap inverse = [&](const Eigen::MatrixXd& z) { return flow.Inverse(field, z); };
  const Eigen::MatrixXd path = system.Rollout(x0, t, inverse);
  EXPECT_LE((path.col(0) - x0).norm(), 1e-10);
  // exp(-20) |z0 - z*| ~ 1e-9.
  EXPECT_LE((path.col(400) - goal).norm(), 1e-8);
  // The rollout solves xdot = f(x): central differences in time over
  // dt = 0.05 match f to O(dt^2) ~ 1e-3 |x'''|.
  const Eigen::MatrixXd f = system.Velocity(path);
  for (int j = 1; j < 100; ++j) {
    const Eigen::VectorXd rate = (path.col(j + 1) - path.col(j - 1)) / (t[j + 1] - t[j - 1]);
    EXPECT_LE((rate - f.col(j)).norm(), 5e-3 * (1.0 + f.col(j).norm())) << "sample " << j;
  }
}

INSTANTIATE_TEST_SUITE_P(Dims, NaturalGradientSystemTest, ::testing::Values(2, 3));

TEST(LatentDynamicsTest, DerivativeOfAMatchesCentralDifferences) {
  Eigen::MatrixXd L(3, 3);
  L << 1.0, 0.0, 0.0, 0.2, 0.8, 0.0, -0.4, 0.1, 1.3;
  LatentDynamics latent(L, 0.05);
  const Eigen::VectorXd l = latent.Parameters();
  ASSERT_EQ(l.size(), 6);
  Eigen::MatrixXd analytic(9, 6);
  for (int k = 0; k < 6; ++k) {
    const Eigen::MatrixXd dA = latent.DerivativeOfA(k);
    analytic.col(k) = Eigen::Map<const Eigen::VectorXd>(dA.data(), 9);
  }
  auto a_of = [&](const Eigen::VectorXd& p) {
    LatentDynamics probe = latent;
    probe.SetParameters(p);
    return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(probe.A().data(), 9));
  };
  // A is quadratic in l: central differences are exact up to rounding
  // ~eps/h = 2e-10.
  EXPECT_TRUE(DerivativesNear(analytic, CentralDifferenceJacobian(a_of, l, 1e-6), 1e-9));
}

TEST(LatentDynamicsTest, PropagatorIsTheMatrixExponential) {
  Eigen::MatrixXd L(2, 2);
  L << 1.2, 0.0, 0.5, 0.7;
  const LatentDynamics latent(L, 0.1);
  const Eigen::MatrixXd A = latent.A();
  // d/dt exp(-A t) = -A exp(-A t); exp(0) = I; semigroup property.
  const double t = 0.7, h = 1e-5;
  const Eigen::MatrixXd rate = (latent.Propagator(t + h) - latent.Propagator(t - h)) / (2 * h);
  EXPECT_LE((rate + A * latent.Propagator(t)).norm(), 1e-8);
  EXPECT_LE((latent.Propagator(0.0) - Eigen::MatrixXd::Identity(2, 2)).norm(), 1e-15);
  EXPECT_LE((latent.Propagator(0.3) * latent.Propagator(0.4) - latent.Propagator(0.7)).norm(),
            1e-14);
}

// exp(-A t) is smooth in l; central differences with step 1e-5 have
// truncation error ~h^2 |d^3 exp| ~ 1e-10 and rounding ~eps/h ~ 1e-11 here,
// so 1e-7 (relative to the largest entry) separates a correct derivative
// from a wrong one by orders of magnitude.
void ExpectPropagatorDerivativesMatchCentralDifferences(const LatentDynamics& latent, double t) {
  const int d = latent.Dim();
  const Eigen::VectorXd l = latent.Parameters();
  const std::vector<Eigen::MatrixXd> derivatives = latent.PropagatorDerivatives(t);
  ASSERT_EQ(static_cast<int>(derivatives.size()), latent.NumParameters());
  Eigen::MatrixXd analytic(d * d, l.size());
  for (int k = 0; k < l.size(); ++k) {
    analytic.col(k) = Eigen::Map<const Eigen::VectorXd>(derivatives[k].data(), d * d);
  }
  auto propagator_of = [&](const Eigen::VectorXd& p) {
    LatentDynamics probe = latent;
    probe.SetParameters(p);
    const Eigen::MatrixXd E = probe.Propagator(t);
    return Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(E.data(), d * d));
  };
  EXPECT_TRUE(DerivativesNear(analytic, CentralDifferenceJacobian(propagator_of, l, 1e-5), 1e-7))
      << "d = " << d << ", t = " << t;
}

TEST(LatentDynamicsTest, PropagatorDerivativesMatchCentralDifferences) {
  Eigen::MatrixXd L3(3, 3);
  L3 << 1.0, 0.0, 0.0, 0.2, 0.8, 0.0, -0.4, 0.1, 1.3;
  ExpectPropagatorDerivativesMatchCentralDifferences(LatentDynamics(L3, 0.05), 0.7);
  ExpectPropagatorDerivativesMatchCentralDifferences(LatentDynamics(L3, 0.05), 2.5);
  Eigen::MatrixXd L2(2, 2);
  L2 << 1.2, 0.0, 0.5, 0.7;
  ExpectPropagatorDerivativesMatchCentralDifferences(LatentDynamics(L2, 0.1), 0.3);
  // Equal eigenvalues (A = 1.001 I, the fit's starting point): the
  // divided differences' limit, not 0/0.
  ExpectPropagatorDerivativesMatchCentralDifferences(
      LatentDynamics(Eigen::MatrixXd::Identity(3, 3), 1e-3), 1.1);
  ExpectPropagatorDerivativesMatchCentralDifferences(
      LatentDynamics(Eigen::MatrixXd::Identity(1, 1), 1e-3), 1.1);
}

// A fit can drive log c below where 1 + c rounds to 1 (or exp(log c) to 0):
// the rate is inert there and can be removed, and only there.
TEST(LatentDynamicsTest, RateIsInertOnlyWhereOnePlusCRoundsToOne) {
  LatentDynamics latent(Eigen::MatrixXd::Identity(2, 2), 1e-3);
  EXPECT_FALSE(latent.RateIsInert());  // no rate
  latent.EnableRate(1.0, 0.2);
  Eigen::VectorXd parameters = latent.Parameters();
  const int log_c = latent.NumMatrixParameters();
  for (const double value : {std::log(1e-15), -40.0, -800.0, std::nan("")}) {
    parameters[log_c] = value;
    latent.SetParameters(parameters);
    EXPECT_EQ(latent.RateIsInert(), value <= -40.0) << "log c = " << value;
  }
  parameters[log_c] = -800.0;  // c underflows to 0
  latent.SetParameters(parameters);
  const Eigen::VectorXd e0 = Eigen::Vector2d(0.3, 0.1);
  const Eigen::VectorXd t = Eigen::Vector3d(0.0, 0.5, 1.5);
  EXPECT_EQ(latent.Rate(Eigen::Vector2d::Zero()), 1.0);
  latent.DisableRate();
  EXPECT_FALSE(latent.has_rate());
  EXPECT_FALSE(latent.RateIsInert());
  EXPECT_EQ(latent.NumParameters(), latent.NumMatrixParameters());
  EXPECT_EQ(latent.Parameters(), parameters.head(log_c));
  EXPECT_EQ(latent.PathTimes(e0, t), t);
}

TEST(LatentDynamicsTest, RateAndItsDerivativesMatchCentralDifferences) {
  LatentDynamics latent(3);
  EXPECT_EQ(latent.Rate(Eigen::Vector3d(0.1, 0.2, 0.3)), 1.0);  // no rate: s = 1
  latent.EnableRate(3.0, 0.25);
  const Eigen::VectorXd e = Eigen::Vector3d(0.1, -0.2, 0.15);
  Eigen::VectorXd de, dp;
  const double s = latent.Rate(e, &de, &dp);
  EXPECT_NEAR(s, 1.0 + 3.0 * std::exp(-e.squaredNorm() / (2 * 0.0625)), 1e-15);
  EXPECT_NEAR(latent.Rate(Eigen::Vector3d::Zero()), 4.0, 1e-15);  // 1 + c on the goal
  auto of_e = [&](const Eigen::VectorXd& v) { return Eigen::VectorXd::Constant(1, latent.Rate(v)); };
  auto of_p = [&](const Eigen::VectorXd& p) {
    LatentDynamics probe = latent;
    probe.SetParameters(p);
    return Eigen::VectorXd::Constant(1, probe.Rate(e));
  };
  ASSERT_EQ(latent.NumParameters(), 2);
  // s is smooth and O(1): h = 1e-6 leaves errors ~1e-10.
  EXPECT_TRUE(DerivativesNear(de.transpose(), CentralDifferenceJacobian(of_e, e, 1e-6), 1e-8));
  EXPECT_TRUE(DerivativesNear(dp.transpose(), CentralDifferenceJacobian(of_p, latent.Parameters(), 1e-6),
                              1e-8));
}

// tau(t) for the latent rate: the exact sensitivities of the discrete tau,
// and tau solves dtau/dt = s(exp(-A tau) e0).
TEST(LatentDynamicsTest, PathTimesAndTheirSensitivitiesMatchCentralDifferences) {
  for (const int d : {1, 2, 3}) {
    Eigen::MatrixXd L = Eigen::MatrixXd::Identity(d, d);
    if (d > 1) L(d - 1, 0) = 0.4;
    LatentDynamics latent(L, 0.05);
    latent.EnableRate(4.0, 0.2);
    const Eigen::VectorXd e0 = Eigen::VectorXd::LinSpaced(d, 0.5, -0.3);
    // Uneven spacing and a repeated time, as demonstrations can have.
    Eigen::VectorXd t(7);
    t << 0.0, 0.05, 0.3, 0.3, 1.1, 2.0, 3.5;
    Eigen::MatrixXd dtau_de0, dtau_dp;
    const Eigen::VectorXd tau = latent.PathTimes(e0, t, &dtau_de0, &dtau_dp);
    EXPECT_EQ(tau[0], 0.0);
    EXPECT_EQ(tau[2], tau[3]);
    for (int j = 1; j < t.size(); ++j) EXPECT_GT(tau[j], t[j]) << "s > 1 runs ahead";
    auto of_e0 = [&](const Eigen::VectorXd& v) { return latent.PathTimes(v, t); };
    auto of_p = [&](const Eigen::VectorXd& p) {
      LatentDynamics probe = latent;
      probe.SetParameters(p);
      return probe.PathTimes(e0, t);
    };
    // tau is smooth in e0 and the parameters (the step count, set by c and
    // lambda_max, does not change over +-1e-6): errors ~1e-9.
    EXPECT_TRUE(DerivativesNear(dtau_de0.transpose(), CentralDifferenceJacobian(of_e0, e0, 1e-6), 1e-7))
        << "d = " << d;
    EXPECT_TRUE(DerivativesNear(dtau_dp.transpose(),
                                CentralDifferenceJacobian(of_p, latent.Parameters(), 1e-6), 1e-7))
        << "d = " << d;
    // The ODE itself: central differences of tau on a fine grid (dt = 1e-3:
    // O(dt^2 |tau'''|) ~ 1e-6 relative).
    const Eigen::VectorXd fine = Eigen::VectorXd::LinSpaced(3001, 0.0, 3.0);
    const Eigen::VectorXd tau_fine = latent.PathTimes(e0, fine);
    for (int j = 100; j < 3000; j += 300) {
      const double slope = (tau_fine[j + 1] - tau_fine[j - 1]) / (fine[j + 1] - fine[j - 1]);
      const double s = latent.Rate(latent.Propagator(tau_fine[j]) * e0);
      EXPECT_NEAR(slope, s, 1e-5 * s) << "d = " << d << ", t = " << fine[j];
    }
  }
  const LatentDynamics constant(2);
  Eigen::MatrixXd dtau_de0;
  const Eigen::VectorXd t = Eigen::Vector3d(0.0, 0.5, 1.5);
  EXPECT_EQ(constant.PathTimes(Eigen::Vector2d(0.3, 0.1), t, &dtau_de0), t);
  EXPECT_EQ(dtau_de0, Eigen::MatrixXd::Zero(2, 3));
}

TEST(LatentDynamicsTest, RateRejectsBadSettingsAndBadTimes) {
  LatentDynamics latent(2);
  EXPECT_THROW(latent.EnableRate(0.0, 0.1), std::invalid_argument);
  EXPECT_THROW(latent.EnableRate(2e6, 0.1), std::invalid_argument);
  EXPECT_THROW(latent.EnableRate(1.0, -0.1), std::invalid_argument);
  EXPECT_THROW(latent.EnableRate(1.0, std::numeric_limits<double>::infinity()), std::invalid_argument);
  EXPECT_FALSE(latent.has_rate());
  latent.EnableRate(1.0, 0.1);
  const Eigen::VectorXd e0 = Eigen::Vector2d(0.3, 0.1);
  EXPECT_THROW(latent.PathTimes(e0, Eigen::Vector2d(0.5, 0.2)), std::invalid_argument);
  EXPECT_THROW(latent.PathTimes(e0, Eigen::Vector2d(-0.5, 0.2)), std::invalid_argument);
  // A path that would take more than kMaxPathSteps RK4 steps fails at once.
  latent.EnableRate(LatentDynamics::kMaxRateC, 0.1);
  EXPECT_THROW(latent.PathTimes(e0, Eigen::Vector2d(0.0, 1e3)), NumericalError);
}

TEST(LatentDynamicsTest, PropagatorDerivativesAreEmptyForAFixedA) {
  EXPECT_TRUE(LatentDynamics(2).PropagatorDerivatives(1.0).empty());
}

TEST(LatentDynamicsTest, RejectsBadFactors) {
  Eigen::MatrixXd upper(2, 2);
  upper << 1.0, 0.5, 0.0, 1.0;
  EXPECT_THROW(LatentDynamics(upper, 0.1), std::invalid_argument);
  EXPECT_THROW(LatentDynamics(Eigen::MatrixXd::Identity(2, 2), 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace diffeoflow
