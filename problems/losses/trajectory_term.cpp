#include "problems/losses/trajectory_term.hpp"

#include <Eigen/LU>
#include <cmath>
#include <utility>

namespace diffeoflow {

TrajectoryTerm::TrajectoryTerm(std::vector<Demonstration> demos, Eigen::VectorXd goal,
                               const Flow& flow, double scale, double goal_weight)
    : demos_(std::move(demos)),
      goal_(std::move(goal)),
      flow_(flow),
      scale_(scale),
      goal_weight_(goal_weight) {}

int TrajectoryTerm::BlockSize(int block) const {
  return static_cast<int>(demos_[block].x.cols() * demos_[block].x.rows());
}

std::string TrajectoryTerm::BlockName(int, int global_block) const {
  return IndexedBlockName("trajectory", global_block);
}

void TrajectoryTerm::EvaluateBlock(int block, const TermInput& input, double* residuals,
                                   Eigen::MatrixXd* jacobian) const {
  const VectorField& field = *input.field;
  const LatentDynamics& latent = *input.latent;
  const int d = field.Dim();
  const Demonstration& demonstration = demos_[block];
  const int n = static_cast<int>(demonstration.x.cols());
  const int P_field = field.NumParameters();
  const int P_latent = latent.NumParameters();
  const double scale = scale_;
  Eigen::MatrixXd anchors(d, 2);
  anchors.col(0) = demonstration.x.col(0);
  anchors.col(1) = goal_;
  FlowRequest request;
  request.jacobian = false;
  request.parameter_sensitivities = jacobian != nullptr;
  FlowOutputs anchor_out;
  flow_.Evaluate(field, anchors, request, &anchor_out);
  const Eigen::VectorXd z0 = anchor_out.z.col(0);
  const Eigen::VectorXd z_star = anchor_out.z.col(1);

  // With the latent rate, each sample sits at its path time tau_j >= t_j.
  const Eigen::VectorXd e0 = z0 - z_star;
  Eigen::MatrixXd dtau_de0, dtau_dlatent;
  const bool rate = latent.has_rate();
  const Eigen::VectorXd tau = latent.PathTimes(e0, demonstration.t, rate && jacobian ? &dtau_de0 : nullptr,
                                               rate && jacobian ? &dtau_dlatent : nullptr);
  Eigen::MatrixXd w(d, n);
  std::vector<Eigen::MatrixXd> propagators(n);
  for (int j = 0; j < n; ++j) {
    propagators[j] = latent.Propagator(tau[j]);
    w.col(j) = z_star + propagators[j] * e0;
  }
  const Eigen::MatrixXd x_hat = flow_.Inverse(field, w);
  Eigen::Map<Eigen::MatrixXd> r(residuals, d, n);
  r = scale * (x_hat - demonstration.x);
  const double end_scale = std::sqrt(1.0 + goal_weight_);
  r.col(n - 1) *= end_scale;
  if (!jacobian) return;

  // dw - dz(x_hat) needs dz/dtheta and J at x_hat, not dJ/dtheta.
  FlowRequest full;
  full.parameter_sensitivities = true;
  full.jacobian_sensitivities = false;
  FlowOutputs out;
  flow_.Evaluate(field, x_hat, full, &out);
  jacobian->setZero(d * n, P_field + P_latent);
  const Eigen::MatrixXd dz0 = anchor_out.dz_dtheta.middleRows(0, d);
  const Eigen::MatrixXd dz_star = anchor_out.dz_dtheta.middleRows(d, d);
  const Eigen::MatrixXd de0 = dz0 - dz_star;
  const int P_matrix = latent.NumMatrixParameters();
  Eigen::MatrixXd dw(d, P_field + P_latent);
  for (int j = 0; j < n; ++j) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(j).data(), d, d);
    dw.leftCols(P_field) = dz_star + propagators[j] * de0;
    dw.leftCols(P_field) -= out.dz_dtheta.middleRows(d * j, d);
    dw.rightCols(P_latent).setZero();
    if (P_matrix > 0) {
      const std::vector<Eigen::MatrixXd> dpropagator = latent.PropagatorDerivatives(tau[j]);
      for (int k = 0; k < P_matrix; ++k) dw.col(P_field + k) = dpropagator[k] * e0;
    }
    if (rate) {
      // w_j moves along its path as tau_j changes: dw/dtau = -A exp(-A tau_j) e0.
      const Eigen::VectorXd dw_dtau = -latent.A() * (propagators[j] * e0);
      dw.leftCols(P_field).noalias() += dw_dtau * (dtau_de0.col(j).transpose() * de0);
      dw.rightCols(P_latent).noalias() += dw_dtau * dtau_dlatent.col(j).transpose();
    }
    jacobian->middleRows(d * j, d) =
        (j == n - 1 ? scale * end_scale : scale) * J.partialPivLu().solve(dw);
  }
}

}  // namespace diffeoflow
