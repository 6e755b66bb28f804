// ExplicitRkFlow: exact tangents of the discrete Euler and RK4 maps, the
// Newton inverse, the adjoint, thread reproducibility and convergence order.
#include "integrators/explicit_rk_flow.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>
#include <tuple>

#include "integrators/base/errors.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/tanh_test_field.hpp"

namespace diffeoflow::testing {
namespace {

ExplicitRkFlow MakeFlow(RkScheme scheme, int steps, double horizon, int threads = 1) {
  ExplicitRkFlow::Options options;
  options.scheme = scheme;
  options.steps = steps;
  options.horizon = horizon;
  options.num_threads = threads;
  return ExplicitRkFlow(options);
}

// Random points in [-1, 1]^d, one far outside (|x| = 3) and the origin.
Eigen::MatrixXd TestPoints(int d, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  Eigen::MatrixXd x(d, 5);
  for (int i = 0; i < 3; ++i)
    for (int a = 0; a < d; ++a) x(a, i) = uniform(rng);
  Eigen::VectorXd far(d);
  for (int a = 0; a < d; ++a) far[a] = uniform(rng);
  x.col(3) = 3.0 * far.normalized();
  x.col(4).setZero();
  return x;
}

Eigen::MatrixXd RandomMatrix(int rows, int cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index k = 0; k < m.size(); ++k) m.data()[k] = normal(rng);
  return m;
}

FlowOutputs EvaluateAll(const ExplicitRkFlow& flow, const VectorField& field,
                        const Eigen::MatrixXd& x) {
  FlowOutputs out;
  FlowRequest request;
  request.jacobian = true;
  request.parameter_sensitivities = true;
  flow.Evaluate(field, x, request, &out);
  return out;
}

// (dim, scheme)
class ExplicitRkFlowTest : public ::testing::TestWithParam<std::tuple<int, RkScheme>> {
 protected:
  int Dim() const { return std::get<0>(GetParam()); }
  RkScheme Scheme() const { return std::get<1>(GetParam()); }
};

TEST_P(ExplicitRkFlowTest, TangentsMatchCentralDifferences) {
  const int d = Dim();
  // T = 2 with K = 4 is the seed's setting (h = 0.5).
  const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0);
  TanhTestField field(d, 6, 11);
  const int P = field.NumParameters();
  const Eigen::VectorXd theta = field.Parameters();
  const Eigen::MatrixXd points = TestPoints(d, 3);
  // h = 1e-6: truncation ~h^2 |g'''| ~ 1e-12, rounding ~eps |g| / h ~ 1e-9
  // for |z| ~ 3 (and J, itself exact to ~1e-15). tol 1e-7 is 100x above
  // that; a wrong tangent term is off by O(h_rk) = O(0.5) relative.
  const double fd_step = 1e-6, tol = 1e-7;

  for (int i = 0; i < points.cols(); ++i) {
    SCOPED_TRACE("point " + std::to_string(i));
    const Eigen::VectorXd x = points.col(i);
    const FlowOutputs out = EvaluateAll(flow, field, x);

    auto z_of_x = [&](const Eigen::VectorXd& y) {
      return Eigen::VectorXd(EvaluateAll(flow, field, y).z.col(0));
    };
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.data(), d, d);
    EXPECT_TRUE(DerivativesNear(J, CentralDifferenceJacobian(z_of_x, x, fd_step), tol));

    TanhTestField probe = field;
    auto z_of_theta = [&](const Eigen::VectorXd& p) {
      probe.SetParameters(p);
      return Eigen::VectorXd(EvaluateAll(flow, probe, x).z.col(0));
    };
    auto J_of_theta = [&](const Eigen::VectorXd& p) {
      probe.SetParameters(p);
      return Eigen::VectorXd(EvaluateAll(flow, probe, x).J.col(0));
    };
    ASSERT_EQ(out.dz_dtheta.rows(), d);
    ASSERT_EQ(out.dz_dtheta.cols(), P);
    EXPECT_TRUE(DerivativesNear(out.dz_dtheta,
                                CentralDifferenceJacobian(z_of_theta, theta, fd_step), tol));
    EXPECT_TRUE(DerivativesNear(out.dJ_dtheta,
                                CentralDifferenceJacobian(J_of_theta, theta, fd_step), tol));
  }
}

TEST_P(ExplicitRkFlowTest, BatchLayoutAndPointApiAgree) {
  const int d = Dim(), dd = d * d;
  const ExplicitRkFlow flow = MakeFlow(Scheme(), 3, -1.5);
  TanhTestField field(d, 4, 5);
  const int P = field.NumParameters();
  const Eigen::MatrixXd x = TestPoints(d, 8);
  const FlowOutputs batch = EvaluateAll(flow, field, x);
  ASSERT_EQ(batch.dz_dtheta.rows(), d * x.cols());
  ASSERT_EQ(batch.dJ_dtheta.rows(), dd * x.cols());

  auto ws = flow.NewPointWorkspace(field, true, true);
  Eigen::VectorXd z(d);
  Eigen::MatrixXd J(d, d), dz(d, P), dJ(dd, P);
  for (int i = 0; i < x.cols(); ++i) {
    // The per-point kernels are the batch kernels: exact equality.
    flow.EvaluatePointSensitivities(field, x.col(i).data(), z.data(), J.data(), dz.data(),
                                    dJ.data(), ws);
    EXPECT_EQ(z, batch.z.col(i));
    EXPECT_EQ(Eigen::Map<Eigen::VectorXd>(J.data(), dd), batch.J.col(i));
    EXPECT_EQ(dz, batch.dz_dtheta.middleRows(d * i, d));
    EXPECT_EQ(dJ, batch.dJ_dtheta.middleRows(dd * i, dd));
    flow.EvaluatePoint(field, x.col(i).data(), z.data(), J.data(), ws);
    EXPECT_EQ(z, batch.z.col(i));
    EXPECT_EQ(Eigen::Map<Eigen::VectorXd>(J.data(), dd), batch.J.col(i));
  }
  // So is the Flow interface's point evaluator, with and without J.
  const std::unique_ptr<Flow::PointEvaluator> evaluator =
      flow.NewPointEvaluator(field);
  for (int i = 0; i < x.cols(); ++i) {
    evaluator->Evaluate(x.col(i).data(), z.data(), J.data());
    EXPECT_EQ(z, batch.z.col(i));
    EXPECT_EQ(Eigen::Map<Eigen::VectorXd>(J.data(), dd), batch.J.col(i));
    z.setZero();
    evaluator->Evaluate(x.col(i).data(), z.data(), nullptr);
    EXPECT_EQ(z, batch.z.col(i));
  }
  EXPECT_TRUE(flow.HasAdjoint());
  EXPECT_EQ(flow.NumThreads(), flow.options().num_threads);

  // Requests leave the members they do not ask for empty.
  FlowOutputs only_z;
  FlowRequest request;
  request.jacobian = false;
  flow.Evaluate(field, x, request, &only_z);
  EXPECT_EQ(only_z.z, batch.z);
  EXPECT_EQ(only_z.J.size(), 0);
  EXPECT_EQ(only_z.dz_dtheta.size(), 0);
  EXPECT_EQ(only_z.dJ_dtheta.size(), 0);
  request.parameter_sensitivities = true;
  flow.Evaluate(field, x, request, &only_z);
  EXPECT_EQ(only_z.dz_dtheta, batch.dz_dtheta);
  EXPECT_EQ(only_z.dJ_dtheta.size(), 0);
  // J and dz/dtheta without dJ/dtheta: the same bits.
  FlowOutputs no_dJ;
  request.jacobian = true;
  request.jacobian_sensitivities = false;
  flow.Evaluate(field, x, request, &no_dJ);
  EXPECT_EQ(no_dJ.z, batch.z);
  EXPECT_EQ(no_dJ.J, batch.J);
  EXPECT_EQ(no_dJ.dz_dtheta, batch.dz_dtheta);
  EXPECT_EQ(no_dJ.dJ_dtheta.size(), 0);
}

TEST_P(ExplicitRkFlowTest, AdjointEqualsTransposedSensitivities) {
  const int d = Dim(), dd = d * d;
  const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0);
  TanhTestField field(d, 6, 13);
  const int P = field.NumParameters();
  const Eigen::MatrixXd x = TestPoints(d, 21);
  const int N = static_cast<int>(x.cols());
  const Eigen::MatrixXd z_bar = RandomMatrix(d, N, 1);
  const Eigen::MatrixXd J_bar = RandomMatrix(dd, N, 2);
  const FlowOutputs out = EvaluateAll(flow, field, x);

  Eigen::VectorXd expected = Eigen::VectorXd::Zero(P);
  Eigen::VectorXd expected_z_only = Eigen::VectorXd::Zero(P);
  for (int i = 0; i < N; ++i) {
    expected_z_only += out.dz_dtheta.middleRows(d * i, d).transpose() * z_bar.col(i);
    expected += out.dz_dtheta.middleRows(d * i, d).transpose() * z_bar.col(i) +
                out.dJ_dtheta.middleRows(dd * i, dd).transpose() * J_bar.col(i);
  }
  Eigen::VectorXd theta_bar;
  Eigen::MatrixXd x_bar;
  flow.Adjoint(field, x, z_bar, J_bar, &theta_bar, &x_bar);
  // Same products summed in another order: agreement to rounding, ~1e-15
  // relative; 1e-12 leaves room for cancellation among the P terms.
  EXPECT_LE((theta_bar - expected).norm(), 1e-12 * expected.norm());

  Eigen::VectorXd theta_bar_z;
  Eigen::MatrixXd x_bar_z;
  flow.Adjoint(field, x, z_bar, Eigen::MatrixXd(), &theta_bar_z, &x_bar_z);
  EXPECT_LE((theta_bar_z - expected_z_only).norm(), 1e-12 * expected_z_only.norm());
  for (int i = 0; i < N; ++i) {
    const Eigen::Map<const Eigen::MatrixXd> J(out.J.col(i).data(), d, d);
    const Eigen::VectorXd expected_x_bar = J.transpose() * z_bar.col(i);
    EXPECT_LE((x_bar_z.col(i) - expected_x_bar).norm(), 1e-12 * expected_x_bar.norm());
  }

  // Against central differences of L = sum_i z_bar_i . z_i + J_bar_i . J_i,
  // in theta and in each x_i. h = 1e-6, L ~ 10: rounding ~eps L / h ~ 1e-9,
  // truncation ~1e-12 -> tol 1e-7 relative to max(1, |grad|).
  const double fd_step = 1e-6, tol = 1e-7;
  auto loss = [&](const VectorField& f, const Eigen::MatrixXd& points) {
    const FlowOutputs o = EvaluateAll(flow, f, points);
    Eigen::VectorXd value(1);
    value[0] = (o.z.cwiseProduct(z_bar)).sum() + (o.J.cwiseProduct(J_bar)).sum();
    return value;
  };
  TanhTestField probe = field;
  auto loss_of_theta = [&](const Eigen::VectorXd& p) {
    probe.SetParameters(p);
    return loss(probe, x);
  };
  EXPECT_TRUE(DerivativesNear(
      theta_bar.transpose(),
      CentralDifferenceJacobian(loss_of_theta, field.Parameters(), fd_step), tol));
  auto loss_of_x = [&](const Eigen::VectorXd& flat) {
    return loss(field, Eigen::Map<const Eigen::MatrixXd>(flat.data(), d, N));
  };
  const Eigen::VectorXd x_flat = Eigen::Map<const Eigen::VectorXd>(x.data(), d * N);
  EXPECT_TRUE(DerivativesNear(Eigen::Map<const Eigen::MatrixXd>(x_bar.data(), 1, d * N),
                              CentralDifferenceJacobian(loss_of_x, x_flat, fd_step), tol));
}

TEST_P(ExplicitRkFlowTest, NewtonInverseRecoversPoints) {
  const int d = Dim();
  const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0);
  TanhTestField field(d, 6, 17);
  const Eigen::MatrixXd x = TestPoints(d, 4);
  FlowOutputs out;
  flow.Evaluate(field, x, FlowRequest{}, &out);
  Eigen::MatrixXd x_back;
  std::vector<InverseSummary> summaries;
  flow.Inverse(field, out.z, &x_back, &summaries);
  for (int i = 0; i < x.cols(); ++i) {
    SCOPED_TRACE("point " + std::to_string(i));
    EXPECT_TRUE(summaries[i].converged);
    EXPECT_LE(summaries[i].iterations, 10);
    // Newton stops at |d_h(x) - z| <= 1e-12 max(1, |z|); with |J^-1| = O(1)
    // the error in x is of that order: 1e-10 leaves a factor 30 for |J^-1|.
    EXPECT_LE((x_back.col(i) - x.col(i)).cwiseAbs().maxCoeff(), 1e-10);
  }
  // The per-point call is the same computation.
  auto ws = flow.NewPointWorkspace(field);
  Eigen::VectorXd x_point(d);
  InverseSummary summary;
  EXPECT_TRUE(flow.InversePoint(field, out.z.col(3).data(), x_point.data(), ws, &summary));
  EXPECT_EQ(x_point, x_back.col(3));
  EXPECT_EQ(summary.iterations, summaries[3].iterations);
}

TEST_P(ExplicitRkFlowTest, ZeroFieldIsTheIdentity) {
  const int d = Dim();
  const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0);
  TanhTestField field(d, 3, 1);
  field.SetParameters(Eigen::VectorXd::Zero(field.NumParameters()));
  const Eigen::MatrixXd x = TestPoints(d, 9);
  const FlowOutputs out = EvaluateAll(flow, field, x);
  // V = 0 and DV = 0 exactly, so every stage adds exact zeros.
  EXPECT_EQ(out.z, x);
  for (int i = 0; i < x.cols(); ++i) {
    EXPECT_EQ(Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d),
              Eigen::MatrixXd::Identity(d, d));
  }
  // The sensitivities are not zero (dV/dW = tanh(U s + c) != 0 even at W = 0):
  // with V = 0, dz/dtheta = T dV/dtheta(x) exactly for both schemes.
  const int P = field.NumParameters();
  auto ws = field.NewWorkspace();
  Eigen::MatrixXd dV(d, P);
  field.ParameterJacobian(x.col(0).data(), dV.data(), nullptr, *ws);
  EXPECT_LE((out.dz_dtheta.topRows(d) - 2.0 * dV).cwiseAbs().maxCoeff(), 1e-14);
}

TEST_P(ExplicitRkFlowTest, OneAndTwoThreadsBitIdentical) {
  const int d = Dim(), dd = d * d;
  TanhTestField field(d, 5, 23);
  // 150 points: three adjoint chunks of 64, split unevenly over 2 threads.
  const Eigen::MatrixXd x = RandomMatrix(d, 150, 5);
  const Eigen::MatrixXd z_bar = RandomMatrix(d, 150, 6);
  const Eigen::MatrixXd J_bar = RandomMatrix(dd, 150, 7);
  FlowOutputs out[2];
  Eigen::VectorXd theta_bar[2];
  Eigen::MatrixXd x_bar[2], x_inv[2];
  for (int t = 0; t < 2; ++t) {
    const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0, t + 1);
    out[t] = EvaluateAll(flow, field, x);
    flow.Adjoint(field, x, z_bar, J_bar, &theta_bar[t], &x_bar[t]);
    flow.Inverse(field, out[t].z, &x_inv[t]);
  }
  EXPECT_EQ(out[0].z, out[1].z);
  EXPECT_EQ(out[0].J, out[1].J);
  EXPECT_EQ(out[0].dz_dtheta, out[1].dz_dtheta);
  EXPECT_EQ(out[0].dJ_dtheta, out[1].dJ_dtheta);
  EXPECT_EQ(theta_bar[0], theta_bar[1]);
  EXPECT_EQ(x_bar[0], x_bar[1]);
  EXPECT_EQ(x_inv[0], x_inv[1]);
}

// FusedAdjoint: the cotangents computed from each point's own z_i, J_i (here
// z_bar_i = z_i + c_i, J_bar_i = J_i + C_i, i.e. L = sum |z_i|^2/2 + |J_i|^2/2 +
// linear terms) give exactly Adjoint's result for the same z_bar, J_bar
// (same operations in the same order: ==), on 1 and 2 threads alike; a
// cotangent that returns false aborts the sweep.
TEST_P(ExplicitRkFlowTest, FusedAdjointEqualsAdjointWithTheSameCotangents) {
  const int d = Dim(), dd = d * d;
  TanhTestField field(d, 5, 29);
  // 150 points: three adjoint chunks, split unevenly over 2 threads.
  const Eigen::MatrixXd x = RandomMatrix(d, 150, 8);
  const int N = static_cast<int>(x.cols());
  const Eigen::MatrixXd c = RandomMatrix(d, N, 9);
  const Eigen::MatrixXd C = RandomMatrix(dd, N, 10);
  Eigen::VectorXd theta_bar[2];
  Eigen::MatrixXd x_bar[2];
  for (int t = 0; t < 2; ++t) {
    const ExplicitRkFlow flow = MakeFlow(Scheme(), 4, 2.0, t + 1);
    FlowOutputs out;
    FlowRequest request;
    request.jacobian = true;
    flow.Evaluate(field, x, request, &out);
    const Eigen::MatrixXd z_bar = out.z + c;
    const Eigen::MatrixXd J_bar = out.J + C;
    Eigen::VectorXd expected;
    Eigen::MatrixXd expected_x_bar;
    flow.Adjoint(field, x, z_bar, J_bar, &expected, &expected_x_bar);
    Eigen::MatrixXd seen_z(d, N), seen_J(dd, N);
    auto cotangent = [&](int thread, int i, const double* z, const double* J, double* zb,
                         double* Jb) {
      EXPECT_TRUE(thread >= 0 && thread <= t) << thread;
      for (int a = 0; a < d; ++a) {
        seen_z(a, i) = z[a];
        zb[a] = z[a] + c(a, i);
      }
      for (int k = 0; k < dd; ++k) {
        EXPECT_EQ(Jb[k], 0.0);  // zeroed before the call
        seen_J(k, i) = J[k];
        Jb[k] = J[k] + C(k, i);
      }
      return true;
    };
    ASSERT_TRUE(flow.FusedAdjoint(field, x, true, cotangent, &theta_bar[t], &x_bar[t]));
    EXPECT_EQ(seen_z, out.z);
    EXPECT_EQ(seen_J, out.J);
    EXPECT_EQ(theta_bar[t], expected);
    EXPECT_EQ(x_bar[t], expected_x_bar);

    // Without J: J is null and J_bar is not asked for.
    Eigen::VectorXd expected_z_only, theta_bar_z_only;
    flow.Adjoint(field, x, z_bar, Eigen::MatrixXd(), &expected_z_only);
    auto z_only = [&](int, int i, const double* z, const double* J, double* zb, double* Jb) {
      EXPECT_EQ(J, nullptr);
      EXPECT_EQ(Jb, nullptr);
      for (int a = 0; a < d; ++a) zb[a] = z[a] + c(a, i);
      return true;
    };
    ASSERT_TRUE(flow.FusedAdjoint(field, x, false, z_only, &theta_bar_z_only));
    EXPECT_EQ(theta_bar_z_only, expected_z_only);

    auto fail_at_100 = [&](int, int i, const double*, const double*, double* zb, double*) {
      for (int a = 0; a < d; ++a) zb[a] = 0.0;
      return i != 100;
    };
    Eigen::VectorXd unused;
    EXPECT_FALSE(flow.FusedAdjoint(field, x, true, fail_at_100, &unused));
  }
  EXPECT_EQ(theta_bar[0], theta_bar[1]);
  EXPECT_EQ(x_bar[0], x_bar[1]);
}

INSTANTIATE_TEST_SUITE_P(DimsAndSchemes, ExplicitRkFlowTest,
                         ::testing::Combine(::testing::Values(2, 3),
                                            ::testing::Values(RkScheme::kEuler, RkScheme::kRk4)),
                         [](const auto& info) {
                           return "d" + std::to_string(std::get<0>(info.param)) + "_" +
                                  ToString(std::get<1>(info.param));
                         });

// Max error over the test points of d_h against a K = 512 RK4 reference.
double GlobalError(RkScheme scheme, int steps, const VectorField& field, const Eigen::MatrixXd& x) {
  FlowOutputs reference, approx;
  FlowRequest request;
  request.jacobian = false;
  MakeFlow(RkScheme::kRk4, 512, 2.0).Evaluate(field, x, request, &reference);
  MakeFlow(scheme, steps, 2.0).Evaluate(field, x, request, &approx);
  return (approx.z - reference.z).cwiseAbs().maxCoeff();
}

TEST(ExplicitRkFlowOrderTest, Rk4GlobalErrorIsFourthOrder) {
  TanhTestField field(2, 6, 29);
  const Eigen::MatrixXd x = TestPoints(2, 30);
  // K = 16 -> 32: h = 0.125 -> 0.0625 is in the asymptotic regime and the
  // K = 512 reference error (~(16/512)^4 ~ 1e-6 of the K = 16 error) is
  // negligible.
  const double e16 = GlobalError(RkScheme::kRk4, 16, field, x);
  const double e32 = GlobalError(RkScheme::kRk4, 32, field, x);
  const double ratio = e16 / e32;
  RecordProperty("rk4_error_ratio", std::to_string(ratio));
  std::printf("RK4 global error K=16: %.3e, K=32: %.3e, ratio %.2f (expect ~16)\n", e16, e32,
              ratio);
  EXPECT_GT(ratio, 13.0);
  EXPECT_LT(ratio, 19.0);
}

TEST(ExplicitRkFlowOrderTest, EulerGlobalErrorIsFirstOrder) {
  TanhTestField field(2, 6, 29);
  const Eigen::MatrixXd x = TestPoints(2, 30);
  const double e64 = GlobalError(RkScheme::kEuler, 64, field, x);
  const double e128 = GlobalError(RkScheme::kEuler, 128, field, x);
  std::printf("Euler global error K=64: %.3e, K=128: %.3e, ratio %.2f (expect ~2)\n", e64,
              e128, e64 / e128);
  EXPECT_GT(e64 / e128, 1.8);
  EXPECT_LT(e64 / e128, 2.2);
}

TEST(ExplicitRkFlowOrderTest, BackwardFlowInvertsForwardToHighOrder) {
  TanhTestField field(2, 6, 31);
  const Eigen::MatrixXd x = TestPoints(2, 32);
  auto round_trip_error = [&](int steps) {
    const ExplicitRkFlow forward = MakeFlow(RkScheme::kRk4, steps, 2.0);
    const ExplicitRkFlow backward = forward.Backward();
    EXPECT_EQ(backward.Horizon(), -2.0);
    FlowOutputs z, x_back;
    FlowRequest request;
    request.jacobian = false;
    forward.Evaluate(field, x, request, &z);
    backward.Evaluate(field, z.z, request, &x_back);
    return (x_back.z - x).cwiseAbs().maxCoeff();
  };
  const double e8 = round_trip_error(8);
  const double e16 = round_trip_error(16);
  std::printf("RK4 backward(forward(x)) - x, K=8: %.3e, K=16: %.3e, ratio %.2f\n", e8, e16,
              e8 / e16);
  // Not exactly the inverse, but at least O(h^4). Measured: ratio 32, i.e.
  // O(h^5): RK4's local error is C h^5, odd in h, so the leading global
  // error terms of the forward and the backward sweep cancel in the round
  // trip and the next order remains.
  EXPECT_GT(e8, 1e-12);
  EXPECT_GT(e8 / e16, 26.0);
  EXPECT_LT(e8 / e16, 38.0);
}

TEST(ExplicitRkFlowNewtonTest, ReportsNonConvergence) {
  ExplicitRkFlow::Options options;
  options.newton_max_iterations = 1;
  options.newton_tolerance = 1e-300;  // unreachable: Newton must give up
  const ExplicitRkFlow flow(options);
  TanhTestField field(2, 6, 17);
  const Eigen::MatrixXd z = TestPoints(2, 4);
  Eigen::MatrixXd x;
  std::vector<InverseSummary> summaries;
  flow.Inverse(field, z, &x, &summaries);
  for (const auto& summary : summaries) {
    EXPECT_FALSE(summary.converged);
    EXPECT_EQ(summary.iterations, 1);
  }
  EXPECT_THROW(flow.Inverse(field, z, &x), NumericalError);
}

TEST(ExplicitRkFlowOptionsTest, ValidatesAndParses) {
  ExplicitRkFlow::Options options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  options.steps = 0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("steps"), std::string::npos);
  EXPECT_THROW(ExplicitRkFlow{options}, InputError);
  options.steps = 4;
  options.num_threads = 0;
  EXPECT_THROW(ExplicitRkFlow{options}, InputError);

  for (RkScheme scheme : {RkScheme::kEuler, RkScheme::kRk4}) {
    EXPECT_EQ(FromString<RkScheme>(ToString(scheme)), scheme);
  }
  EXPECT_THROW(FromString<RkScheme>("rk45"), InputError);
}

}  // namespace
}  // namespace diffeoflow::testing
