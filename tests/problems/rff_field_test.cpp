#include "problems/fields/rff_field.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "integrators/base/errors.hpp"
#include "tests/problems/field_checks.hpp"

namespace diffeoflow {
namespace {

using testing::CheckParameterDerivatives;
using testing::CheckStateDerivatives;
using testing::RandomParameters;
using testing::TestPoints;

class RffFieldDerivatives : public ::testing::TestWithParam<int> {};

// l = 60 as in the seed: |alpha| ~ sqrt(120) ~ 11 per coordinate, so V''' ~
// 11^3 |V|. h = 1e-6: truncation h^2 |alpha|^2 / 6 ~ 2e-11 relative to DV,
// rounding eps |V| / h ~ 2e-10 relative to |V| <= |DV|: tol 2e-8 leaves a
// factor 100; a wrong sign or factor in any derivative gives O(1).
// In theta the field is linear: the difference is exact up to rounding.
TEST_P(RffFieldDerivatives, MatchCentralDifferencesNearAndFar) {
  const int d = GetParam();
  RffField field(d, 40, 60.0, 5);
  field.SetParameters(RandomParameters(field.NumParameters(), 1.0, 17));
  for (const Eigen::VectorXd& s : TestPoints(d, 3, 3, 23)) {
    CheckStateDerivatives(field, s, 1e-6, 2e-8);
    CheckParameterDerivatives(field, s, 1e-6, 2e-8);
    // The state adjoint differences the same DV values as the D2V check.
    testing::CheckStateAdjoint(field, s, 1e-6, 2e-8);
  }
}

INSTANTIATE_TEST_SUITE_P(Dims, RffFieldDerivatives, ::testing::Values(1, 2, 3, 4));

// The fast V + DV path (FastSinCos, lane-wise contraction) against the
// LinearField formulas on std::cos / std::sin at the seed's size, m = 900.
// FastSinCos is within 2.3e-16 of libm, the sums differ in order only:
// 1e-13 relative to sum_i |W_i| |tau_i| bounds both.
TEST(RffField, FastPathMatchesLibmFeaturesAtSeedSize) {
  for (int d : {2, 3}) {
    RffField field(d, 900, 60.0, 1);
    const Eigen::VectorXd theta = RandomParameters(field.NumParameters(), 1.0, 3);
    field.SetParameters(theta);
    const Eigen::Map<const Eigen::MatrixXd> Wt(theta.data(), d, 900);
    auto ws = field.NewWorkspace();
    for (const Eigen::VectorXd& s : TestPoints(d, 5, 5, 8)) {
      Eigen::VectorXd v(d);
      Eigen::MatrixXd DV(d, d);
      field.Evaluate(s.data(), v.data(), DV.data(), nullptr, *ws);
      const Eigen::ArrayXd u = (field.Alpha() * s + field.Beta()).array();
      const double c = std::sqrt(2.0 / 900);
      const Eigen::VectorXd phi = c * u.cos().matrix();
      const Eigen::MatrixXd Dphi = (-c * u.sin()).matrix().asDiagonal() * field.Alpha();
      const double bound = Wt.cwiseAbs().maxCoeff() * 900 * c *
                           (1.0 + field.Alpha().cwiseAbs().maxCoeff());
      EXPECT_LE((v - Wt * phi).cwiseAbs().maxCoeff(), 1e-13 * bound);
      EXPECT_LE((DV - Wt * Dphi).cwiseAbs().maxCoeff(), 1e-13 * bound);
    }
  }
}

// The fused adjoint (AccumulateAdjoint for d <= 3) against the LinearField
// formulas on the stored features, at m = 900 = 112 x 8 + 4, so the last
// block is partial: both add onto non-zero starts, with and without DV_bar.
// Same sines and cosines, sums in a different order: 1e-13 relative to a
// bound on the terms' sizes. A feature's W_bar written to the wrong slot, a
// padding lane written past theta_bar or a dropped term gives O(1).
TEST(RffField, FusedAdjointMatchesFeatureFormulasAtSeedSize) {
  for (int d : {1, 2, 3}) {
    RffField field(d, 900, 60.0, 1);
    field.SetParameters(RandomParameters(field.NumParameters(), 1.0, 3));
    auto ws = field.NewWorkspace();
    const Eigen::VectorXd v_bar = RandomParameters(d, 1.0, 4);
    const Eigen::VectorXd DV_bar = RandomParameters(d * d, 1.0, 5);
    const Eigen::VectorXd theta_start = RandomParameters(field.NumParameters(), 1.0, 6);
    const Eigen::VectorXd s_start = RandomParameters(d, 1.0, 7);
    const double bound = 900 * std::sqrt(2.0 / 900) *
                         (1.0 + field.Alpha().cwiseAbs().maxCoeff()) *
                         (1.0 + field.Alpha().cwiseAbs().maxCoeff()) *
                         (1.0 + field.Parameters().cwiseAbs().maxCoeff());
    for (const Eigen::VectorXd& s : TestPoints(d, 4, 4, 8)) {
      for (const double* dv_bar : {DV_bar.data(), static_cast<const double*>(nullptr)}) {
        Eigen::VectorXd s_fused = s_start, s_reference = s_start;
        Eigen::VectorXd theta_fused = theta_start, theta_reference = theta_start;
        field.AccumulateAdjoint(s.data(), v_bar.data(), dv_bar, s_fused.data(),
                                theta_fused.data(), *ws);
        field.LinearField::AccumulateAdjoint(s.data(), v_bar.data(), dv_bar,
                                             s_reference.data(), theta_reference.data(), *ws);
        EXPECT_LE((s_fused - s_reference).cwiseAbs().maxCoeff(), 1e-13 * bound)
            << "d = " << d << (dv_bar ? "" : ", no DV_bar");
        EXPECT_LE((theta_fused - theta_reference).cwiseAbs().maxCoeff(), 1e-13 * bound)
            << "d = " << d << (dv_bar ? "" : ", no DV_bar");
      }
    }
  }
}

TEST(RffField, SameSeedSameFeaturesDifferentSeedDifferent) {
  const RffField a(2, 300, 60.0, 42), b(2, 300, 60.0, 42), c(2, 300, 60.0, 43);
  EXPECT_EQ(a.Alpha(), b.Alpha());
  EXPECT_EQ(a.Beta(), b.Beta());
  // Independent draws: no coordinate coincides.
  EXPECT_EQ((a.Alpha().array() == c.Alpha().array()).count(), 0);
  EXPECT_EQ((a.Beta().array() == c.Beta().array()).count(), 0);
  // The convention scales the same normals: alpha differs by sqrt(2) exactly
  // in distribution and, with the same seed, draw for draw (to rounding).
  const RffField seed_doc(2, 300, 60.0, 42, RffConvention::kSeedDocument);
  EXPECT_LE((a.Alpha() - std::sqrt(2.0) * seed_doc.Alpha()).cwiseAbs().maxCoeff(),
            1e-13 * a.Alpha().cwiseAbs().maxCoeff());
  EXPECT_EQ(a.Beta(), seed_doc.Beta());
}

// Sample moments of the draw. With N samples, the sample mean of N(0, s^2)
// has std s / sqrt(N) and the sample variance relative std sqrt(2 / N):
// N = 2e5 gives 0.0032 relative; tolerances are 5 sigma.
TEST(RffField, DrawHasStatedDistribution) {
  const double l = 3.0;
  const RffField field(2, 100000, l, 7);
  const Eigen::ArrayXd alpha = field.Alpha().reshaped().array();
  const double n = static_cast<double>(alpha.size());
  const double mean = alpha.mean();
  const double var = (alpha - mean).square().sum() / (n - 1);
  EXPECT_NEAR(mean, 0.0, 5.0 * std::sqrt(2.0 * l / n));
  EXPECT_NEAR(var / (2.0 * l), 1.0, 5.0 * std::sqrt(2.0 / n));
  const Eigen::ArrayXd beta = field.Beta().array();
  EXPECT_GT(beta.minCoeff(), 0.0);
  EXPECT_LT(beta.maxCoeff(), 2.0 * M_PI);
  // U(0, 2 pi): std pi / sqrt(3), mean within 5 sigma / sqrt(m).
  EXPECT_NEAR(beta.mean(), M_PI, 5.0 * (M_PI / std::sqrt(3.0)) / std::sqrt(1e5));
}

// tau(s)^T tau(s') = (1/m) sum_i 2 cos(u_i) cos(u'_i); each term has
// variance <= 1 (it is cos(alpha^T delta) + cos(u_i + u'_i), each of variance
// <= 1/2), so with m = 1e5 the mean has std <= 0.0032: tolerance 0.016 (5
// sigma). Checked for l |delta|^2 in {0.1, 0.5, 1, 2}, kernel 0.90..0.14;
// the other convention's kernel at l |delta|^2 = 1 (0.61 vs 0.37) is 15
// tolerances away, so a swapped convention fails.
TEST(RffField, FeaturesApproximateTheGaussianKernel) {
  const double l = 60.0;
  const int m = 100000;
  for (RffConvention convention : {RffConvention::kKernelExpMinusL, RffConvention::kSeedDocument}) {
    const RffField field(2, m, l, 2024, convention);
    auto ws = field.NewWorkspace();
    const double rate = convention == RffConvention::kKernelExpMinusL ? l : 0.5 * l;
    const Eigen::Vector2d s(0.1, -0.2);
    for (double l_delta2 : {0.1, 0.5, 1.0, 2.0}) {
      const Eigen::Vector2d direction = Eigen::Vector2d(0.6, 0.8);
      const Eigen::Vector2d t = s + direction * std::sqrt(l_delta2 / l);
      Eigen::VectorXd phi_s(m), phi_t(m);
      field.Features(s.data(), phi_s.data(), nullptr, nullptr, *ws);
      field.Features(t.data(), phi_t.data(), nullptr, nullptr, *ws);
      const double expected = std::exp(-rate * (s - t).squaredNorm());
      EXPECT_NEAR(phi_s.dot(phi_t), expected, 0.016)
          << ToString(convention) << ", l |delta|^2 = " << l_delta2;
    }
  }
}

// A model file restores the field from alpha, beta and theta: identical bits.
TEST(RffField, ExplicitFeaturesRestoreTheFieldExactly) {
  RffField drawn(3, 64, 10.0, 99, RffConvention::kSeedDocument);
  drawn.SetParameters(RandomParameters(drawn.NumParameters(), 1.0, 4));
  RffField restored(drawn.Alpha(), drawn.Beta(), drawn.L(), drawn.Seed(), drawn.Convention());
  restored.SetParameters(drawn.Parameters());
  EXPECT_EQ(restored.Dim(), 3);
  EXPECT_EQ(restored.NumFeatures(), 64);
  EXPECT_EQ(restored.Convention(), RffConvention::kSeedDocument);
  EXPECT_EQ(restored.Seed(), 99u);
  EXPECT_EQ(restored.L(), 10.0);
  auto ws1 = drawn.NewWorkspace();
  auto ws2 = restored.NewWorkspace();
  const Eigen::Vector3d s(0.3, -1.2, 4.0);
  Eigen::VectorXd v1(3), v2(3);
  Eigen::MatrixXd DV1(3, 3), DV2(3, 3);
  drawn.Evaluate(s.data(), v1.data(), DV1.data(), nullptr, *ws1);
  restored.Evaluate(s.data(), v2.data(), DV2.data(), nullptr, *ws2);
  EXPECT_EQ(v1, v2);
  EXPECT_EQ(DV1, DV2);
  // Clone keeps everything.
  auto clone = drawn.Clone();
  auto ws3 = clone->NewWorkspace();
  clone->Evaluate(s.data(), v2.data(), DV2.data(), nullptr, *ws3);
  EXPECT_EQ(v1, v2);
  EXPECT_EQ(clone->Name(), "rff");
}

TEST(RffField, ConventionNamesRoundTripAndBadInputThrows) {
  for (RffConvention c : {RffConvention::kKernelExpMinusL, RffConvention::kSeedDocument}) {
    EXPECT_EQ(FromString<RffConvention>(ToString(c)), c);
  }
  EXPECT_THROW(FromString<RffConvention>("N(0,l)"), InputError);
  EXPECT_THROW(RffField(2, 10, 0.0, 1), InputError);
  EXPECT_THROW(RffField(2, 10, -1.0, 1), InputError);
  EXPECT_THROW(RffField(0, 10, 1.0, 1), InputError);
  EXPECT_THROW(RffField(2, 0, 1.0, 1), InputError);
  EXPECT_THROW(RffField(Eigen::MatrixXd::Zero(5, 2), Eigen::VectorXd::Zero(4), 1.0, 1,
                        RffConvention::kKernelExpMinusL),
               InputError);
  RffField field(2, 10, 1.0, 1);
  EXPECT_THROW(field.SetParameters(Eigen::VectorXd::Zero(19)), std::invalid_argument);
}

}  // namespace
}  // namespace diffeoflow
