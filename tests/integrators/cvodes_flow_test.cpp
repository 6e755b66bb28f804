// CvodesFlow: derivatives against central differences of CVODES's own flow,
// exact flows (zero field, linear field), inversion by the backward flow,
// thread-count independence, and failure reporting.
#include "integrators/cvodes_flow.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <unsupported/Eigen/MatrixFunctions>

#include "integrators/base/errors.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/tanh_test_field.hpp"

namespace diffeoflow::testing {
namespace {

// V(s) = A s, theta = vec(A) column-major (P = d*d). Exact flow expm(A t) x.
//   dV_a/dA_ij = [a == i] s_j,  dDV_ab/dA_ij = [a == i][b == j],  D2V = 0.
class LinearTestField final : public VectorField {
 public:
  explicit LinearTestField(const Eigen::MatrixXd& A)
      : d_(static_cast<int>(A.rows())), theta_(Eigen::Map<const Eigen::VectorXd>(A.data(), A.size())) {}
  std::string Name() const override { return "linear-test"; }
  int Dim() const override { return d_; }
  int NumParameters() const override { return d_ * d_; }
  const Eigen::VectorXd& Parameters() const override { return theta_; }
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) override { theta_ = theta; }
  std::unique_ptr<VectorField> Clone() const override {
    return std::make_unique<LinearTestField>(*this);
  }
  std::unique_ptr<Workspace> NewWorkspace() const override { return std::make_unique<Workspace>(); }
  void Evaluate(const double* s, double* v, double* DV, double* D2V, Workspace&) const override {
    for (int a = 0; a < d_; ++a) {
      v[a] = 0.0;
      for (int b = 0; b < d_; ++b) v[a] += theta_[a + d_ * b] * s[b];
    }
    if (DV) for (int k = 0; k < d_ * d_; ++k) DV[k] = theta_[k];
    if (D2V) for (int k = 0; k < d_ * d_ * d_; ++k) D2V[k] = 0.0;
  }
  void ParameterJacobian(const double* s, double* dV, double* dDV, Workspace&) const override {
    const int P = d_ * d_;
    if (dV) {
      for (int k = 0; k < d_ * P; ++k) dV[k] = 0.0;
      for (int i = 0; i < d_; ++i)
        for (int j = 0; j < d_; ++j) dV[i + d_ * (i + d_ * j)] = s[j];
    }
    if (dDV) {
      for (int k = 0; k < d_ * d_ * P; ++k) dDV[k] = 0.0;
      for (int p = 0; p < P; ++p) dDV[p + d_ * d_ * p] = 1.0;
    }
  }

 private:
  int d_;
  Eigen::VectorXd theta_;
};

// A field defined by a pointwise function, for failure tests: V_a = f(s)_a,
// with DV and D2V zero-filled (the failures happen in V itself) and one
// dummy parameter with zero derivatives.
template <typename F>
class PointwiseTestField final : public VectorField {
 public:
  PointwiseTestField(int d, F f) : d_(d), f_(f), theta_(Eigen::VectorXd::Zero(1)) {}
  std::string Name() const override { return "pointwise-test"; }
  int Dim() const override { return d_; }
  int NumParameters() const override { return 1; }
  const Eigen::VectorXd& Parameters() const override { return theta_; }
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) override { theta_ = theta; }
  std::unique_ptr<VectorField> Clone() const override {
    return std::make_unique<PointwiseTestField>(*this);
  }
  std::unique_ptr<Workspace> NewWorkspace() const override { return std::make_unique<Workspace>(); }
  void Evaluate(const double* s, double* v, double* DV, double* D2V, Workspace&) const override {
    f_(s, v);
    if (DV) for (int k = 0; k < d_ * d_; ++k) DV[k] = 0.0;
    if (D2V) for (int k = 0; k < d_ * d_ * d_; ++k) D2V[k] = 0.0;
  }
  void ParameterJacobian(const double*, double* dV, double* dDV, Workspace&) const override {
    if (dV) for (int k = 0; k < d_; ++k) dV[k] = 0.0;
    if (dDV) for (int k = 0; k < d_ * d_; ++k) dDV[k] = 0.0;
  }

 private:
  int d_;
  F f_;
  Eigen::VectorXd theta_;
};

Eigen::MatrixXd TestPoints(int d, int n) {
  Eigen::MatrixXd x(d, n);
  for (int i = 0; i < n; ++i)
    for (int a = 0; a < d; ++a) x(a, i) = 0.6 * std::sin(1.3 * i + 0.7 * a + 0.2) - 0.1 * a;
  return x;
}

CvodesFlowOptions TightOptions(double horizon) {
  CvodesFlowOptions options;
  options.horizon = horizon;
  options.rtol = 1e-10;
  options.atol = 1e-12;
  return options;
}

FlowRequest Full() {
  FlowRequest request;
  request.jacobian = true;
  request.parameter_sensitivities = true;
  return request;
}

Eigen::VectorXd Flatten(const Eigen::MatrixXd& m) {
  return Eigen::Map<const Eigen::VectorXd>(m.data(), m.size());
}

class CvodesFlowDimTest : public ::testing::TestWithParam<int> {};

// Every derivative against central differences of CVODES's own z and J at
// rtol 1e-10, atol 1e-12. h = 1e-4: truncation ~h^2 |z'''|/6 ~ 2e-9; the
// integration error is ~rtol per evaluation but nearly identical for x + h
// and x - h (same step sequence), so its effect on the difference quotient
// is far below rtol / h = 1e-6. Tolerance 1e5 * rtol = 1e-5, relative to
// max(1, |derivative|) (DerivativesNear); measured errors are ~1e-8 .. 1e-7.
// The sensitivities are not under error control by default (kAugmented:
// neither in the error test nor in the corrector's convergence test), so
// their own error is not bounded by rtol directly; it is that of J, whose
// equation has the same operator DV and which is controlled, amplified by
// the forcing terms' O(1) size: ~100 rtol = 1e-8, still far below the
// 1e-5 tolerance, which therefore also catches an uncontrolled drift of
// the sensitivities (a defect would show at the rtol^0.5 = 1e-5 level or
// worse, e.g. a missed forcing term is O(1)).
void ExpectDerivativesMatchCentralDifferences(int d, const CvodesFlowOptions& options) {
  const TanhTestField field(d, 5, 11, 0.8);
  const Eigen::MatrixXd x = TestPoints(d, 5);
  const CvodesFlow flow(options);
  FlowOutputs out;
  flow.Evaluate(field, x, Full(), &out);
  const int N = static_cast<int>(x.cols());
  const int P = field.NumParameters();
  ASSERT_EQ(out.z.rows(), d);
  ASSERT_EQ(out.z.cols(), N);
  ASSERT_EQ(out.J.rows(), d * d);
  ASSERT_EQ(out.dz_dtheta.rows(), d * N);
  ASSERT_EQ(out.dz_dtheta.cols(), P);
  ASSERT_EQ(out.dJ_dtheta.rows(), d * d * N);
  ASSERT_EQ(out.dJ_dtheta.cols(), P);
  const double h = 1e-4, tol = 1e5 * 1e-10;

  FlowRequest value_only;
  value_only.jacobian = false;
  for (int i = 0; i < N; ++i) {
    auto z_of_x = [&](const Eigen::VectorXd& xi) {
      FlowOutputs o;
      flow.Evaluate(field, xi, value_only, &o);
      return Eigen::VectorXd(o.z.col(0));
    };
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
    EXPECT_TRUE(DerivativesNear(J, CentralDifferenceJacobian(z_of_x, x.col(i), h), tol))
        << "J, point " << i;
  }

  auto perturbed = [&](const Eigen::VectorXd& theta, FlowOutputs* o) {
    auto copy = field.Clone();
    copy->SetParameters(theta);
    flow.Evaluate(*copy, x, FlowRequest(), o);
  };
  auto z_of_theta = [&](const Eigen::VectorXd& theta) {
    FlowOutputs o;
    perturbed(theta, &o);
    return Flatten(o.z);
  };
  auto J_of_theta = [&](const Eigen::VectorXd& theta) {
    FlowOutputs o;
    perturbed(theta, &o);
    return Flatten(o.J);
  };
  EXPECT_TRUE(DerivativesNear(out.dz_dtheta,
                              CentralDifferenceJacobian(z_of_theta, field.Parameters(), h), tol));
  EXPECT_TRUE(DerivativesNear(out.dJ_dtheta,
                              CentralDifferenceJacobian(J_of_theta, field.Parameters(), h), tol));
}

// The defaults: kAugmented, no sensitivity error control, one point per block.
TEST_P(CvodesFlowDimTest, DerivativesMatchCentralDifferencesOfCvodes) {
  ExpectDerivativesMatchCentralDifferences(GetParam(), TightOptions(1.5));
}

// The other ways to the same sensitivities: CVODES's staggered module, and
// the augmented state with the sensitivities under error control and
// several points per block.
TEST_P(CvodesFlowDimTest, DerivativesMatchCentralDifferencesForOtherMethods) {
  CvodesFlowOptions options = TightOptions(1.5);
  options.sensitivity_method = CvodesSensitivityMethod::kStaggered;
  {
    SCOPED_TRACE("staggered");
    ExpectDerivativesMatchCentralDifferences(GetParam(), options);
  }
  options.sensitivity_method = CvodesSensitivityMethod::kAugmented;
  options.sensitivity_error_control = true;
  options.sensitivity_points_per_block = 3;
  {
    SCOPED_TRACE("augmented, error control, 3 points per block");
    ExpectDerivativesMatchCentralDifferences(GetParam(), options);
  }
}

// The reduced problems (no J, no sensitivities) integrate smaller states with
// their own step sequences: they agree with the full one to the tolerance.
// 1e3 * rtol: a global error of a few hundred rtol on O(1) values.
TEST_P(CvodesFlowDimTest, RequestVariantsAgreeWithFullProblem) {
  const int d = GetParam();
  const TanhTestField field(d, 5, 3, 0.8);
  const Eigen::MatrixXd x = TestPoints(d, 7);
  const CvodesFlow flow(TightOptions(1.5));
  FlowOutputs full, value, jacobian, sensitivities;
  flow.Evaluate(field, x, Full(), &full);
  FlowRequest request;
  request.jacobian = false;
  flow.Evaluate(field, x, request, &value);
  EXPECT_EQ(value.J.size(), 0);
  EXPECT_EQ(value.dz_dtheta.size(), 0);
  request.parameter_sensitivities = true;
  flow.Evaluate(field, x, request, &sensitivities);
  EXPECT_EQ(sensitivities.J.size(), 0);
  EXPECT_EQ(sensitivities.dJ_dtheta.size(), 0);
  flow.Evaluate(field, x, FlowRequest(), &jacobian);
  EXPECT_EQ(jacobian.dz_dtheta.size(), 0);
  FlowOutputs no_dJ;
  request.jacobian = true;
  request.jacobian_sensitivities = false;
  flow.Evaluate(field, x, request, &no_dJ);
  EXPECT_EQ(no_dJ.dJ_dtheta.size(), 0);
  const double tol = 1e3 * 1e-10;
  EXPECT_TRUE(DerivativesNear(no_dJ.z, full.z, tol));
  EXPECT_TRUE(DerivativesNear(no_dJ.J, full.J, tol));
  EXPECT_TRUE(DerivativesNear(no_dJ.dz_dtheta, full.dz_dtheta, tol));
  EXPECT_TRUE(DerivativesNear(value.z, full.z, tol));
  EXPECT_TRUE(DerivativesNear(jacobian.z, full.z, tol));
  EXPECT_TRUE(DerivativesNear(jacobian.J, full.J, tol));
  EXPECT_TRUE(DerivativesNear(sensitivities.z, full.z, tol));
  EXPECT_TRUE(DerivativesNear(sensitivities.dz_dtheta, full.dz_dtheta, tol));
}

// Stacking only changes step sizes: one point per block, the default block,
// the whole-block RMS norm, and the simultaneous corrector all agree to the
// tolerance (same 1e3 * rtol as above).
TEST_P(CvodesFlowDimTest, BlockingNormAndMethodChangeResultsOnlyWithinTolerance) {
  const int d = GetParam();
  const TanhTestField field(d, 5, 5, 0.8);
  const Eigen::MatrixXd x = TestPoints(d, 9);
  CvodesFlowOptions options = TightOptions(1.2);
  FlowOutputs reference;
  CvodesFlow(options).Evaluate(field, x, Full(), &reference);
  const double tol = 1e3 * 1e-10;
  auto expect_close = [&](const CvodesFlowOptions& o, const char* what) {
    FlowOutputs out;
    CvodesFlow(o).Evaluate(field, x, Full(), &out);
    EXPECT_TRUE(DerivativesNear(out.z, reference.z, tol)) << what;
    EXPECT_TRUE(DerivativesNear(out.J, reference.J, tol)) << what;
    EXPECT_TRUE(DerivativesNear(out.dz_dtheta, reference.dz_dtheta, tol)) << what;
    EXPECT_TRUE(DerivativesNear(out.dJ_dtheta, reference.dJ_dtheta, tol)) << what;
  };
  CvodesFlowOptions o = options;
  o.points_per_block = 1;
  expect_close(o, "points_per_block = 1");
  o = options;
  o.points_per_block = 4;
  o.error_norm = CvodesErrorNorm::kBlockRms;
  expect_close(o, "block RMS norm");
  o = options;
  o.sensitivity_method = CvodesSensitivityMethod::kSimultaneous;
  expect_close(o, "simultaneous");
  o = options;
  o.sensitivity_error_control = false;
  expect_close(o, "no sensitivity error control");
  o = options;
  o.sensitivity_method = CvodesSensitivityMethod::kStaggered;
  expect_close(o, "staggered");
  o = options;
  o.sensitivity_method = CvodesSensitivityMethod::kStaggered;
  o.sensitivity_error_control = true;
  expect_close(o, "staggered, error control");
  o = options;
  o.sensitivity_method = CvodesSensitivityMethod::kAugmented;
  o.sensitivity_points_per_block = 4;
  expect_close(o, "augmented, 4 points per block");
  o.error_norm = CvodesErrorNorm::kBlockRms;
  expect_close(o, "augmented, block RMS norm");
  o.sensitivity_error_control = true;
  expect_close(o, "augmented, block RMS norm, error control");
  o.error_norm = CvodesErrorNorm::kPointMax;
  expect_close(o, "augmented, error control");
  o = options;
  o.sensitivity_points_per_block = 9;  // more than the 8 points CvodesFlow stages
  expect_close(o, "augmented, one block of 9 points");
}

// V = 0 (all parameters zero): z = x and J = I exactly, and every
// sensitivity is zero, since dV/dtheta and dDV/dtheta vanish at theta = 0
// for the tanh field (tanh(0) = 0, U = 0).
TEST_P(CvodesFlowDimTest, ZeroFieldGivesIdentity) {
  const int d = GetParam();
  TanhTestField field(d, 4, 1);
  field.SetParameters(Eigen::VectorXd::Zero(field.NumParameters()));
  const Eigen::MatrixXd x = TestPoints(d, 6);
  FlowOutputs out;
  CvodesFlow(TightOptions(2.0)).Evaluate(field, x, Full(), &out);
  EXPECT_EQ((out.z - x).cwiseAbs().maxCoeff(), 0.0);
  for (int i = 0; i < x.cols(); ++i) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
    EXPECT_EQ((J - Eigen::MatrixXd::Identity(d, d)).cwiseAbs().maxCoeff(), 0.0);
  }
  EXPECT_EQ(out.dz_dtheta.cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(out.dJ_dtheta.cwiseAbs().maxCoeff(), 0.0);
}

// T = 0 is the identity without calling CVODES.
TEST_P(CvodesFlowDimTest, ZeroHorizonIsIdentity) {
  const int d = GetParam();
  const TanhTestField field(d, 4, 2);
  const Eigen::MatrixXd x = TestPoints(d, 3);
  FlowOutputs out;
  CvodesFlow(TightOptions(0.0)).Evaluate(field, x, Full(), &out);
  EXPECT_EQ(out.z, x);
  for (int i = 0; i < x.cols(); ++i)
    EXPECT_EQ(Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d),
              Eigen::MatrixXd::Identity(d, d));
  EXPECT_EQ(out.dz_dtheta.cwiseAbs().maxCoeff(), 0.0);
}

// gamma(gamma(x, T), -T) = x and J_back(z) J(x) = I, to the tolerance: two
// integrations of O(1) values with global errors of ~100 rtol each -> 1e3 rtol.
TEST_P(CvodesFlowDimTest, BackwardFlowInvertsForwardFlow) {
  const int d = GetParam();
  const TanhTestField field(d, 5, 9, 0.8);
  const Eigen::MatrixXd x = TestPoints(d, 8);
  const CvodesFlow forward(TightOptions(1.5));
  const CvodesFlow backward(TightOptions(-1.5));
  EXPECT_DOUBLE_EQ(backward.Horizon(), -1.5);
  FlowOutputs there, back;
  forward.Evaluate(field, x, FlowRequest(), &there);
  backward.Evaluate(field, there.z, FlowRequest(), &back);
  const double tol = 1e3 * 1e-10;
  EXPECT_LT((back.z - x).cwiseAbs().maxCoeff(), tol);
  EXPECT_LT((forward.Inverse(field, there.z) - x).cwiseAbs().maxCoeff(), tol);
  for (int i = 0; i < x.cols(); ++i) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(there.J.col(i).data(), d, d);
    const Eigen::MatrixXd Jb = Eigen::Map<const Eigen::MatrixXd>(back.J.col(i).data(), d, d);
    EXPECT_LT((Jb * J - Eigen::MatrixXd::Identity(d, d)).cwiseAbs().maxCoeff(), tol);
  }
  // The flow really moved the points (the test would be vacuous otherwise).
  EXPECT_GT((there.z - x).cwiseAbs().maxCoeff(), 0.05);
}

// V(s) = A s has the exact flow z = expm(A T) x, J = expm(A T). The parameter
// sensitivities are checked against central differences of the exact expm
// in A: h = 1e-6, truncation ~h^2 = 1e-12, rounding ~eps/h = 2e-10, so the
// reference is good to ~1e-9 and the CVODES error (~100 rtol = 1e-8 for
// rtol 1e-10) dominates. Tolerance 1e3 * rtol.
TEST_P(CvodesFlowDimTest, LinearFieldMatchesMatrixExponential) {
  const int d = GetParam();
  Eigen::MatrixXd A(d, d);
  for (int a = 0; a < d; ++a)
    for (int b = 0; b < d; ++b) A(a, b) = 0.4 * std::cos(1.7 * a + 2.3 * b + 0.5) - (a == b ? 0.2 : 0.0);
  const LinearTestField field(A);
  const double T = 1.5;
  const Eigen::MatrixXd x = TestPoints(d, 4);
  FlowOutputs out;
  CvodesFlow(TightOptions(T)).Evaluate(field, x, Full(), &out);
  const double tol = 1e3 * 1e-10;
  const Eigen::MatrixXd E = (A * T).exp();
  EXPECT_TRUE(DerivativesNear(out.z, E * x, tol));
  for (int i = 0; i < x.cols(); ++i)
    EXPECT_TRUE(DerivativesNear(Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d), E, tol));
  auto exact_z = [&](const Eigen::VectorXd& theta) {
    const Eigen::MatrixXd At = Eigen::Map<const Eigen::MatrixXd>(theta.data(), d, d) * T;
    return Flatten(At.exp() * x);
  };
  auto exact_J = [&](const Eigen::VectorXd& theta) {
    const Eigen::MatrixXd At = Eigen::Map<const Eigen::MatrixXd>(theta.data(), d, d) * T;
    const Eigen::MatrixXd Et = At.exp();
    Eigen::MatrixXd J(d * d, x.cols());
    for (int i = 0; i < x.cols(); ++i) J.col(i) = Flatten(Et);
    return Flatten(J);
  };
  const double h = 1e-6;
  EXPECT_TRUE(DerivativesNear(out.dz_dtheta, CentralDifferenceJacobian(exact_z, field.Parameters(), h), tol));
  EXPECT_TRUE(DerivativesNear(out.dJ_dtheta, CentralDifferenceJacobian(exact_J, field.Parameters(), h), tol));
}

INSTANTIATE_TEST_SUITE_P(Dims, CvodesFlowDimTest, ::testing::Values(2, 3));

// Blocks are fixed by N and points_per_block alone, one CVODES instance per
// thread: 1 and 2 threads give bit-identical outputs (exact comparison).
TEST(CvodesFlowTest, ThreadCountDoesNotChangeResults) {
  const TanhTestField field(2, 6, 21, 0.8);
  const Eigen::MatrixXd x = TestPoints(2, 37);
  CvodesFlowOptions options;
  options.horizon = 1.5;
  options.rtol = 1e-7;
  options.atol = 1e-9;
  options.points_per_block = 5;  // 8 blocks of 4 or 5 points
  options.sensitivity_method = CvodesSensitivityMethod::kStaggered;
  FlowOutputs one, two;
  CvodesFlowStats stats;
  CvodesFlow(options).Evaluate(field, x, Full(), &one, &stats);
  EXPECT_EQ(stats.num_blocks, 8);
  EXPECT_GT(stats.steps, 0);
  EXPECT_GT(stats.sensitivity_rhs_evaluations, 0);
  options.num_threads = 2;
  CvodesFlow(options).Evaluate(field, x, Full(), &two);
  EXPECT_TRUE(one.z == two.z);
  EXPECT_TRUE(one.J == two.J);
  EXPECT_TRUE(one.dz_dtheta == two.dz_dtheta);
  EXPECT_TRUE(one.dJ_dtheta == two.dJ_dtheta);
  options.num_threads = 3;  // more threads than cores: still identical
  CvodesFlow(options).Evaluate(field, x, Full(), &two);
  EXPECT_TRUE(one.dJ_dtheta == two.dJ_dtheta);
}

// The Flow interface's defaults: a point evaluator that is Evaluate on one
// column, and no reverse mode. CVODES's steps depend on the block's points
// and on whether J is integrated, so the comparison is with blocks of one
// point and the same request (then exact equality).
TEST(CvodesFlowTest, PointEvaluatorIsEvaluateAndThereIsNoReverseMode) {
  const TanhTestField field(2, 6, 21, 0.8);
  const Eigen::MatrixXd x = TestPoints(2, 5);
  CvodesFlowOptions options;
  options.num_threads = 2;
  options.points_per_block = 1;
  const CvodesFlow flow(options);
  FlowOutputs with_J, without_J;
  FlowRequest request;
  flow.Evaluate(field, x, request, &with_J);
  request.jacobian = false;
  flow.Evaluate(field, x, request, &without_J);
  const std::unique_ptr<Flow::PointEvaluator> evaluator = flow.NewPointEvaluator(field);
  Eigen::Vector2d z;
  Eigen::Matrix2d J;
  for (int i = 0; i < x.cols(); ++i) {
    evaluator->Evaluate(x.col(i).data(), z.data(), J.data());
    EXPECT_EQ(z, with_J.z.col(i));
    EXPECT_EQ(Eigen::Map<const Eigen::Vector4d>(J.data()), with_J.J.col(i));
    evaluator->Evaluate(x.col(i).data(), z.data(), nullptr);
    EXPECT_EQ(z, without_J.z.col(i));
  }
  EXPECT_EQ(flow.NumThreads(), 2);
  EXPECT_FALSE(flow.HasAdjoint());
  Eigen::VectorXd theta_bar;
  EXPECT_THROW(flow.Adjoint(field, x, Eigen::MatrixXd::Zero(2, 5), Eigen::MatrixXd(), &theta_bar),
               std::logic_error);
  const Flow::PointCotangent cotangent = [](int, int, const double*, const double*, double*,
                                            double*) { return true; };
  EXPECT_THROW(flow.FusedAdjoint(field, x, true, cotangent, &theta_bar), std::logic_error);
}

// The same for the augmented state (the default method), whose blocks are
// sized by sensitivity_points_per_block; and its results differ from the
// staggered ones (another state, other steps) only within the tolerance:
// a global error of ~100 rtol on O(1) values, tolerance 1e3 rtol.
TEST(CvodesFlowTest, ThreadCountDoesNotChangeAugmentedResults) {
  const TanhTestField field(2, 6, 21, 0.8);
  const Eigen::MatrixXd x = TestPoints(2, 37);
  CvodesFlowOptions options;
  options.horizon = 1.5;
  options.rtol = 1e-7;
  options.atol = 1e-9;
  options.points_per_block = 2;              // used without sensitivities only
  options.sensitivity_points_per_block = 5;  // 8 blocks of 4 or 5 points
  ASSERT_EQ(options.sensitivity_method, CvodesSensitivityMethod::kAugmented);
  for (const bool error_control : {false, true}) {
    SCOPED_TRACE(error_control ? "error control" : "no error control");
    options.sensitivity_error_control = error_control;
    options.num_threads = 1;
    FlowOutputs one, two;
    CvodesFlowStats stats;
    CvodesFlow(options).Evaluate(field, x, Full(), &one, &stats);
    EXPECT_EQ(stats.num_blocks, 8);
    EXPECT_GT(stats.steps, 0);
    EXPECT_EQ(stats.sensitivity_rhs_evaluations, stats.rhs_evaluations);
    options.num_threads = 2;
    CvodesFlow(options).Evaluate(field, x, Full(), &two);
    EXPECT_TRUE(one.z == two.z);
    EXPECT_TRUE(one.J == two.J);
    EXPECT_TRUE(one.dz_dtheta == two.dz_dtheta);
    EXPECT_TRUE(one.dJ_dtheta == two.dJ_dtheta);
    options.num_threads = 3;
    CvodesFlow(options).Evaluate(field, x, Full(), &two);
    EXPECT_TRUE(one.dJ_dtheta == two.dJ_dtheta);

    CvodesFlowOptions staggered = options;
    staggered.sensitivity_method = CvodesSensitivityMethod::kStaggered;
    FlowOutputs reference;
    CvodesFlow(staggered).Evaluate(field, x, Full(), &reference);
    const double tol = 1e3 * 1e-7;
    EXPECT_TRUE(DerivativesNear(one.z, reference.z, tol));
    EXPECT_TRUE(DerivativesNear(one.J, reference.J, tol));
    EXPECT_TRUE(DerivativesNear(one.dz_dtheta, reference.dz_dtheta, tol));
    EXPECT_TRUE(DerivativesNear(one.dJ_dtheta, reference.dJ_dtheta, tol));
    // Not vacuous: the sensitivities are far from zero.
    EXPECT_GT(one.dJ_dtheta.cwiseAbs().maxCoeff(), 0.1);
  }
}

// A field that returns NaN once gamma_0 passes 0.5 (V = (1, 0) before):
// point 1 gets there at t = 0.5, point 0 never. The error names the block,
// the point, the time, and CVODES's flag; nothing is printed.
TEST(CvodesFlowTest, NanFieldIsReportedWithPointAndTime) {
  auto f = [](const double* s, double* v) {
    v[0] = s[0] > 0.5 ? std::numeric_limits<double>::quiet_NaN() : 1.0;
    v[1] = 0.0;
  };
  const PointwiseTestField<decltype(f)> field(2, f);
  Eigen::MatrixXd x(2, 2);
  x << -5.0, 0.0, 0.0, 0.0;
  CvodesFlowOptions options;
  options.horizon = 2.0;
  options.sensitivity_points_per_block = 16;  // both points in one block
  ::testing::internal::CaptureStderr();
  try {
    FlowOutputs out;
    CvodesFlow(options).Evaluate(field, x, Full(), &out);
    FAIL() << "no NumericalError";
  } catch (const NumericalError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("points [0, 2)"), std::string::npos) << message;
    EXPECT_NE(message.find("not finite at point 1"), std::string::npos) << message;
    EXPECT_NE(message.find("CV_"), std::string::npos) << message;
    EXPECT_NE(message.find("t = 0.5"), std::string::npos) << message;
  }
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
}

// V = s^2 componentwise blows up at t = 1/x_0 = 1: a NumericalError with the
// time reached (just short of 1), never a crash or a NaN result.
TEST(CvodesFlowTest, BlowUpIsReported) {
  auto f = [](const double* s, double* v) {
    v[0] = s[0] * s[0];
    v[1] = s[1] * s[1];
  };
  const PointwiseTestField<decltype(f)> field(2, f);
  Eigen::MatrixXd x(2, 1);
  x << 1.0, 0.5;
  CvodesFlowOptions options;
  options.horizon = 2.0;
  ::testing::internal::CaptureStderr();
  try {
    FlowOutputs out;
    CvodesFlow(options).Evaluate(field, x, FlowRequest(), &out);
    FAIL() << "no NumericalError";
  } catch (const NumericalError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("CVODES failed on points [0, 1)"), std::string::npos) << message;
    const auto at = message.find("at t = ");
    ASSERT_NE(at, std::string::npos) << message;
    const double t = std::stod(message.substr(at + 7));
    EXPECT_GT(t, 0.9) << message;
    EXPECT_LE(t, 1.0) << message;
  }
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
}

// Too few steps allowed: CVODES's own CV_TOO_MUCH_WORK with its message.
TEST(CvodesFlowTest, StepLimitIsReported) {
  const TanhTestField field(2, 5, 4, 0.8);
  CvodesFlowOptions options = TightOptions(2.0);
  options.max_steps = 3;
  FlowOutputs out;
  try {
    CvodesFlow(options).Evaluate(field, TestPoints(2, 3), Full(), &out);
    FAIL() << "no NumericalError";
  } catch (const NumericalError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("CV_TOO_MUCH_WORK"), std::string::npos) << message;
    EXPECT_NE(message.find("mxstep"), std::string::npos) << message;
  }
}

// A field that throws: the exception does not unwind through CVODES; it
// becomes a NumericalError carrying the field's message.
TEST(CvodesFlowTest, ThrowingFieldIsReported) {
  auto f = [](const double*, double*) { throw std::runtime_error("boom"); };
  const PointwiseTestField<decltype(f)> field(2, f);
  FlowOutputs out;
  try {
    CvodesFlow(CvodesFlowOptions()).Evaluate(field, TestPoints(2, 2), FlowRequest(), &out);
    FAIL() << "no NumericalError";
  } catch (const NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("boom"), std::string::npos) << e.what();
  }
}

TEST(CvodesFlowTest, BadInputIsRejected) {
  const TanhTestField field(2, 3, 1);
  FlowOutputs out;
  EXPECT_THROW(CvodesFlow(CvodesFlowOptions()).Evaluate(field, TestPoints(3, 2), FlowRequest(), &out),
               InputError);
  Eigen::MatrixXd x = TestPoints(2, 2);
  x(1, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(CvodesFlow(CvodesFlowOptions()).Evaluate(field, x, FlowRequest(), &out), InputError);

  std::string error;
  CvodesFlowOptions options;
  EXPECT_TRUE(options.IsValid(&error));
  options.rtol = 0.0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("cvodes.rtol"), std::string::npos);
  EXPECT_THROW(CvodesFlow{options}, InputError);
  options = CvodesFlowOptions();
  options.atol = 0.0;
  EXPECT_FALSE(options.IsValid(&error));
  options = CvodesFlowOptions();
  options.points_per_block = 0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("points_per_block"), std::string::npos);
  options = CvodesFlowOptions();
  options.sensitivity_points_per_block = 0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("sensitivity_points_per_block"), std::string::npos);
  options = CvodesFlowOptions();
  options.max_order = 13;
  EXPECT_FALSE(options.IsValid(&error));
  options = CvodesFlowOptions();
  options.horizon = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(options.IsValid(&error));
}

TEST(CvodesFlowTest, EnumsRoundTrip) {
  for (auto m : {CvodesSensitivityMethod::kStaggered, CvodesSensitivityMethod::kSimultaneous,
                 CvodesSensitivityMethod::kAugmented})
    EXPECT_EQ(FromString<CvodesSensitivityMethod>(ToString(m)), m);
  for (auto n : {CvodesErrorNorm::kPointMax, CvodesErrorNorm::kBlockRms})
    EXPECT_EQ(FromString<CvodesErrorNorm>(ToString(n)), n);
  EXPECT_THROW(FromString<CvodesSensitivityMethod>("newton"), InputError);
  EXPECT_THROW(FromString<CvodesErrorNorm>("max"), InputError);
}

}  // namespace
}  // namespace diffeoflow::testing
