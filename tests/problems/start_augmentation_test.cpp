// The shifted copies of start_augmentation: what each copy is, how its
// velocities follow from its positions, and how the shifts are drawn.
#include "problems/data/start_augmentation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <vector>

#include "problems/fields/rff_field.hpp"

namespace diffeoflow {
namespace {

// Three curved demos to the origin, with starts spread in x only; velocities
// as a preprocessing step might give them (not the differences of x).
DemonstrationSet CurvedDemos() {
  DemonstrationSet set;
  set.shape = "curved";
  set.dt = 0.05;
  set.goal = Eigen::Vector2d::Zero();
  const int n = 41;
  for (const double x0 : {0.2, 0.35, 0.5}) {
    Demonstration demo;
    demo.t = Eigen::VectorXd::LinSpaced(n, 0.0, set.dt * (n - 1));
    demo.x.resize(2, n);
    demo.x_dot.resize(2, n);
    for (int j = 0; j < n; ++j) {
      const double s = 1.0 - static_cast<double>(j) / (n - 1);
      demo.x.col(j) << x0 * s, 0.4 * std::sin(std::numbers::pi / 2.0 * s) * s;
      demo.x_dot.col(j) << -x0 * 0.5, 0.3 * std::cos(3.0 * s);
    }
    demo.x_dot.col(n - 1).setZero();
    set.demos.push_back(demo);
  }
  return set;
}

TEST(StartAugmentationTest, NoCopiesLeavesTheDemos) {
  const DemonstrationSet demos = CurvedDemos();
  const DemonstrationSet same = AugmentStarts(demos, 0, 1.0, 1, 7);
  ASSERT_EQ(same.demos.size(), demos.demos.size());
  for (size_t k = 0; k < demos.demos.size(); ++k) EXPECT_EQ(same.demos[k].x, demos.demos[k].x);
}

TEST(StartAugmentationTest, EachCopyShedsAConstantShiftAlongItsArcAndEndsAtTheGoal) {
  const DemonstrationSet demos = CurvedDemos();
  const int copies = 3;
  const DemonstrationSet augmented = AugmentStarts(demos, copies, 1.0, 1, 7);
  const size_t n = demos.demos.size();
  ASSERT_EQ(augmented.demos.size(), n * (copies + 1));
  for (size_t k = 0; k < n; ++k) EXPECT_EQ(augmented.demos[k].x, demos.demos[k].x);
  for (size_t k = 0; k < n; ++k) {
    const Demonstration& demo = demos.demos[k];
    const Eigen::Index samples = demo.x.cols();
    // The fraction of the arc still ahead, from the demo's positions.
    Eigen::VectorXd ahead = Eigen::VectorXd::Zero(samples);
    for (Eigen::Index j = samples - 2; j >= 0; --j) {
      ahead[j] = ahead[j + 1] + (demo.x.col(j + 1) - demo.x.col(j)).norm();
    }
    const Eigen::VectorXd w = ahead / ahead[0];
    for (int copy = 0; copy < copies; ++copy) {
      const Demonstration& shifted = augmented.demos[n + k * copies + copy];
      ASSERT_EQ(shifted.t, demo.t);
      const Eigen::MatrixXd offset = shifted.x - demo.x;
      const Eigen::VectorXd delta = offset.col(0);
      EXPECT_GT(delta.norm(), 0.0);
      EXPECT_LE((offset - delta * w.transpose()).cwiseAbs().maxCoeff(), 1e-15);
      EXPECT_EQ(shifted.x.col(samples - 1), demo.x.col(samples - 1));
      // The starts differ in x only (in y by the rounding of their mean).
      EXPECT_NEAR(delta[1], 0.0, 1e-15);
    }
  }
}

TEST(StartAugmentationTest, ACopysVelocitiesAddTheTimeDerivativeOfItsShift) {
  // The added velocity is delta dw/dt by central differences (forward at the
  // first sample, zero at the last): the same differences of the position
  // offset, to rounding (1e-12 relative to the largest added velocity).
  const DemonstrationSet demos = CurvedDemos();
  const DemonstrationSet augmented = AugmentStarts(demos, 2, 1.5, 1, 3);
  const size_t n = demos.demos.size();
  for (size_t c = n; c < augmented.demos.size(); ++c) {
    const Demonstration& demo = demos.demos[(c - n) / 2];
    const Demonstration& shifted = augmented.demos[c];
    const Eigen::MatrixXd offset = shifted.x - demo.x;
    const Eigen::MatrixXd added = shifted.x_dot - demo.x_dot;
    const Eigen::Index last = demo.x.cols() - 1;
    const double scale = added.cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 0.0);
    EXPECT_LE((added.col(0) - (offset.col(1) - offset.col(0)) / (demo.t[1] - demo.t[0])).norm(), 1e-12 * scale);
    for (Eigen::Index j = 1; j < last; ++j) {
      const Eigen::VectorXd central = (offset.col(j + 1) - offset.col(j - 1)) / (demo.t[j + 1] - demo.t[j - 1]);
      EXPECT_LE((added.col(j) - central).norm(), 1e-12 * scale) << "sample " << j;
    }
    EXPECT_EQ(shifted.x_dot.col(last), Eigen::Vector2d::Zero());
  }
}

TEST(StartAugmentationTest, ShiftsAreSeededAndScaleWithTheStartsSpread) {
  const DemonstrationSet demos = CurvedDemos();
  const auto first_shift = [&](double scale, std::uint64_t seed) {
    const DemonstrationSet augmented = AugmentStarts(demos, 1, scale, 1, seed);
    return Eigen::VectorXd(augmented.demos[demos.demos.size()].x.col(0) - demos.demos[0].x.col(0));
  };
  EXPECT_EQ(first_shift(1.0, 5), first_shift(1.0, 5));
  EXPECT_NE(first_shift(1.0, 5), first_shift(1.0, 6));
  EXPECT_LE((first_shift(2.0, 5) - 2.0 * first_shift(1.0, 5)).norm(), 1e-15);
  EXPECT_EQ(first_shift(0.0, 5), Eigen::Vector2d::Zero());
  // Many copies: the shifts' spread in x is that of the starts (their
  // population standard deviation), to within 35%: 48 draws estimate it to
  // about 10%.
  const DemonstrationSet many = AugmentStarts(demos, kMaxStartAugmentationCopies, 1.0, 1, 11);
  double sum = 0.0, sum2 = 0.0;
  int count = 0;
  for (size_t c = demos.demos.size(); c < many.demos.size(); ++c) {
    const size_t k = (c - demos.demos.size()) / kMaxStartAugmentationCopies;
    const double shift = many.demos[c].x(0, 0) - demos.demos[k].x(0, 0);
    sum += shift;
    sum2 += shift * shift;
    ++count;
  }
  const double sigma = std::sqrt((0.15 * 0.15 + 0.0 + 0.15 * 0.15) / 3.0);
  EXPECT_NEAR(std::sqrt(sum2 / count - (sum / count) * (sum / count)), sigma, 0.35 * sigma);
}

TEST(StartAugmentationTest, ShiftsAreNotTheFieldsFeatureDraws) {
  // The RFF frequencies with the same seed come from the same generator and
  // Box-Muller: seeded alike, the first shift in units of the starts' spread
  // would be the first frequency in units of its own spread.
  const DemonstrationSet demos = CurvedDemos();
  for (const std::uint64_t seed : {1u, 5u, 17u}) {
    const DemonstrationSet augmented = AugmentStarts(demos, 1, 1.0, 1, seed);
    const double shift = augmented.demos[demos.demos.size()].x(0, 0) - demos.demos[0].x(0, 0);
    const double spread = std::sqrt(2.0 * 0.15 * 0.15 / 3.0);
    const double l = 1.0;
    const RffField field(2, 4, l, seed);
    EXPECT_GT(std::abs(shift / spread - field.Alpha()(0, 0) / std::sqrt(2.0 * l)), 1e-3) << seed;
  }
}

// A thinned copy is the full copy's samples 0, stride, 2 stride, ... and the
// last (41 samples: stride 8 keeps 0..40 in steps of 8, which includes the
// last; stride 6 keeps 0..36 and adds 40); the demos stay whole.
TEST(StartAugmentationTest, AStrideKeepsEveryNthSampleOfTheCopyAndItsLast) {
  const DemonstrationSet demos = CurvedDemos();
  const size_t n = demos.demos.size();
  const DemonstrationSet full = AugmentStarts(demos, 2, 1.0, 1, 5);
  for (const int stride : {6, 8, 40, 1000}) {
    const DemonstrationSet thinned = AugmentStarts(demos, 2, 1.0, stride, 5);
    ASSERT_EQ(thinned.demos.size(), full.demos.size());
    for (size_t k = 0; k < n; ++k) EXPECT_EQ(thinned.demos[k].x, demos.demos[k].x);
    for (size_t k = n; k < full.demos.size(); ++k) {
      const Demonstration& whole = full.demos[k];
      const Demonstration& copy = thinned.demos[k];
      const Eigen::Index last = whole.t.size() - 1;
      std::vector<Eigen::Index> expected;
      for (Eigen::Index j = 0; j <= last; j += stride) expected.push_back(j);
      if (expected.back() != last) expected.push_back(last);
      ASSERT_EQ(copy.t.size(), static_cast<Eigen::Index>(expected.size())) << "stride " << stride;
      for (size_t i = 0; i < expected.size(); ++i) {
        const Eigen::Index j = expected[i];
        EXPECT_EQ(copy.t[static_cast<Eigen::Index>(i)], whole.t[j]);
        EXPECT_EQ(copy.x.col(static_cast<Eigen::Index>(i)), whole.x.col(j));
        EXPECT_EQ(copy.x_dot.col(static_cast<Eigen::Index>(i)), whole.x_dot.col(j));
      }
      EXPECT_EQ(copy.x_dot.col(copy.x_dot.cols() - 1), Eigen::Vector2d::Zero());
    }
  }
}

TEST(StartAugmentationTest, BadArgumentsAreRefused) {
  const DemonstrationSet demos = CurvedDemos();
  EXPECT_THROW(AugmentStarts(demos, -1, 1.0, 1, 1), std::invalid_argument);
  EXPECT_THROW(AugmentStarts(demos, kMaxStartAugmentationCopies + 1, 1.0, 1, 1), std::invalid_argument);
  EXPECT_THROW(AugmentStarts(demos, 1, -0.1, 1, 1), std::invalid_argument);
  EXPECT_THROW(AugmentStarts(demos, 1, std::nan(""), 1, 1), std::invalid_argument);
  EXPECT_THROW(AugmentStarts(demos, 1, 1.0, 0, 1), std::invalid_argument);
  EXPECT_THROW(AugmentStarts(demos, 1, 1.0, kMaxStartAugmentationStride + 1, 1), std::invalid_argument);
  DemonstrationSet one = demos;
  one.demos.resize(1);
  EXPECT_THROW(AugmentStarts(one, 1, 1.0, 1, 1), std::invalid_argument);
}

}  // namespace
}  // namespace diffeoflow
