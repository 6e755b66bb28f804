#pragma once
// Evaluation metrics of a reproduced trajectory against a demonstration
// (docs/design.md §6.4). Pure functions on Eigen matrices; no field or flow needed.
//
// Storage: a trajectory is d x n, one column per sample, columns in time
// order. The reference is the demonstration x_j, the reproduction is the
// rollout x_hat(t_j) sampled at the demo's time stamps (j = 0 .. n-1).
//
//   RMSE   = sqrt( 1/n sum_j |x_hat_j - x_j|^2 )            (time-aligned;
//            |.| is the Euclidean norm in R^d, the mean is over samples,
//            not over coordinates)
//   DTW    = min over warping paths p of sum_{(i,j) in p} |x_i - x_hat_j|,
//            by the recursion D(i,j) = c(i,j) + min(D(i-1,j), D(i,j-1),
//            D(i-1,j-1)), D(0,0) = c(0,0), c(i,j) = |x_i - x_hat_j|.
//            The reference and the reproduction may differ in length.
//   DTW per length = DTW / n, n = number of reference (demo) samples.
//   SEA    = sum_{j=0}^{n-2} area(Q_j),  Q_j = (x_j, x_{j+1}, x_hat_{j+1}, x_hat_j)
//            (d = 2 only). area(Q) is the area of the set of points that
//            the closed polygon Q encloses, each counted once:
//              - Q simple (convex or not): |shoelace(Q)|, exact;
//              - Q self-intersecting (a "bowtie": the two trajectory
//                segments cross, or the two connectors x_j-x_hat_j and
//                x_{j+1}-x_hat_{j+1} cross): split at the crossing point X
//                into its two lobe triangles and sum their absolute areas.
//            Why not the alternatives: the absolute shoelace of a bowtie
//            subtracts one lobe from the other (0 for a symmetric crossing,
//            yet the curves differ); a fixed diagonal split into
//            (x_j, x_{j+1}, x_hat_j) + (x_{j+1}, x_hat_{j+1}, x_hat_j) is
//            exact only for convex Q and doubles a symmetric bowtie. All
//            three agree on convex quadrilaterals, which is the usual case
//            for a close reproduction. The definition is continuous in the
//            vertices (it is the integral of |winding number|).
//            Note for comparisons: some published MATLAB evaluations call
//            polyarea on the vertex order (x_j, x_{j+1}, x_hat_j, x_hat_{j+1}),
//            which is a different (self-crossing) polygon.
//   Final distance = |x_hat_{n-1} - x*|.
//   Velocity RMSE  = sqrt( 1/N sum_k |xdot_k - f(x_k)|^2 ) over training
//            points, both d x N.
//
// Errors: empty input, shape mismatch, d != 2 for SEA, or a non-finite entry
// throw std::invalid_argument naming the argument (and the column for a
// non-finite entry, e.g. where a rollout diverged).
#include <nlohmann/json.hpp>

#include <Eigen/Core>
#include <vector>

namespace diffeoflow {

double TimeAlignedRmse(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                       const Eigen::Ref<const Eigen::MatrixXd>& reproduction);

struct DtwResult {
  double distance = 0.0;             // summed Euclidean cost along the optimal path
  int path_length = 0;               // number of (i, j) pairs on it, in [max(n,m), n+m-1]
  double distance_per_length = 0.0;  // distance / n, n = reference.cols()
};

// O(n m) time and storage (the path is backtracked from the full table).
// Ties in the backtrack prefer the diagonal step, then (i-1, j), then
// (i, j-1); the distance does not depend on this, the path length may.
DtwResult DynamicTimeWarping(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                             const Eigen::Ref<const Eigen::MatrixXd>& reproduction);

// Throws std::invalid_argument unless both are 2 x n with the same n.
double SweptErrorArea(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                      const Eigen::Ref<const Eigen::MatrixXd>& reproduction);

// Area of the quadrilateral (p0, p1, p2, p3) as defined above for SEA.
double EnclosedQuadrilateralArea(const Eigen::Vector2d& p0, const Eigen::Vector2d& p1,
                                 const Eigen::Vector2d& p2, const Eigen::Vector2d& p3);

double FinalDistance(const Eigen::Ref<const Eigen::MatrixXd>& reproduction,
                     const Eigen::Ref<const Eigen::VectorXd>& goal);

double VelocityRmse(const Eigen::Ref<const Eigen::MatrixXd>& x_dot_data,
                    const Eigen::Ref<const Eigen::MatrixXd>& f_values);

struct DemoMetrics {
  double rmse = 0.0;
  double dtw = 0.0;
  double dtw_per_length = 0.0;
  // NaN when d != 2 (SEA is defined in the plane only); JSON writes null.
  double swept_error_area = 0.0;
  double final_distance = 0.0;
};

// All of the above for one demo; reference and reproduction must both be
// d x n (time-aligned), goal d.
DemoMetrics ComputeDemoMetrics(const Eigen::Ref<const Eigen::MatrixXd>& reference,
                               const Eigen::Ref<const Eigen::MatrixXd>& reproduction,
                               const Eigen::Ref<const Eigen::VectorXd>& goal);

// Field-by-field arithmetic mean over the demos of a shape. Throws
// std::invalid_argument when demos is empty.
DemoMetrics MeanMetrics(const std::vector<DemoMetrics>& demos);

// Keys: rmse, dtw, dtw_per_length, swept_error_area, final_distance.
void to_json(nlohmann::json& json, const DemoMetrics& metrics);
void from_json(const nlohmann::json& json, DemoMetrics& metrics);

}  // namespace diffeoflow
