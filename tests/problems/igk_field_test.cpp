#include "problems/fields/igk_field.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "integrators/base/errors.hpp"
#include "tests/problems/field_checks.hpp"

namespace diffeoflow {
namespace {

using testing::CheckParameterDerivatives;
using testing::CheckStateDerivatives;
using testing::RandomParameters;
using testing::TestPoints;

struct IgkCase {
  int d;
  int n;
  double l;
};

class IgkFieldDerivatives : public ::testing::TestWithParam<IgkCase> {};

// The check is relative to the field's own size (field_checks.hpp), so far
// points, where k ~ exp(-l |s - c|^2) is tiny, are tested as strictly as
// near ones. With l = 2 a point at |s| = 5 still sees k ~ e^-40 ~ 4e-18:
// representable, and checked relatively. With l = 60 far points underflow
// to exactly 0, and the check then only confirms zeros without NaNs.
// h = 1e-6: truncation h^2 (2 l |e|)^3 / 6 relative to (2 l |e|) ~ 1e-12 l^2
// |e|^2 <= 5e-8 for l = 60 near the box (|e| <= 1.5) and ~1e-9 for l = 2 at
// |e| ~ 5.5; rounding eps / h ~ 2e-10. tol 2e-7.
TEST_P(IgkFieldDerivatives, MatchCentralDifferencesNearAndFar) {
  const IgkCase c = GetParam();
  IgkField field(Eigen::VectorXd::Constant(c.d, -0.5), Eigen::VectorXd::Constant(c.d, 0.5), c.n,
                 c.l, 0.1);
  field.SetParameters(RandomParameters(field.NumParameters(), 1.0, 31));
  for (const Eigen::VectorXd& s : TestPoints(c.d, 3, 3, 37)) {
    CheckStateDerivatives(field, s, 1e-6, 2e-7);
    CheckParameterDerivatives(field, s, 1e-6, 2e-7);
    // The state adjoint differences the same DV values as the D2V check.
    testing::CheckStateAdjoint(field, s, 1e-6, 2e-7);
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, IgkFieldDerivatives,
                         ::testing::Values(IgkCase{2, 6, 60.0}, IgkCase{2, 5, 2.0},
                                           IgkCase{3, 4, 60.0}, IgkCase{3, 3, 2.0},
                                           IgkCase{1, 7, 10.0}));

// The seed's grid: 30 x 30 on [-0.5, 0.5]^2, no margin.
TEST(IgkField, SeedGridIsThirtyByThirtyOnTheUnitBox) {
  const IgkField field(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 30, 60.0);
  EXPECT_EQ(field.NumFeatures(), 900);
  EXPECT_EQ(field.Dim(), 2);
  EXPECT_EQ(field.Centres().col(0).minCoeff(), -0.5);
  EXPECT_EQ(field.Centres().col(0).maxCoeff(), 0.5);
  EXPECT_EQ(field.Centres().col(1).minCoeff(), -0.5);
  EXPECT_EQ(field.Centres().col(1).maxCoeff(), 0.5);
  EXPECT_EQ(field.Name(), "igk");
  EXPECT_EQ(field.L(), 60.0);
}

// Margin: the grid spans [lower - mu w, upper + mu w] per coordinate, with
// n_b equally spaced values, coordinate 0 fastest; every point of the box is
// within half a grid step of a centre in each coordinate.
TEST(IgkField, GridCoversTheBoxWithMargin) {
  IgkGrid grid;
  grid.lower = Eigen::Vector3d(-1.0, 0.0, 2.0);
  grid.upper = Eigen::Vector3d(1.0, 0.5, 6.0);
  grid.counts = {4, 3, 5};
  grid.margin = 0.25;
  const IgkField field(grid, 5.0);
  const Eigen::MatrixXd& c = field.Centres();
  ASSERT_EQ(c.rows(), 60);
  ASSERT_EQ(c.cols(), 3);
  long stride = 1;
  for (int b = 0; b < 3; ++b) {
    const double w = grid.upper[b] - grid.lower[b];
    const double lo = grid.lower[b] - 0.25 * w, hi = grid.upper[b] + 0.25 * w;
    EXPECT_NEAR(c.col(b).minCoeff(), lo, 1e-15 * (1 + std::abs(lo)));
    EXPECT_NEAR(c.col(b).maxCoeff(), hi, 1e-15 * (1 + std::abs(hi)));
    EXPECT_LT(c.col(b).minCoeff(), grid.lower[b]);
    EXPECT_GT(c.col(b).maxCoeff(), grid.upper[b]);
    std::set<double> values(c.col(b).data(), c.col(b).data() + c.rows());
    EXPECT_EQ(static_cast<int>(values.size()), grid.counts[b]);
    const double step = (hi - lo) / (grid.counts[b] - 1);
    for (int i = 0; i < c.rows(); ++i) {
      const long j = (i / stride) % grid.counts[b];
      EXPECT_NEAR(c(i, b), lo + j * step, 1e-14 * (1 + std::abs(hi)));
    }
    stride *= grid.counts[b];
  }
  EXPECT_EQ(field.GridSpec().counts, grid.counts);
  EXPECT_EQ(field.GridSpec().margin, 0.25);
}

TEST(IgkField, ExplicitCentresRestoreTheFieldExactly) {
  IgkField grid_field(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 7, 60.0, 0.1);
  grid_field.SetParameters(RandomParameters(grid_field.NumParameters(), 1.0, 5));
  IgkField restored(grid_field.Centres(), grid_field.L());
  restored.SetParameters(grid_field.Parameters());
  EXPECT_TRUE(restored.GridSpec().counts.empty());
  auto ws1 = grid_field.NewWorkspace();
  auto ws2 = restored.NewWorkspace();
  const Eigen::Vector2d s(0.13, -0.27);
  Eigen::VectorXd v1(2), v2(2);
  Eigen::MatrixXd DV1(2, 2), DV2(2, 2);
  grid_field.Evaluate(s.data(), v1.data(), DV1.data(), nullptr, *ws1);
  restored.Evaluate(s.data(), v2.data(), DV2.data(), nullptr, *ws2);
  EXPECT_EQ(v1, v2);
  EXPECT_EQ(DV1, DV2);
  EXPECT_GT(v1.norm(), 0.0);
}

// At a centre the kernel is exactly 1 and its gradient 0; one grid step away
// along a coordinate it is exp(-l step^2).
TEST(IgkField, FeaturesAreGaussiansAtTheCentres) {
  const IgkField field(Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(0.5, 0.5), 5, 8.0);
  auto ws = field.NewWorkspace();
  Eigen::VectorXd phi(25);
  Eigen::MatrixXd Dphi(25, 2);
  const Eigen::Vector2d s = field.Centres().row(7).transpose();
  field.Features(s.data(), phi.data(), Dphi.data(), nullptr, *ws);
  EXPECT_EQ(phi[7], 1.0);
  EXPECT_EQ(Dphi.row(7).norm(), 0.0);
  EXPECT_NEAR(phi[8], std::exp(-8.0 * 0.25 * 0.25), 1e-15);
  EXPECT_NEAR(phi[12], std::exp(-8.0 * 0.25 * 0.25), 1e-15);
  EXPECT_NEAR(phi[13], std::exp(-8.0 * 2 * 0.25 * 0.25), 1e-15);
}

TEST(IgkField, BadInputThrows) {
  const Eigen::Vector2d lo(-0.5, -0.5), hi(0.5, 0.5);
  EXPECT_THROW(IgkField(lo, hi, 3, 0.0), InputError);
  EXPECT_THROW(IgkField(lo, hi, 0, 1.0), InputError);
  EXPECT_THROW(IgkField(hi, lo, 3, 1.0), InputError);
  EXPECT_THROW(IgkField(lo, hi, 3, 1.0, -0.1), InputError);
  EXPECT_THROW(IgkField(lo, Eigen::Vector3d(1, 1, 1), 3, 1.0), InputError);
  EXPECT_THROW(IgkField(Eigen::MatrixXd(0, 2), 1.0), InputError);
}

}  // namespace
}  // namespace diffeoflow
