// Tests of the evaluation metrics (experiments/analysis/metrics.hpp). Expected values
// are derived by hand in the comments or by an independent brute force.
#include "experiments/analysis/metrics.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

namespace diffeoflow {
namespace {

// Sums of a few hundred O(1) terms: rounding ~ n eps ~ 1e-13.
constexpr double kTol = 1e-12;

// A planar curve with turns, so that a perturbed copy produces convex,
// concave and crossing quadrilaterals.
Eigen::MatrixXd Curve(int n) {
  Eigen::MatrixXd x(2, n);
  for (int j = 0; j < n; ++j) {
    const double t = static_cast<double>(j) / (n - 1);
    x(0, j) = std::cos(3.0 * t) * (1.0 - t);
    x(1, j) = std::sin(5.0 * t) * (1.0 - t);
  }
  return x;
}

Eigen::MatrixXd RandomTrajectory(int d, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd x(d, n);
  for (int j = 0; j < n; ++j) {
    for (int r = 0; r < d; ++r) x(r, j) = normal(rng);
  }
  return x;
}

// Points on the x axis (1-D values embedded in the plane).
Eigen::MatrixXd OnAxis(std::initializer_list<double> values) {
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(2, static_cast<Eigen::Index>(values.size()));
  Eigen::Index j = 0;
  for (double v : values) x(0, j++) = v;
  return x;
}

// Independent DTW: enumerate every monotone warping path from (0,0) to
// (n-1,m-1) and keep the cheapest. Exponential; for tiny n, m only.
double BruteForceDtw(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  const Eigen::Index n = a.cols();
  const Eigen::Index m = b.cols();
  double best = std::numeric_limits<double>::infinity();
  std::function<void(Eigen::Index, Eigen::Index, double)> walk =
      [&](Eigen::Index i, Eigen::Index j, double sum) {
        sum += (a.col(i) - b.col(j)).norm();
        if (i == n - 1 && j == m - 1) {
          best = std::min(best, sum);
          return;
        }
        if (i + 1 < n) walk(i + 1, j, sum);
        if (j + 1 < m) walk(i, j + 1, sum);
        if (i + 1 < n && j + 1 < m) walk(i + 1, j + 1, sum);
      };
  walk(0, 0, 0.0);
  return best;
}

template <typename F>
std::string ThrownMessage(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& error) {
    return error.what();
  }
  return "<nothing thrown>";
}

TEST(MetricsTest, IdenticalTrajectoriesGiveZeroEverywhere) {
  const Eigen::MatrixXd x = Curve(250);
  const Eigen::VectorXd goal = x.col(x.cols() - 1);
  EXPECT_EQ(TimeAlignedRmse(x, x), 0.0);
  const DtwResult dtw = DynamicTimeWarping(x, x);
  EXPECT_EQ(dtw.distance, 0.0);
  EXPECT_EQ(dtw.distance_per_length, 0.0);
  // Distinct points: only the diagonal has zero cost.
  EXPECT_EQ(dtw.path_length, 250);
  EXPECT_EQ(SweptErrorArea(x, x), 0.0);
  EXPECT_EQ(FinalDistance(x, goal), 0.0);
  EXPECT_EQ(VelocityRmse(x, x), 0.0);
  const DemoMetrics m = ComputeDemoMetrics(x, x, goal);
  EXPECT_EQ(m.rmse, 0.0);
  EXPECT_EQ(m.dtw, 0.0);
  EXPECT_EQ(m.dtw_per_length, 0.0);
  EXPECT_EQ(m.swept_error_area, 0.0);
  EXPECT_EQ(m.final_distance, 0.0);
}

TEST(MetricsTest, ConstantOffsetGivesRmseEqualToOffsetNorm) {
  const Eigen::MatrixXd x = Curve(101);
  const Eigen::Vector2d delta(0.3, -0.4);  // |delta| = 0.5
  const Eigen::MatrixXd x_hat = x.colwise() + delta;
  EXPECT_NEAR(TimeAlignedRmse(x, x_hat), 0.5, kTol);
  EXPECT_NEAR(FinalDistance(x_hat, x.col(x.cols() - 1)), 0.5, kTol);
  // Same in d = 3: the norm is over all coordinates, the mean over samples.
  const Eigen::MatrixXd y = RandomTrajectory(3, 40, 7);
  const Eigen::Vector3d delta3(1.0, 2.0, 2.0);  // |delta3| = 3
  EXPECT_NEAR(TimeAlignedRmse(y, y.colwise() + delta3), 3.0, kTol);
}

TEST(MetricsTest, PerpendicularOffsetOfStraightLineSweepsRectangle) {
  // x_j = (j L/(n-1), 0); x_hat_j = x_j + (0, h): n-1 rectangles of
  // width L/(n-1) and height h, total L h, whichever side the offset is on.
  const int n = 250;
  const double length = 1.7;
  const double height = 0.2;
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(2, n);
  for (int j = 0; j < n; ++j) x(0, j) = length * j / (n - 1);
  EXPECT_NEAR(SweptErrorArea(x, x.colwise() + Eigen::Vector2d(0.0, height)), length * height,
              kTol);
  EXPECT_NEAR(SweptErrorArea(x, x.colwise() + Eigen::Vector2d(0.0, -height)), length * height,
              kTol);
  // Rotating and translating both curves rotates the rectangles.
  const double angle = 0.7;
  Eigen::Matrix2d rotation;
  rotation << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  const Eigen::Vector2d shift(-3.0, 5.0);
  const Eigen::MatrixXd rx = (rotation * x).colwise() + shift;
  const Eigen::MatrixXd rx_hat =
      (rotation * (x.colwise() + Eigen::Vector2d(0.0, height))).colwise() + shift;
  EXPECT_NEAR(SweptErrorArea(rx, rx_hat), length * height, 1e-11);
}

TEST(MetricsTest, QuadrilateralAreaOfConvexConcaveAndCrossingCases) {
  // Unit square: 1.
  EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {1, 0}, {1, 1}, {0, 1}), 1.0, kTol);
  // Concave dart (reflex at (2,1)): triangles (0,0),(4,0),(2,1) = 2 and
  // (0,0),(2,1),(2,3) = 2, total 4. (The fixed diagonal split would give 8.)
  EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {4, 0}, {2, 1}, {2, 3}), 4.0, kTol);
  // Trajectory segments cross at (1,1): lobes (0,0),(1,1),(0,2) and
  // (2,2),(2,0),(1,1), each of area 1. (|shoelace| = 0, diagonal split = 4.)
  EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {2, 2}, {2, 0}, {0, 2}), 2.0, kTol);
  // Connectors cross (reproduction runs backwards) at (0.5, 0.5): lobes of
  // area 1/4 each.
  EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {1, 0}, {0, 1}, {1, 1}), 0.5, kTol);
  // Degenerate: all collinear.
  EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {1, 0}, {3, 0}, {2, 0}), 0.0, kTol);
}

TEST(MetricsTest, QuadrilateralAreaIsContinuousThroughTheCrossingTransition) {
  // Reference segment (0,0)-(2,0); reproduction (0,1)-(2,y).
  // y >= 0: trapezoid, area 1 + y.
  // y < 0: the segments cross at X = (2/(1-y), 0); lobes X_x/2 and
  // (2 - X_x)|y|/2.
  for (double y : {1.0, 0.5, 1e-9, 0.0, -1e-9, -0.3, -1.0, -4.0}) {
    double expected;
    if (y >= 0.0) {
      expected = 1.0 + y;
    } else {
      const double cross_x = 2.0 / (1.0 - y);
      expected = 0.5 * cross_x + 0.5 * (2.0 - cross_x) * std::abs(y);
    }
    EXPECT_NEAR(EnclosedQuadrilateralArea({0, 0}, {2, 0}, {2, y}, {0, 1}), expected, kTol)
        << "y = " << y;
  }
}

TEST(MetricsTest, DtwOfHandComputedSmallCases) {
  // [0,1,2] vs [0,0,1,2]: the repeated 0 is absorbed at zero cost;
  // path (0,0),(0,1),(1,2),(2,3).
  DtwResult r = DynamicTimeWarping(OnAxis({0, 1, 2}), OnAxis({0, 0, 1, 2}));
  EXPECT_EQ(r.distance, 0.0);
  EXPECT_EQ(r.path_length, 4);
  EXPECT_EQ(r.distance_per_length, 0.0);

  // [0,1,2] vs [0,2]: c = [[0,2],[1,1],[2,0]]; D = [[0,2],[1,1],[3,1]];
  // distance 1, path (0,0),(1,0),(2,1) (diagonal preferred on the tie),
  // per length 1/3 (divided by the reference length 3).
  r = DynamicTimeWarping(OnAxis({0, 1, 2}), OnAxis({0, 2}));
  EXPECT_NEAR(r.distance, 1.0, kTol);
  EXPECT_EQ(r.path_length, 3);
  EXPECT_NEAR(r.distance_per_length, 1.0 / 3.0, kTol);
  // Swapped: same distance, divided by the new reference length 2.
  r = DynamicTimeWarping(OnAxis({0, 2}), OnAxis({0, 1, 2}));
  EXPECT_NEAR(r.distance, 1.0, kTol);
  EXPECT_NEAR(r.distance_per_length, 0.5, kTol);

  // Euclidean point cost, not squared, not L1: (3,4) is 5 away from (0,0).
  Eigen::MatrixXd a(2, 2), b(2, 2);
  a << 0, 3, 0, 4;
  b << 0, 0, 0, 0;
  r = DynamicTimeWarping(a, b);
  EXPECT_NEAR(r.distance, 5.0, kTol);
  EXPECT_EQ(r.path_length, 2);

  // One point against two: both must be matched, 1 + 1.
  r = DynamicTimeWarping(OnAxis({0, 2}), OnAxis({1}));
  EXPECT_NEAR(r.distance, 2.0, kTol);
  EXPECT_EQ(r.path_length, 2);
}

TEST(MetricsTest, DtwMatchesBruteForceOnRandomSmallCases) {
  for (unsigned seed = 0; seed < 20; ++seed) {
    const int n = 1 + static_cast<int>(seed % 5);
    const int m = 1 + static_cast<int>((seed * 7 + 3) % 6);
    const int d = 1 + static_cast<int>(seed % 3);
    const Eigen::MatrixXd a = RandomTrajectory(d, n, 100 + seed);
    const Eigen::MatrixXd b = RandomTrajectory(d, m, 200 + seed);
    const DtwResult r = DynamicTimeWarping(a, b);
    EXPECT_NEAR(r.distance, BruteForceDtw(a, b), kTol) << "seed " << seed;
    EXPECT_GE(r.path_length, std::max(n, m));
    EXPECT_LE(r.path_length, n + m - 1);
  }
}

TEST(MetricsTest, TimeShiftCostsDtwOnlyAtTheEnd) {
  // Reference at constant speed, x_j = (j h, 0); reproduction delayed by k
  // samples, holding the start: x_hat_j = x_{max(j-k, 0)}. Every reference
  // point up to n-1-k has an exact match; the last k are at distances
  // h, 2h, ..., k h from the nearest reproduction point (x_{n-1-k}), so
  // DTW = h k (k+1) / 2, while the time-aligned error is k h at every
  // sample from k on.
  const int n = 250;
  const int k = 10;
  const double h = 0.01;
  Eigen::MatrixXd x = Eigen::MatrixXd::Zero(2, n);
  Eigen::MatrixXd x_hat = Eigen::MatrixXd::Zero(2, n);
  for (int j = 0; j < n; ++j) {
    x(0, j) = j * h;
    x_hat(0, j) = std::max(j - k, 0) * h;
  }
  const DtwResult r = DynamicTimeWarping(x, x_hat);
  EXPECT_NEAR(r.distance, h * k * (k + 1) / 2.0, kTol);
  // Samples j >= k are off by exactly k h, samples j < k by j h.
  double sum_squares = 0.0;
  for (int j = 0; j < n; ++j) sum_squares += std::pow(std::min(j, k) * h, 2);
  const double rmse = TimeAlignedRmse(x, x_hat);
  EXPECT_NEAR(rmse, std::sqrt(sum_squares / n), kTol);
  EXPECT_LT(r.distance, 0.1 * rmse * n);
  // Always DTW <= sum_j |e_j| <= n RMSE (diagonal path, Cauchy-Schwarz).
  const Eigen::MatrixXd c = Curve(120);
  const Eigen::MatrixXd c_hat = c + 0.05 * RandomTrajectory(2, 120, 3);
  EXPECT_LE(DynamicTimeWarping(c, c_hat).distance, TimeAlignedRmse(c, c_hat) * 120);
}

TEST(MetricsTest, MetricsAreSymmetricAndRigidMotionInvariant) {
  const Eigen::MatrixXd a = Curve(80);
  // A noisy copy: its quadrilaterals include crossing ones.
  const Eigen::MatrixXd b = a + 0.05 * RandomTrajectory(2, 80, 11);
  const Eigen::MatrixXd c = RandomTrajectory(2, 60, 12);
  EXPECT_NEAR(TimeAlignedRmse(a, b), TimeAlignedRmse(b, a), kTol);
  EXPECT_NEAR(SweptErrorArea(a, b), SweptErrorArea(b, a), kTol);
  EXPECT_NEAR(DynamicTimeWarping(a, c).distance, DynamicTimeWarping(c, a).distance, kTol);
  EXPECT_NEAR(VelocityRmse(a, b), VelocityRmse(b, a), kTol);
  // Reversing time in both curves reverses every quadrilateral.
  EXPECT_NEAR(SweptErrorArea(a.rowwise().reverse(), b.rowwise().reverse()),
              SweptErrorArea(a, b), kTol);
  Eigen::Matrix2d rotation;
  rotation << std::cos(1.3), -std::sin(1.3), std::sin(1.3), std::cos(1.3);
  const Eigen::Vector2d shift(0.4, -0.9);
  const Eigen::MatrixXd ra = (rotation * a).colwise() + shift;
  const Eigen::MatrixXd rb = (rotation * b).colwise() + shift;
  EXPECT_NEAR(SweptErrorArea(ra, rb), SweptErrorArea(a, b), 1e-11);
  EXPECT_NEAR(TimeAlignedRmse(ra, rb), TimeAlignedRmse(a, b), 1e-12);
  EXPECT_NEAR(DynamicTimeWarping(ra, rb).distance, DynamicTimeWarping(a, b).distance, 1e-11);
  // A mirror image flips orientation; the area must not change sign.
  Eigen::Matrix2d mirror;
  mirror << 1, 0, 0, -1;
  EXPECT_NEAR(SweptErrorArea(mirror * a, mirror * b), SweptErrorArea(a, b), kTol);
}

TEST(MetricsTest, VelocityRmseAveragesOverPointsNotCoordinates) {
  Eigen::MatrixXd x_dot = Eigen::MatrixXd::Zero(2, 2);
  Eigen::MatrixXd f(2, 2);
  f << 3, 0, 4, 0;  // errors of norm 5 and 0
  EXPECT_NEAR(VelocityRmse(x_dot, f), std::sqrt(25.0 / 2.0), kTol);
}

TEST(MetricsTest, ShapeMismatchAndEmptyInputThrow) {
  const Eigen::MatrixXd a = Curve(10);
  const Eigen::MatrixXd shorter = Curve(9);
  const Eigen::MatrixXd three_d = RandomTrajectory(3, 10, 1);
  EXPECT_THROW(TimeAlignedRmse(a, shorter), std::invalid_argument);
  EXPECT_THROW(TimeAlignedRmse(a, three_d), std::invalid_argument);
  EXPECT_THROW(SweptErrorArea(a, shorter), std::invalid_argument);
  EXPECT_THROW(VelocityRmse(a, shorter), std::invalid_argument);
  EXPECT_THROW(DynamicTimeWarping(a, three_d), std::invalid_argument);
  EXPECT_NO_THROW(DynamicTimeWarping(a, shorter));  // lengths may differ
  EXPECT_THROW(FinalDistance(a, Eigen::Vector3d::Zero()), std::invalid_argument);
  EXPECT_THROW(ComputeDemoMetrics(a, shorter, Eigen::Vector2d::Zero()), std::invalid_argument);
  EXPECT_THROW(TimeAlignedRmse(Eigen::MatrixXd(2, 0), Eigen::MatrixXd(2, 0)),
               std::invalid_argument);
  EXPECT_THROW(DynamicTimeWarping(Eigen::MatrixXd(2, 0), a), std::invalid_argument);
  EXPECT_THROW(MeanMetrics({}), std::invalid_argument);
  const std::string message = ThrownMessage([&] { TimeAlignedRmse(a, shorter); });
  EXPECT_NE(message.find("2 x 10"), std::string::npos) << message;
  EXPECT_NE(message.find("2 x 9"), std::string::npos) << message;
}

TEST(MetricsTest, SweptErrorAreaRejectsNonPlanarInput) {
  const Eigen::MatrixXd x = RandomTrajectory(3, 10, 2);
  const std::string message = ThrownMessage([&] { SweptErrorArea(x, x); });
  EXPECT_NE(message.find("d = 2"), std::string::npos) << message;
  EXPECT_NE(message.find("d = 3"), std::string::npos) << message;
  // The combined metrics mark SEA as undefined instead of failing.
  const DemoMetrics m = ComputeDemoMetrics(x, x, x.col(9));
  EXPECT_TRUE(std::isnan(m.swept_error_area));
  EXPECT_EQ(m.rmse, 0.0);
}

TEST(MetricsTest, NonFiniteInputThrowsNamingArgumentAndColumn) {
  const Eigen::MatrixXd x = Curve(10);
  Eigen::MatrixXd bad = x;
  bad(1, 3) = std::numeric_limits<double>::quiet_NaN();
  const Eigen::VectorXd goal = x.col(9);
  const auto expect_clear = [](const std::string& message, const std::string& name) {
    EXPECT_NE(message.find(name), std::string::npos) << message;
    EXPECT_NE(message.find("non-finite"), std::string::npos) << message;
    EXPECT_NE(message.find("column 3"), std::string::npos) << message;
  };
  expect_clear(ThrownMessage([&] { TimeAlignedRmse(x, bad); }), "reproduction");
  expect_clear(ThrownMessage([&] { TimeAlignedRmse(bad, x); }), "reference");
  expect_clear(ThrownMessage([&] { DynamicTimeWarping(x, bad); }), "reproduction");
  expect_clear(ThrownMessage([&] { SweptErrorArea(x, bad); }), "reproduction");
  expect_clear(ThrownMessage([&] { FinalDistance(bad, goal); }), "reproduction");
  expect_clear(ThrownMessage([&] { VelocityRmse(x, bad); }), "f_values");
  expect_clear(ThrownMessage([&] { ComputeDemoMetrics(x, bad, goal); }), "reproduction");
  bad(1, 3) = std::numeric_limits<double>::infinity();
  expect_clear(ThrownMessage([&] { TimeAlignedRmse(x, bad); }), "reproduction");
  Eigen::VectorXd bad_goal = goal;
  bad_goal[0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(FinalDistance(x, bad_goal), std::invalid_argument);
}

TEST(MetricsTest, ComputeDemoMetricsCombinesTheParts) {
  const Eigen::MatrixXd x = Curve(60);
  const Eigen::MatrixXd x_hat = x + 0.03 * RandomTrajectory(2, 60, 5);
  const Eigen::Vector2d goal(0.1, -0.2);
  const DemoMetrics m = ComputeDemoMetrics(x, x_hat, goal);
  const DtwResult dtw = DynamicTimeWarping(x, x_hat);
  EXPECT_EQ(m.rmse, TimeAlignedRmse(x, x_hat));
  EXPECT_EQ(m.dtw, dtw.distance);
  EXPECT_EQ(m.dtw_per_length, dtw.distance / 60.0);
  EXPECT_EQ(m.swept_error_area, SweptErrorArea(x, x_hat));
  EXPECT_EQ(m.final_distance, (x_hat.col(59) - goal).norm());
  EXPECT_GT(m.swept_error_area, 0.0);
}

TEST(MetricsTest, MeanMetricsAndJson) {
  DemoMetrics a{1.0, 2.0, 0.5, 3.0, 0.1};
  DemoMetrics b{3.0, 4.0, 1.5, 5.0, 0.3};
  const DemoMetrics mean = MeanMetrics({a, b});
  EXPECT_DOUBLE_EQ(mean.rmse, 2.0);
  EXPECT_DOUBLE_EQ(mean.dtw, 3.0);
  EXPECT_DOUBLE_EQ(mean.dtw_per_length, 1.0);
  EXPECT_DOUBLE_EQ(mean.swept_error_area, 4.0);
  EXPECT_DOUBLE_EQ(mean.final_distance, 0.2);

  const nlohmann::json json = mean;
  EXPECT_EQ(json.size(), 5u);
  EXPECT_DOUBLE_EQ(json.at("rmse").get<double>(), 2.0);
  EXPECT_DOUBLE_EQ(json.at("dtw").get<double>(), 3.0);
  EXPECT_DOUBLE_EQ(json.at("dtw_per_length").get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(json.at("swept_error_area").get<double>(), 4.0);
  EXPECT_DOUBLE_EQ(json.at("final_distance").get<double>(), 0.2);
  const DemoMetrics back = json.get<DemoMetrics>();
  EXPECT_EQ(back.rmse, mean.rmse);
  EXPECT_EQ(back.final_distance, mean.final_distance);

  // Undefined SEA (d != 2) is written as null and read back as NaN; the
  // mean of a NaN is NaN, not a silently smaller number.
  DemoMetrics no_area = a;
  no_area.swept_error_area = std::numeric_limits<double>::quiet_NaN();
  const nlohmann::json null_json = no_area;
  EXPECT_TRUE(null_json.at("swept_error_area").is_null());
  EXPECT_NE(null_json.dump().find("\"swept_error_area\":null"), std::string::npos);
  EXPECT_TRUE(std::isnan(null_json.get<DemoMetrics>().swept_error_area));
  EXPECT_TRUE(std::isnan(MeanMetrics({no_area, b}).swept_error_area));
}

}  // namespace
}  // namespace diffeoflow
