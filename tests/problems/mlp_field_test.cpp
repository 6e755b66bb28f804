#include "problems/fields/mlp_field.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "integrators/base/errors.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "tests/problems/field_checks.hpp"

namespace diffeoflow {
namespace {

using testing::CheckParameterDerivatives;
using testing::CheckStateDerivatives;
using testing::TestPoints;

struct MlpCase {
  std::vector<int> layers;
};

class MlpFieldDerivatives : public ::testing::TestWithParam<MlpCase> {};

// Default PyTorch-style init keeps activations O(1) near the box; at |s| ~ 5
// pre-activations reach ~5 and some hidden units sit deep in the ELU's
// exponential tail, others in its linear part: both branches are exercised.
// h = 1e-6: truncation h^2 |V'''| / 6 ~ 1e-12 for O(1) third derivatives,
// rounding eps |V| / h ~ 2e-10: tol 1e-7 (a factor ~500). ELU'' jumps at
// z = 0: a difference straddles a kink only if some |z_j| < h |dz_j/ds|
// (~1e-6); the fixed seeds here avoid that, and a straddle would show as an
// O(1) error in one D2V entry, not as a small drift.
TEST_P(MlpFieldDerivatives, MatchCentralDifferencesNearAndFar) {
  const MlpCase c = GetParam();
  const int d = c.layers.front();
  MlpField field(c.layers, 3);
  for (const Eigen::VectorXd& s : TestPoints(d, 3, 3, 41)) {
    CheckStateDerivatives(field, s, 1e-6, 1e-7);
    CheckParameterDerivatives(field, s, 1e-6, 1e-7);
    // The state adjoint differences the same DV values as the D2V check.
    testing::CheckStateAdjoint(field, s, 1e-6, 1e-7);
  }
}

INSTANTIATE_TEST_SUITE_P(Architectures, MlpFieldDerivatives,
                         ::testing::Values(MlpCase{{2, 50, 50, 2}}, MlpCase{{3, 50, 50, 3}},
                                           MlpCase{{2, 7, 2}}, MlpCase{{3, 6, 5, 4, 3}},
                                           MlpCase{{2, 2}}));

// Random parameters (beyond the init scale) also pass.
TEST(MlpField, DerivativesWithRandomParameters) {
  MlpField field({2, 9, 8, 2}, 1);
  field.SetParameters(testing::RandomParameters(field.NumParameters(), 0.8, 12));
  for (const Eigen::VectorXd& s : TestPoints(2, 2, 2, 43)) {
    CheckStateDerivatives(field, s, 1e-6, 1e-7);
    CheckParameterDerivatives(field, s, 1e-6, 1e-7);
    // The state adjoint differences the same DV values as the D2V check.
    testing::CheckStateAdjoint(field, s, 1e-6, 1e-7);
  }
}

// The documented layout and initialisation: P, offsets, bounds 1/sqrt(fan_in).
TEST(MlpField, LayoutAndInitialisation) {
  const MlpField field(2, 5);
  EXPECT_EQ(field.Layers(), (std::vector<int>{2, 50, 50, 2}));
  EXPECT_EQ(field.NumParameters(), 50 * 3 + 50 * 51 + 2 * 51);
  EXPECT_EQ(field.LayerOffset(0), 0);
  EXPECT_EQ(field.LayerOffset(1), 150);
  EXPECT_EQ(field.LayerOffset(2), 150 + 2550);
  const Eigen::VectorXd& theta = field.Parameters();
  const double bounds[3] = {1 / std::sqrt(2.0), 1 / std::sqrt(50.0), 1 / std::sqrt(50.0)};
  const int sizes[3] = {150, 2550, 102};
  for (int l = 0; l < 3; ++l) {
    const Eigen::VectorXd block = theta.segment(field.LayerOffset(l), sizes[l]);
    EXPECT_LE(block.cwiseAbs().maxCoeff(), bounds[l]);
    // U(-b, b) has std b / sqrt(3); the max over >= 150 draws exceeds 0.9 b
    // with probability 1 - 0.95^150.
    EXPECT_GT(block.cwiseAbs().maxCoeff(), 0.9 * bounds[l]);
  }
  // Same seed, same init; another seed, independent draws.
  const MlpField same(2, 5), other(2, 6);
  EXPECT_EQ(same.Parameters(), field.Parameters());
  EXPECT_EQ((other.Parameters().array() == field.Parameters().array()).count(), 0);
  EXPECT_EQ(field.Name(), "mlp");
}

// The layout by its effect: with all weights zero except b_L, V = b_L.
TEST(MlpField, OutputBiasSitsAtTheEnd) {
  MlpField field({3, 4, 3}, 1);
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(field.NumParameters());
  theta.tail(3) << 1.0, -2.0, 3.0;
  field.SetParameters(theta);
  auto ws = field.NewWorkspace();
  const Eigen::Vector3d s(0.3, 0.1, -0.7);
  Eigen::Vector3d v;
  field.Evaluate(s.data(), v.data(), nullptr, nullptr, *ws);
  EXPECT_EQ(v, Eigen::Vector3d(1.0, -2.0, 3.0));
}

// The RK4 adjoint through MlpField::AccumulateAdjoint (state adjoint by one
// reverse sweep, no D2V) against the transposed dense sensitivities (which
// go through ParameterJacobian and D2V: an independent path), against
// central differences of L = sum_i z_bar_i . z_i + J_bar_i . J_i in x and,
// for a small net, in theta; and 1 vs 2 threads bit for bit.
TEST(MlpField, Rk4AdjointMatchesSensitivitiesAndCentralDifferences) {
  for (const std::vector<int>& layers : {std::vector<int>{2, 50, 50, 2}, {2, 7, 6, 2}}) {
    MlpField field(layers, 4);
    const int d = 2, dd = 4, P = field.NumParameters();
    const int N = 70;
    const Eigen::VectorXd x_flat = 0.5 * testing::RandomParameters(d * N, 1.0, 5);
    const Eigen::Map<const Eigen::MatrixXd> x(x_flat.data(), d, N);
    const Eigen::VectorXd zb = testing::RandomParameters(d * N, 1.0, 6);
    const Eigen::VectorXd Jb = testing::RandomParameters(dd * N, 1.0, 7);
    const Eigen::Map<const Eigen::MatrixXd> z_bar(zb.data(), d, N);
    const Eigen::Map<const Eigen::MatrixXd> J_bar(Jb.data(), dd, N);
    ExplicitRkFlow::Options options;  // RK4, K = 4, T = 2: the seed's map
    FlowOutputs out;
    FlowRequest request;
    request.parameter_sensitivities = true;
    ExplicitRkFlow(options).Evaluate(field, x, request, &out);
    Eigen::VectorXd expected = Eigen::VectorXd::Zero(P);
    for (int i = 0; i < N; ++i) {
      expected += out.dz_dtheta.middleRows(d * i, d).transpose() * z_bar.col(i) +
                  out.dJ_dtheta.middleRows(dd * i, dd).transpose() * J_bar.col(i);
    }
    Eigen::VectorXd theta_bar[2];
    Eigen::MatrixXd x_bar[2];
    for (int t = 0; t < 2; ++t) {
      options.num_threads = t + 1;
      ExplicitRkFlow(options).Adjoint(field, x, z_bar, J_bar, &theta_bar[t], &x_bar[t]);
    }
    EXPECT_EQ(theta_bar[0], theta_bar[1]);
    EXPECT_EQ(x_bar[0], x_bar[1]);
    // Same products in another association: ~1e-15 relative; 1e-12 leaves
    // room for cancellation among the 70 points.
    EXPECT_LE((theta_bar[0] - expected).norm(), 1e-12 * expected.norm());

    // L ~ 100 (70 points, unit cotangents). h = 1e-6: rounding eps L / h ~
    // 2e-8, truncation h^2 |d3L| / 6 ~ 1e-10: tol 1e-6 relative to
    // max(1, |grad|). The ELU kinks: a difference straddles z_j = 0 only if
    // some |z_j| < 1e-6 along the flow; the fixed seeds avoid it, and a
    // straddle would give an O(1) error.
    const ExplicitRkFlow flow(options);
    auto loss = [&](const VectorField& f, const Eigen::MatrixXd& points) {
      FlowOutputs o;
      FlowRequest r;
      flow.Evaluate(f, points, r, &o);
      Eigen::VectorXd value(1);
      value[0] = o.z.cwiseProduct(z_bar).sum() + o.J.cwiseProduct(J_bar).sum();
      return value;
    };
    auto loss_of_x = [&](const Eigen::VectorXd& flat) {
      return loss(field, Eigen::Map<const Eigen::MatrixXd>(flat.data(), d, N));
    };
    EXPECT_TRUE(testing::DerivativesNear(
        Eigen::Map<const Eigen::MatrixXd>(x_bar[0].data(), 1, d * N),
        testing::CentralDifferenceJacobian(loss_of_x, x_flat, 1e-6), 1e-6));
    if (P < 200) {
      MlpField probe = field;
      auto loss_of_theta = [&](const Eigen::VectorXd& p) {
        probe.SetParameters(p);
        return loss(probe, x);
      };
      EXPECT_TRUE(testing::DerivativesNear(
          theta_bar[0].transpose(),
          testing::CentralDifferenceJacobian(loss_of_theta, field.Parameters(), 1e-6), 1e-6));
    }
  }
}

TEST(MlpField, BadInputThrows) {
  EXPECT_THROW(MlpField(std::vector<int>{2}, 1), InputError);
  EXPECT_THROW(MlpField(std::vector<int>{2, 5, 3}, 1), InputError);
  EXPECT_THROW(MlpField(std::vector<int>{2, 0, 2}, 1), InputError);
  MlpField field(2, 1);
  EXPECT_THROW(field.SetParameters(Eigen::VectorXd::Zero(3)), std::invalid_argument);
}

}  // namespace
}  // namespace diffeoflow

namespace diffeoflow {
namespace {

// Layer sizes are checked (in 64 bits) before anything is allocated: a
// hidden layer of 1e9 overflowed the int parameter count and segfaulted.
TEST(MlpFieldTest, HugeLayersAreRefusedBeforeAllocating) {
  for (const std::vector<int>& layers :
       {std::vector<int>{2, 1000000000, 2}, std::vector<int>{2, 4096, 4096, 4096, 2},
        std::vector<int>{2, 0, 2}, std::vector<int>{2, 50, 3}, std::vector<int>(20, 2)}) {
    EXPECT_THROW(MlpField(layers, 1), InputError) << layers.size();
  }
  EXPECT_EQ(MlpField(std::vector<int>{2, 4096, 2}, 1).NumParameters(), 4096 * 3 + 2 * 4097);
}

}  // namespace
}  // namespace diffeoflow
