#pragma once
// The public header for controllers: load a fitted model file and query the
// learned system at one state,
//
//   f(x) = -s(e) J(x)^-1 A e,   e = d(x) - z*,
//
// (s = 1 unless the model has the latent rate, natural_gradient_system.hpp),
// in the model's normalised coordinates (Normalisation maps them to dataset
// units: x_data = (x + 0.5) (max - min) + min, xdot_data = xdot (max - min)),
// or in those units (VelocityInDataUnits: the file's units for a model
// fitted to your own demonstrations; for LASA, the dataset's units shifted so
// that the goal is the origin):
//
//   f_data(x_data) = (max - min) o f(x),   x = (x_data - min) / (max - min) - 0.5
//
// (o: per coordinate), the chain rule through the affine normalisation.
//
// Queries of euler and rk4 models are allocation-free: every buffer is made
// by the constructor and z* is computed once. A LearnedSystem is not
// thread-safe (it owns its scratch); use one per thread. cvodes models are
// evaluated through the batch flow and allocate.
//
//   auto system = diffeoflow::LearnedSystem::Load("angle.json");
//   double x[2] = {0.1, -0.2}, f[2];
//   system.Velocity(x, f);
#include <Eigen/Core>
#include <Eigen/LU>
#include <memory>
#include <string>

#include "integrators/flow.hpp"
#include "problems/model/model.hpp"

namespace diffeoflow {

class LearnedSystem {
 public:
  // Throws InputError naming the file and the problem.
  static LearnedSystem Load(const std::string& path);
  explicit LearnedSystem(Model model);

  int Dim() const { return static_cast<int>(model_.goal.size()); }
  const Model& model() const { return model_; }
  const Eigen::VectorXd& LatentGoal() const { return z_star_; }

  // f(x); x and f hold Dim() numbers. Throws NumericalError when J(x) is
  // singular (the model folds at x).
  void Velocity(const double* x, double* f);
  // The same query in data units (above); allocation-free like Velocity.
  void VelocityInDataUnits(const double* x_data, double* f_data);
  // z = d(x), and J = dd/dx (column-major) when J is non-null.
  void Map(const double* x, double* z, double* J = nullptr);

 private:
  Model model_;
  std::unique_ptr<Flow> flow_;
  std::unique_ptr<Flow::PointEvaluator> point_evaluator_;  // of flow_ and model_.field
  Eigen::VectorXd z_star_;
  Eigen::VectorXd z_, e_;
  Eigen::VectorXd range_, x_norm_;  // max - min; the normalised query
  Eigen::MatrixXd J_;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
};

}  // namespace diffeoflow
