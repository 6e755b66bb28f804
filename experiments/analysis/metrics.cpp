#include "experiments/analysis/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace diffeoflow {
namespace {

// A diverged rollout shows up as NaN/Inf; naming the first bad column tells
// the user where it diverged instead of returning a silent NaN metric.
void RequireFinite(const Eigen::Ref<const Eigen::MatrixXd>& m, const char* function,
                   const char* name) {
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    if (!m.col(j).allFinite()) {
      std::ostringstream message;
      message << function << ": " << name << " has a non-finite value (NaN or Inf) in column "
              << j << " of " << m.cols();
      throw std::invalid_argument(message.str());
    }
  }
}

void RequireNonEmpty(const Eigen::Ref<const Eigen::MatrixXd>& m, const char* function,
                     const char* name) {
  if (m.rows() == 0 || m.cols() == 0) {
    std::ostringstream message;
    message << function << ": " << name << " is empty (" << m.rows() << " x " << m.cols()
            << ")";
    throw std::invalid_argument(message.str());
  }
}

void RequireSameShape(const Eigen::Ref<const Eigen::MatrixXd>& a,
                      const Eigen::Ref<const Eigen::MatrixXd>& b, const char* function,
                      const char* name_a, const char* name_b) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    std::ostringstream message;
    message << function << ": " << name_a << " is " << a.rows() << " x " << a.cols() << " but "
            << name_b << " is " << b.rows() << " x " << b.cols()
            << " (both must be d x n, one column per sample)";
    throw std::invalid_argument(message.str());
  }
}

void RequirePair(const Eigen::Ref<const Eigen::MatrixXd>& a,
                 const Eigen::Ref<const Eigen::MatrixXd>& b, const char* function,
                 const char* name_a, const char* name_b) {
  RequireNonEmpty(a, function, name_a);
  RequireNonEmpty(b, function, name_b);
  RequireSameShape(a, b, function, name_a, name_b);
  RequireFinite(a, function, name_a);
  RequireFinite(b, function, name_b);
}

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return a.x() * b.y() - a.y() * b.x();
}

double TriangleArea(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                    const Eigen::Vector2d& c) {
  return 0.5 * std::abs(Cross(b - a, c - a));
}

// Strict sign test: touching or collinear configurations are not crossings;
// there the shoelace and the lobe split agree (the area is continuous).
bool SegmentsCross(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                   const Eigen::Vector2d& c, const Eigen::Vector2d& d) {
  const double c_side = Cross(b - a, c - a);
  const double d_side = Cross(b - a, d - a);
  const double a_side = Cross(d - c, a - c);
  const double b_side = Cross(d - c, b - c);
  return ((c_side > 0.0 && d_side < 0.0) || (c_side < 0.0 && d_side > 0.0)) &&
         ((a_side > 0.0 && b_side < 0.0) || (a_side < 0.0 && b_side > 0.0));
}

// Intersection of the lines ab and cd; only called when the segments cross,
// so the denominator is non-zero.
Eigen::Vector2d Intersection(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                             const Eigen::Vector2d& c, const Eigen::Vector2d& d) {
  const double t = Cross(c - a, d - c) / Cross(b - a, d - c);
  return a + t * (b - a);
}

}  // namespace

double TimeAlignedRmse(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                       const Eigen::Ref<const Eigen::MatrixXd>& reproduction) {
  RequirePair(reference, reproduction, "TimeAlignedRmse", "reference", "reproduction");
  return std::sqrt((reproduction - reference).squaredNorm() /
                   static_cast<double>(reference.cols()));
}

DtwResult DynamicTimeWarping(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                             const Eigen::Ref<const Eigen::MatrixXd>& reproduction) {
  const char* kFunction = "DynamicTimeWarping";
  RequireNonEmpty(reference, kFunction, "reference");
  RequireNonEmpty(reproduction, kFunction, "reproduction");
  if (reference.rows() != reproduction.rows()) {
    std::ostringstream message;
    message << kFunction << ": reference has dimension " << reference.rows()
            << " but reproduction has dimension " << reproduction.rows();
    throw std::invalid_argument(message.str());
  }
  RequireFinite(reference, kFunction, "reference");
  RequireFinite(reproduction, kFunction, "reproduction");

  const Eigen::Index n = reference.cols();
  const Eigen::Index m = reproduction.cols();
  // Full table: the path length needs the backtrack. n, m ~ 250 -> 0.5 MB.
  Eigen::MatrixXd D(n, m);
  for (Eigen::Index j = 0; j < m; ++j) {
    for (Eigen::Index i = 0; i < n; ++i) {
      const double cost = (reference.col(i) - reproduction.col(j)).norm();
      double best;
      if (i == 0 && j == 0) {
        best = 0.0;
      } else if (i == 0) {
        best = D(i, j - 1);
      } else if (j == 0) {
        best = D(i - 1, j);
      } else {
        best = std::min({D(i - 1, j - 1), D(i - 1, j), D(i, j - 1)});
      }
      D(i, j) = cost + best;
    }
  }

  int path_length = 1;
  Eigen::Index i = n - 1;
  Eigen::Index j = m - 1;
  while (i > 0 || j > 0) {
    if (i == 0) {
      --j;
    } else if (j == 0) {
      --i;
    } else {
      const double diagonal = D(i - 1, j - 1);
      const double up = D(i - 1, j);
      const double left = D(i, j - 1);
      if (diagonal <= up && diagonal <= left) {
        --i;
        --j;
      } else if (up <= left) {
        --i;
      } else {
        --j;
      }
    }
    ++path_length;
  }

  DtwResult result;
  result.distance = D(n - 1, m - 1);
  result.path_length = path_length;
  result.distance_per_length = result.distance / static_cast<double>(n);
  return result;
}

double EnclosedQuadrilateralArea(const Eigen::Vector2d& p0, const Eigen::Vector2d& p1,
                                 const Eigen::Vector2d& p2, const Eigen::Vector2d& p3) {
  // In a quadrilateral only opposite edges can cross, and at most one pair.
  if (SegmentsCross(p0, p1, p2, p3)) {
    const Eigen::Vector2d x = Intersection(p0, p1, p2, p3);
    return TriangleArea(x, p1, p2) + TriangleArea(x, p3, p0);
  }
  if (SegmentsCross(p1, p2, p3, p0)) {
    const Eigen::Vector2d x = Intersection(p1, p2, p3, p0);
    return TriangleArea(x, p2, p3) + TriangleArea(x, p0, p1);
  }
  const double twice_signed =
      Cross(p0, p1) + Cross(p1, p2) + Cross(p2, p3) + Cross(p3, p0);
  return 0.5 * std::abs(twice_signed);
}

double SweptErrorArea(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                      const Eigen::Ref<const Eigen::MatrixXd>& reproduction) {
  const char* kFunction = "SweptErrorArea";
  RequirePair(reference, reproduction, kFunction, "reference", "reproduction");
  if (reference.rows() != 2) {
    std::ostringstream message;
    message << kFunction << ": defined for planar trajectories only (d = 2), got d = "
            << reference.rows();
    throw std::invalid_argument(message.str());
  }
  double area = 0.0;
  for (Eigen::Index j = 0; j + 1 < reference.cols(); ++j) {
    area += EnclosedQuadrilateralArea(reference.col(j), reference.col(j + 1),
                                      reproduction.col(j + 1), reproduction.col(j));
  }
  return area;
}

double FinalDistance(const Eigen::Ref<const Eigen::MatrixXd>& reproduction,
                     const Eigen::Ref<const Eigen::VectorXd>& goal) {
  const char* kFunction = "FinalDistance";
  RequireNonEmpty(reproduction, kFunction, "reproduction");
  if (goal.size() != reproduction.rows()) {
    std::ostringstream message;
    message << kFunction << ": goal has dimension " << goal.size()
            << " but reproduction has dimension " << reproduction.rows();
    throw std::invalid_argument(message.str());
  }
  RequireFinite(reproduction, kFunction, "reproduction");
  RequireFinite(goal, kFunction, "goal");
  return (reproduction.col(reproduction.cols() - 1) - goal).norm();
}

double VelocityRmse(const Eigen::Ref<const Eigen::MatrixXd>& x_dot_data,
                    const Eigen::Ref<const Eigen::MatrixXd>& f_values) {
  RequirePair(x_dot_data, f_values, "VelocityRmse", "x_dot_data", "f_values");
  return std::sqrt((x_dot_data - f_values).squaredNorm() /
                   static_cast<double>(x_dot_data.cols()));
}

DemoMetrics ComputeDemoMetrics(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                               const Eigen::Ref<const Eigen::MatrixXd>& reproduction,
                               const Eigen::Ref<const Eigen::VectorXd>& goal) {
  DemoMetrics metrics;
  metrics.rmse = TimeAlignedRmse(reference, reproduction);
  const DtwResult dtw = DynamicTimeWarping(reference, reproduction);
  metrics.dtw = dtw.distance;
  metrics.dtw_per_length = dtw.distance_per_length;
  metrics.swept_error_area = reference.rows() == 2
                                 ? SweptErrorArea(reference, reproduction)
                                 : std::numeric_limits<double>::quiet_NaN();
  metrics.final_distance = FinalDistance(reproduction, goal);
  return metrics;
}

DemoMetrics MeanMetrics(const std::vector<DemoMetrics>& demos) {
  if (demos.empty()) {
    throw std::invalid_argument("MeanMetrics: no demos to average");
  }
  DemoMetrics mean;
  mean.swept_error_area = 0.0;
  for (const DemoMetrics& demo : demos) {
    mean.rmse += demo.rmse;
    mean.dtw += demo.dtw;
    mean.dtw_per_length += demo.dtw_per_length;
    mean.swept_error_area += demo.swept_error_area;
    mean.final_distance += demo.final_distance;
  }
  const double count = static_cast<double>(demos.size());
  mean.rmse /= count;
  mean.dtw /= count;
  mean.dtw_per_length /= count;
  mean.swept_error_area /= count;
  mean.final_distance /= count;
  return mean;
}

void to_json(nlohmann::json& json, const DemoMetrics& metrics) {
  // nlohmann writes NaN as null already; spelling it out keeps the contract
  // visible (SEA is NaN for d != 2).
  const auto number = [](double value) -> nlohmann::json {
    return std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(nullptr);
  };
  json = nlohmann::json{{"rmse", number(metrics.rmse)},
                        {"dtw", number(metrics.dtw)},
                        {"dtw_per_length", number(metrics.dtw_per_length)},
                        {"swept_error_area", number(metrics.swept_error_area)},
                        {"final_distance", number(metrics.final_distance)}};
}

void from_json(const nlohmann::json& json, DemoMetrics& metrics) {
  const auto number = [&json](const char* key) {
    const nlohmann::json& value = json.at(key);
    return value.is_null() ? std::numeric_limits<double>::quiet_NaN() : value.get<double>();
  };
  metrics.rmse = number("rmse");
  metrics.dtw = number("dtw");
  metrics.dtw_per_length = number("dtw_per_length");
  metrics.swept_error_area = number("swept_error_area");
  metrics.final_distance = number("final_distance");
}

}  // namespace diffeoflow
