#include "integrators/flow.hpp"

#include <Eigen/LU>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

namespace {

class BatchPointEvaluator final : public Flow::PointEvaluator {
 public:
  BatchPointEvaluator(const Flow& flow, const VectorField& field) : flow_(flow), field_(field) {}

  void Evaluate(const double* x, double* z, double* J) override {
    const int d = field_.Dim();
    FlowRequest request;
    request.jacobian = J != nullptr;
    flow_.Evaluate(field_, Eigen::Map<const Eigen::MatrixXd>(x, d, 1), request, &outputs_);
    Eigen::Map<Eigen::VectorXd>(z, d) = outputs_.z.col(0);
    if (J) Eigen::Map<Eigen::VectorXd>(J, d * d) = outputs_.J.col(0);
  }

 private:
  const Flow& flow_;
  const VectorField& field_;
  FlowOutputs outputs_;
};

}  // namespace

std::unique_ptr<Flow::PointEvaluator> Flow::NewPointEvaluator(const VectorField& field) const {
  return std::make_unique<BatchPointEvaluator>(*this, field);
}

void Flow::Adjoint(const VectorField&, const Eigen::Ref<const Eigen::MatrixXd>&,
                   const Eigen::Ref<const Eigen::MatrixXd>&, const Eigen::Ref<const Eigen::MatrixXd>&,
                   Eigen::VectorXd*, Eigen::MatrixXd*) const {
  throw std::logic_error("Flow::Adjoint: this flow has no reverse mode (HasAdjoint() is false)");
}

bool Flow::FusedAdjoint(const VectorField&, const Eigen::Ref<const Eigen::MatrixXd>&, bool,
                        const PointCotangent&, Eigen::VectorXd*, Eigen::MatrixXd*) const {
  throw std::logic_error("Flow::FusedAdjoint: this flow has no reverse mode (HasAdjoint() is false)");
}

Eigen::MatrixXd Flow::Inverse(const VectorField& field,
                              const Eigen::Ref<const Eigen::MatrixXd>& z) const {
  const int d = static_cast<int>(z.rows());
  const Eigen::Index N = z.cols();
  constexpr int kMaxIterations = 100;
  Eigen::MatrixXd x = z;
  FlowOutputs out;
  const FlowRequest request;  // z and J
  Eigen::VectorXd residual_norm(N);
  auto evaluate = [&](const Eigen::MatrixXd& points) {
    Evaluate(field, points, request, &out);
    for (Eigen::Index i = 0; i < N; ++i) residual_norm[i] = (out.z.col(i) - z.col(i)).norm();
  };
  evaluate(x);
  for (int iteration = 0; iteration < kMaxIterations; ++iteration) {
    bool converged = true;
    for (Eigen::Index i = 0; i < N; ++i) {
      converged &= residual_norm[i] <= 1e-12 * (1.0 + z.col(i).norm());
    }
    if (converged) return x;
    Eigen::MatrixXd step(d, N);
    for (Eigen::Index i = 0; i < N; ++i) {
      const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
      step.col(i) = J.partialPivLu().solve(out.z.col(i) - z.col(i));
    }
    // Halve the step per point until its residual does not grow: plain
    // Newton can overshoot where the map is strongly curved.
    const Eigen::VectorXd previous_norm = residual_norm;
    const Eigen::MatrixXd start = x;
    Eigen::VectorXd scale = Eigen::VectorXd::Ones(N);
    for (int halving = 0; halving < 30; ++halving) {
      for (Eigen::Index i = 0; i < N; ++i) x.col(i) = start.col(i) - scale[i] * step.col(i);
      evaluate(x);
      bool all_decrease = true;
      for (Eigen::Index i = 0; i < N; ++i) {
        if (!(residual_norm[i] <= previous_norm[i]) && residual_norm[i] > 1e-12 * (1.0 + z.col(i).norm())) {
          scale[i] *= 0.5;
          all_decrease = false;
        }
      }
      if (all_decrease) break;
    }
  }
  Eigen::Index worst = 0;
  residual_norm.maxCoeff(&worst);
  std::ostringstream message;
  message << "inverse map: Newton did not converge in " << kMaxIterations
          << " iterations for point " << worst << " (z = " << z.col(worst).transpose()
          << ", residual " << residual_norm[worst] << ")";
  throw NumericalError(message.str());
}

}  // namespace diffeoflow
