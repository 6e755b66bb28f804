// LinearField on its own: its closed-form V, DV, D2V, parameter Jacobians
// and adjoints, for a toy feature map (sinusoids with fixed frequencies,
// written here) rather than RFF's or IGK's, so that a fault in the shared
// formulas cannot hide behind a field's own fast path.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <stdexcept>

#include "problems/fields/linear_field.hpp"
#include "tests/problems/field_checks.hpp"

namespace diffeoflow {
namespace {

using testing::CheckParameterDerivatives;
using testing::CheckStateAdjoint;
using testing::CheckStateDerivatives;
using testing::RandomParameters;
using testing::TestPoints;

// phi_i(s) = sin(a_i . s + b_i) with a_i, b_i drawn once.
class SinusoidField : public LinearField {
 public:
  SinusoidField(int dim, int num_features) : LinearField(dim, num_features), a_(num_features, dim), b_(num_features) {
    a_ = RandomParameters(num_features * dim, 2.0, 3).reshaped(num_features, dim);
    b_ = RandomParameters(num_features, 1.0, 4);
  }
  std::string Name() const override { return "sinusoid"; }
  std::unique_ptr<VectorField> Clone() const override { return std::make_unique<SinusoidField>(*this); }

  void Features(const double* s, double* phi, double* Dphi, double* D2phi,
                VectorField::Workspace&) const override {
    const Eigen::Map<const Eigen::VectorXd> state(s, d_);
    for (int i = 0; i < m_; ++i) {
      const double angle = a_.row(i).dot(state) + b_[i];
      if (phi) phi[i] = std::sin(angle);
      for (int b = 0; b < d_; ++b) {
        if (Dphi) Dphi[i + m_ * b] = std::cos(angle) * a_(i, b);
        for (int c = 0; c < d_ && D2phi; ++c) D2phi[i + m_ * (b + d_ * c)] = -std::sin(angle) * a_(i, b) * a_(i, c);
      }
    }
  }

  Eigen::VectorXd Phi(const Eigen::VectorXd& s) const { return ((a_ * s) + b_).array().sin().matrix(); }

 private:
  Eigen::MatrixXd a_;
  Eigen::VectorXd b_;
};

class LinearFieldTest : public ::testing::TestWithParam<int> {};

// |a| ~ 2 per coordinate: h = 1e-6 leaves truncation ~ h^2 |a|^2 ~ 1e-11 and
// rounding ~ eps / h ~ 2e-10 relative; tol 1e-8 leaves a factor 50, and a
// wrong index, sign or factor in any formula is O(1).
TEST_P(LinearFieldTest, DerivativesMatchCentralDifferences) {
  const int d = GetParam();
  SinusoidField field(d, 7);
  field.SetParameters(RandomParameters(field.NumParameters(), 1.0, 9));
  for (const Eigen::VectorXd& s : TestPoints(d, 3, 2, 11)) {
    CheckStateDerivatives(field, s, 1e-6, 1e-8);
    CheckParameterDerivatives(field, s, 1e-6, 1e-8);
    CheckStateAdjoint(field, s, 1e-6, 1e-8);
  }
}

INSTANTIATE_TEST_SUITE_P(Dims, LinearFieldTest, ::testing::Values(1, 2, 3));

// V = W^T phi with theta[d i + c] = W(i, c): the layout the ridge and the
// model file rely on, checked by writing W out by hand.
TEST(LinearFieldLayoutTest, ValueIsWTransposePhiInTheDocumentedLayout) {
  const int d = 2, m = 5;
  SinusoidField field(d, m);
  const Eigen::VectorXd theta = RandomParameters(d * m, 1.0, 21);
  field.SetParameters(theta);
  Eigen::MatrixXd W(m, d);
  for (int i = 0; i < m; ++i) {
    for (int c = 0; c < d; ++c) W(i, c) = theta[d * i + c];
  }
  const Eigen::Vector2d s(0.3, -0.2);
  auto workspace = field.NewWorkspace();
  Eigen::Vector2d v;
  field.Evaluate(s.data(), v.data(), nullptr, nullptr, *workspace);
  EXPECT_LT((v - W.transpose() * field.Phi(s)).norm(), 1e-14);
  EXPECT_EQ(field.WeightsTransposed(), W.transpose());
}

TEST(LinearFieldLayoutTest, BadSizesAreRefused) {
  EXPECT_THROW(SinusoidField(0, 3), std::invalid_argument);
  EXPECT_THROW(SinusoidField(2, 0), std::invalid_argument);
  SinusoidField field(2, 3);
  EXPECT_THROW(field.SetParameters(Eigen::VectorXd::Zero(5)), std::invalid_argument);
}

}  // namespace
}  // namespace diffeoflow
