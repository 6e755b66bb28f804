// The closed-form R2 ridge solver and LatentEulerProblem (the same linear
// least-squares problem as a FitProblem), checked against Ceres LM, against
// central differences and against its own normal equations.
#include "solvers/ridge_solver.hpp"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include "integrators/base/errors.hpp"
#include "solvers/latent_euler_problem.hpp"
#include "solvers/levenberg_marquardt_solver.hpp"
#include "tests/solvers/solver_test_problems.hpp"
#include "tests/support/finite_difference.hpp"

namespace diffeoflow::testing {
namespace {

LevenbergMarquardtOptions TightLm() {
  LevenbergMarquardtOptions options;
  options.linear_solver = LinearSolverType::kDenseQr;
  options.max_iterations = 200;
  options.function_tolerance = 1e-16;
  options.gradient_tolerance = 1e-16;
  options.parameter_tolerance = 1e-16;
  return options;
}

struct Fixture {
  GaussianBumpField field{4, 8.0};  // m = 16, P = 32
  LatentEulerData data;
  Fixture(int N = 250, double lambda = 1e-3) {
    Eigen::Matrix2d A0;
    A0 << 1.5, 0.4, -0.2, 0.8;
    const Eigen::Vector2d goal(0.1, -0.05);
    LinearSystemData(A0, goal, N, 3, &data.x, &data.xdot);
    data.goal = goal;
    data.h = 0.5;
    data.lambda = lambda;
  }
};

double RelativeDifference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).norm() / std::max(1e-300, b.norm());
}

TEST(GaussianBumpFieldTest, FeatureDerivativesMatchCentralDifferences) {
  GaussianBumpField field(3, 8.0);
  auto ws = field.NewWorkspace();
  const int m = field.NumFeatures();
  const Eigen::VectorXd s = Eigen::Vector2d(0.13, -0.21);
  Eigen::VectorXd phi(m);
  Eigen::MatrixXd Dphi(m, 2), D2phi(m, 4);
  field.Features(s.data(), phi.data(), Dphi.data(), D2phi.data(), *ws);
  auto phi_of = [&](const Eigen::VectorXd& y) {
    Eigen::VectorXd out(m);
    field.Features(y.data(), out.data(), nullptr, nullptr, *ws);
    return out;
  };
  auto Dphi_of = [&](const Eigen::VectorXd& y) {
    Eigen::VectorXd p(m), out(2 * m);
    field.Features(y.data(), p.data(), out.data(), nullptr, *ws);
    return out;
  };
  // h = 1e-6: truncation ~h^2 l^3 ~ 5e-10, rounding ~eps/h ~ 2e-10 -> 1e-8
  // relative to the derivative scale (~2 l = 16).
  EXPECT_TRUE(DerivativesNear(Dphi, CentralDifferenceJacobian(phi_of, s, 1e-6), 1e-8));
  EXPECT_TRUE(DerivativesNear(Eigen::Map<Eigen::MatrixXd>(D2phi.data(), 2 * m, 2),
                              CentralDifferenceJacobian(Dphi_of, s, 1e-6), 1e-8));
}

TEST(LatentEulerProblemTest, JacobianMatchesCentralDifferences) {
  Fixture f(130);  // two point blocks (100 + 30)
  f.data.penalties.push_back({Eigen::MatrixXd::Random(3, f.field.NumFeatures()), 0.7});
  Eigen::Matrix2d A;
  A << 1.2, -0.3, 0.5, 0.9;  // non-symmetric: exercises every Kronecker term
  LatentEulerProblem problem(f.field, f.data, A);
  const int P = problem.NumParameters();
  ASSERT_EQ(problem.NumBlocks(), 4);  // 2 point blocks, tikhonov, penalty
  const Eigen::VectorXd theta = Eigen::VectorXd::LinSpaced(P, -0.4, 0.3);
  for (int b = 0; b < problem.NumBlocks(); ++b) {
    const int n = problem.BlockSize(b);
    Eigen::VectorXd r(n);
    RowMajorMatrix J(n, P);
    ASSERT_TRUE(problem.EvaluateBlock(b, theta.data(), r.data(), J.data()));
    auto residual = [&](const Eigen::VectorXd& t) {
      Eigen::VectorXd out(n);
      problem.EvaluateBlock(b, t.data(), out.data(), nullptr);
      return out;
    };
    // The residuals are affine in theta: central differences have no
    // truncation error, only rounding ~eps |r| / h ~ 1e-12 with h = 1e-4.
    EXPECT_TRUE(DerivativesNear(Eigen::MatrixXd(J), CentralDifferenceJacobian(residual, theta, 1e-4),
                                1e-9))
        << problem.BlockName(b);
  }
  double cost = 0.0;
  ASSERT_TRUE(problem.Cost(theta.data(), &cost));
  EXPECT_NEAR(problem.CostWith(theta.data(), A), cost, 1e-12 * cost);

  // The closed-form CostAndGradient override equals the default J^T r, on
  // all blocks and on a subset.
  for (const std::vector<int>& blocks : {std::vector<int>{}, std::vector<int>{1, 3}}) {
    Eigen::VectorXd g(P), g_default(P);
    double c = 0.0, c_default = 0.0;
    ASSERT_TRUE(problem.CostAndGradient(blocks, theta.data(), &c, g.data()));
    ASSERT_TRUE(problem.FitProblem::CostAndGradient(blocks, theta.data(), &c_default,
                                                    g_default.data()));
    EXPECT_NEAR(c, c_default, 1e-13 * c_default);
    EXPECT_LE((g - g_default).norm(), 1e-13 * g_default.norm());
  }
}

TEST(LatentEulerProblemTest, ResidualIsJTimesVelocityPlusLatentOffset) {
  // r_i = J(x_i) xdot_i + A (d(x_i) - d(x*)) with d(x) = x + h V(x), from the
  // field itself (independent of the feature matrix).
  Fixture f(20);
  f.data.lambda = 0.0;
  Eigen::Matrix2d A;
  A << 1.1, 0.2, 0.2, 0.7;
  LatentEulerProblem problem(f.field, f.data, A);
  const Eigen::VectorXd theta = Eigen::VectorXd::LinSpaced(problem.NumParameters(), 0.5, -0.2);
  f.field.SetParameters(theta);
  auto ws = f.field.NewWorkspace();
  Eigen::VectorXd r(problem.BlockSize(0));
  ASSERT_TRUE(problem.EvaluateBlock(0, theta.data(), r.data(), nullptr));
  Eigen::Vector2d v_goal;
  f.field.Evaluate(f.data.goal.data(), v_goal.data(), nullptr, nullptr, *ws);
  const Eigen::Vector2d z_star = f.data.goal + f.data.h * v_goal;
  for (int i = 0; i < 20; ++i) {
    Eigen::Vector2d v;
    Eigen::Matrix2d DV;
    f.field.Evaluate(f.data.x.col(i).data(), v.data(), DV.data(), nullptr, *ws);
    const Eigen::Matrix2d J = Eigen::Matrix2d::Identity() + f.data.h * DV;
    const Eigen::Vector2d z = f.data.x.col(i) + f.data.h * v;
    const Eigen::Vector2d expected = J * f.data.xdot.col(i) + A * (z - z_star);
    EXPECT_LE((r.segment<2>(2 * i) - expected).norm(), 1e-13 * (1 + expected.norm())) << i;
  }
}

TEST(RidgeSolverTest, EqualsLevenbergMarquardtAndSatisfiesNormalEquations) {
  Fixture f;
  f.data.penalties.push_back({Eigen::MatrixXd::Random(5, f.field.NumFeatures()), 0.05});
  LatentEulerProblem problem(f.field, f.data);
  Eigen::VectorXd ridge_theta;
  const SolverSummary ridge = SolveRidge(&problem, RidgeOptions(), &ridge_theta);
  ASSERT_EQ(ridge.termination_type, TerminationType::kConverged) << ridge.BriefReport();

  Eigen::VectorXd lm_theta = Eigen::VectorXd::Zero(problem.NumParameters());
  const SolverSummary lm = SolveLevenbergMarquardt(problem, TightLm(), &lm_theta);
  ASSERT_TRUE(lm.IsSolutionUsable()) << lm.BriefReport();
  EXPECT_NEAR(ridge.final_cost, lm.final_cost, 1e-8 * lm.final_cost);
  EXPECT_LE(RelativeDifference(ridge_theta, lm_theta), 1e-8);

  // The FitProblem's gradient at the ridge solution vanishes: compared with
  // the gradient at theta = 0 (the scale of J^T r), rounding leaves ~1e-13.
  const int P = problem.NumParameters();
  Eigen::VectorXd g0(P), g(P);
  double c0 = 0.0, c = 0.0;
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(P);
  ASSERT_TRUE(problem.CostAndGradient({}, zero.data(), &c0, g0.data()));
  ASSERT_TRUE(problem.CostAndGradient({}, ridge_theta.data(), &c, g.data()));
  EXPECT_LE(g.norm(), 1e-10 * g0.norm());
  EXPECT_NEAR(c, ridge.final_cost, 1e-12 * c);
  EXPECT_LE(ridge.log.back().gradient_norm, 1e-10 * g0.norm());
}

TEST(RidgeSolverTest, FixedNonIdentityLatentMatrixEqualsLevenbergMarquardt) {
  Fixture f;
  Eigen::Matrix2d A;
  A << 1.3, 0.4, -0.1, 0.6;  // non-symmetric: A and A^T enter K differently
  LatentEulerProblem problem(f.field, f.data, A);
  Eigen::VectorXd ridge_theta;
  const SolverSummary ridge = SolveRidge(&problem, RidgeOptions(), &ridge_theta);
  ASSERT_EQ(ridge.termination_type, TerminationType::kConverged) << ridge.BriefReport();
  Eigen::VectorXd lm_theta = Eigen::VectorXd::Zero(problem.NumParameters());
  const SolverSummary lm = SolveLevenbergMarquardt(problem, TightLm(), &lm_theta);
  EXPECT_NEAR(ridge.final_cost, lm.final_cost, 1e-8 * lm.final_cost);
  EXPECT_LE(RelativeDifference(ridge_theta, lm_theta), 1e-8);
}

TEST(RidgeSolverTest, ConvenienceOverloadSetsFieldParameters) {
  Fixture f;
  Eigen::MatrixXd A;
  const SolverSummary summary = SolveRidge(f.data, RidgeOptions(), &f.field, &A);
  ASSERT_EQ(summary.termination_type, TerminationType::kConverged);
  EXPECT_TRUE(A.isIdentity(0.0));
  LatentEulerProblem problem(f.field, f.data);
  Eigen::VectorXd theta;
  SolveRidge(&problem, RidgeOptions(), &theta);
  EXPECT_EQ(f.field.Parameters(), theta);
}

TEST(RidgeSolverTest, BitIdenticalForOneAndTwoThreads) {
  GaussianBumpField field(10, 20.0);  // m = 100: two 64-column Gram tiles (four for [Pa Pb])
  Fixture f;
  for (bool learn : {false, true}) {
    Eigen::VectorXd theta[2];
    Eigen::MatrixXd A[2];
    for (int t = 0; t < 2; ++t) {
      LatentEulerProblem problem(field, f.data, Eigen::MatrixXd(), 100, t + 1);
      RidgeOptions options;
      options.num_threads = t + 1;
      options.learn_latent_matrix = learn;
      options.alternation_rounds = 3;
      const SolverSummary summary = SolveRidge(&problem, options, &theta[t]);
      ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
      A[t] = problem.LatentMatrix();
    }
    EXPECT_TRUE(theta[0] == theta[1]) << "learn " << learn;
    EXPECT_TRUE(A[0] == A[1]) << "learn " << learn;
  }
}

TEST(RidgeSolverTest, DeterministicGramEqualsProduct) {
  const Eigen::MatrixXd X = Eigen::MatrixXd::Random(300, 150);
  Eigen::MatrixXd G1, G2;
  DeterministicGram(X, 1, &G1);
  DeterministicGram(X, 2, &G2);
  EXPECT_TRUE(G1 == G2);
  const Eigen::MatrixXd expected = X.transpose() * X;
  EXPECT_LE((G1 - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.cwiseAbs().maxCoeff());
  EXPECT_TRUE(G1 == G1.transpose());
}

TEST(RidgeSolverTest, AlternationRecoversLatentMatrixOfLinearSystem) {
  // xdot = -A0 (x - x*) and W = 0: the identity map with A = A0 has R2 = 0,
  // the global minimum (lambda > 0 keeps W at 0). From W = 0 the first A-step
  // is exact; rounding leaves ~1e-14.
  Fixture f;
  Eigen::Matrix2d A0;
  A0 << 2.0, 0.5, 0.5, 1.0;
  LinearSystemData(A0, f.data.goal, 250, 5, &f.data.x, &f.data.xdot);
  LatentEulerProblem problem(f.field, f.data);
  RidgeOptions options;
  options.learn_latent_matrix = true;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
  const SolverSummary summary = SolveRidge(&problem, options, &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  EXPECT_LE((problem.LatentMatrix() - A0).norm(), 1e-10);
  EXPECT_LE(theta.norm(), 1e-10);
  EXPECT_LE(summary.final_cost, 1e-20);
}

TEST(RidgeSolverTest, AlternationFromPerturbedWeightsDecreasesCostTowardsA0) {
  // Started from A = I and nonzero W, block coordinate descent may not reach
  // the global minimum exactly, but each round must not raise the cost (the
  // eigenvalue clamp is inactive: A0 is well inside A >= 1e-3 I), and the
  // final A must be near A0. The convergence is linear and slow: 200 rounds
  // measured |A - A0|_F = 5.5e-4 (cost 17 -> 1e-7); tolerance 5e-3.
  Fixture f;
  Eigen::Matrix2d A0;
  A0 << 2.0, 0.5, 0.5, 1.0;
  LinearSystemData(A0, f.data.goal, 250, 5, &f.data.x, &f.data.xdot);
  LatentEulerProblem problem(f.field, f.data);
  RidgeOptions options;
  options.learn_latent_matrix = true;
  options.alternation_rounds = 200;
  Eigen::VectorXd theta = 0.05 * Eigen::VectorXd::LinSpaced(problem.NumParameters(), -1.0, 1.0);
  const SolverSummary summary = SolveRidge(&problem, options, &theta);
  ASSERT_TRUE(summary.IsSolutionUsable()) << summary.BriefReport();
  for (std::size_t k = 1; k < summary.log.size(); ++k) {
    EXPECT_LE(summary.log[k].cost, summary.log[k - 1].cost * (1 + 1e-12)) << k;
  }
  EXPECT_LE((problem.LatentMatrix() - A0).norm(), 5e-3) << problem.LatentMatrix();
  EXPECT_LT(summary.final_cost, 1e-3 * summary.initial_cost);
}

TEST(RidgeSolverTest, LatentMatrixIsProjectedToMinimumEigenvalue) {
  // Data from an unstable system (eigenvalue -0.5): the least-squares A has a
  // negative eigenvalue and must be clamped to eps.
  Fixture f;
  Eigen::Matrix2d A0;
  A0 << 1.0, 0.0, 0.0, -0.5;
  LinearSystemData(A0, f.data.goal, 250, 5, &f.data.x, &f.data.xdot);
  LatentEulerProblem problem(f.field, f.data);
  RidgeOptions options;
  options.learn_latent_matrix = true;
  options.alternation_rounds = 1;
  options.latent_min_eigenvalue = 0.01;
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(problem.NumParameters());
  SolveRidge(&problem, options, &theta);
  const Eigen::MatrixXd& A = problem.LatentMatrix();
  EXPECT_TRUE(A.isApprox(A.transpose(), 0.0));
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(A);
  EXPECT_NEAR(eig.eigenvalues()[0], 0.01, 1e-12);
  EXPECT_NEAR(eig.eigenvalues()[1], 1.0, 1e-10);
}

TEST(RidgeSolverTest, SingularNormalMatrixIsANumericalFailure) {
  // A bump far outside the data is exactly 0 there: its column of Psi
  // vanishes and, with lambda = 0, the normal matrix has a zero pivot.
  Fixture f(250, 0.0);
  f.field.SetCentre(0, 100.0, 100.0);
  LatentEulerProblem problem(f.field, f.data);
  Eigen::VectorXd theta = Eigen::VectorXd::Constant(problem.NumParameters(), 0.25);
  const Eigen::VectorXd before = theta;
  const SolverSummary summary = SolveRidge(&problem, RidgeOptions(), &theta);
  EXPECT_EQ(summary.termination_type, TerminationType::kNumericalFailure);
  EXPECT_NE(summary.message.find("not positive definite"), std::string::npos) << summary.message;
  EXPECT_EQ(theta, before);
}

TEST(RidgeSolverTest, InvalidInputThrows) {
  Fixture f;
  LatentEulerData bad = f.data;
  bad.xdot.resize(2, 3);
  EXPECT_THROW({ LatentEulerProblem problem(f.field, bad); }, InputError);
  bad = f.data;
  bad.penalties.push_back({Eigen::MatrixXd::Zero(2, 3), 1.0});
  EXPECT_THROW({ LatentEulerProblem problem(f.field, bad); }, InputError);
  RidgeOptions options;
  options.alternation_rounds = 0;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("alternation_rounds"), std::string::npos);
}

}  // namespace
}  // namespace diffeoflow::testing
