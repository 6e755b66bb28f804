#pragma once
// Demonstrated trajectories of one shape, after preprocessing (docs/design.md §6.3).
//
// Positions are in normalised coordinates: per coordinate c,
//   x_norm = (x_shifted - min_c) / (max_c - min_c) - 0.5,
// where x_shifted is the dataset position shifted so that the demo ends at
// the origin. Normalisation keeps min and max so results map back:
//   x_shifted = (x_norm + 0.5) (max_c - min_c) + min_c.
#include <Eigen/Core>
#include <string>
#include <vector>

namespace diffeoflow {

struct Demonstration {
  Eigen::VectorXd t;      // n time stamps, t[0] = 0
  Eigen::MatrixXd x;      // d x n positions
  Eigen::MatrixXd x_dot;  // d x n velocities; the last column is zero
};

struct Normalisation {
  Eigen::VectorXd min;  // d, in shifted dataset units
  Eigen::VectorXd max;  // d

  Eigen::VectorXd ToDataset(const Eigen::VectorXd& x_norm) const;
  Eigen::VectorXd FromDataset(const Eigen::VectorXd& x_shifted) const;
};

struct DemonstrationSet {
  std::string shape;        // e.g. "Angle", "synthetic"
  std::string source;       // the file read, or "embedded" for synthetic data
  // The data's identity when it was not read from the file `source` (arrays
  // handed over in memory): the SHA-256 of the bytes parsed. Empty: the
  // file's, computed when it is recorded.
  std::string data_sha256;
  bool multi_pattern = false;
  double dt = 0.0;          // sampling step shared by every demo (t_j = j dt)
  std::vector<Demonstration> demos;
  Eigen::VectorXd goal;     // d, the common last point (normalised)
  Normalisation normalisation;

  int Dim() const { return static_cast<int>(goal.size()); }
  int NumPoints() const;
  // All demos' points side by side: d x NumPoints(), demo by demo.
  Eigen::MatrixXd StackedPositions() const;
  Eigen::MatrixXd StackedVelocities() const;
};

}  // namespace diffeoflow
