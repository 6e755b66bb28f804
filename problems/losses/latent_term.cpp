#include "problems/losses/latent_term.hpp"

#include <stdexcept>

namespace diffeoflow {

void LatentTerm::EvaluateBlock(int block, const TermInput& input, double* residuals,
                               Eigen::MatrixXd* jacobian) const {
  const PointRange& range = x_.Range(block);
  const VectorField& field = *input.field;
  const LatentDynamics& latent = *input.latent;
  if (latent.has_rate()) throw std::invalid_argument("LatentTerm: the latent loss has no latent rate");
  const int d = field.Dim();
  const int n = range.count;
  const int P_field = field.NumParameters();
  // The goal rides along as the last column: z* and dz*/dtheta from the same call.
  Eigen::MatrixXd points(d, n + 1);
  points.leftCols(n) = x_.Points(block);
  points.col(n) = goal_;
  FlowRequest request;
  request.parameter_sensitivities = jacobian != nullptr;
  FlowOutputs out;
  flow_.Evaluate(field, points, request, &out);
  const Eigen::MatrixXd& A = latent.A();
  Eigen::Map<Eigen::MatrixXd> r(residuals, d, n);
  if (jacobian) jacobian->setZero(d * n, P_field + latent.NumParameters());
  for (int i = 0; i < n; ++i) {
    const Eigen::VectorXd xdot = x_dot_.col(range.begin + i);
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(i).data(), d, d);
    const Eigen::VectorXd e = out.z.col(i) - out.z.col(n);
    r.col(i) = J * xdot + A * e;
    if (!jacobian) continue;
    auto rows = jacobian->block(d * i, 0, d, P_field);
    rows.noalias() = A * (out.dz_dtheta.middleRows(d * i, d) - out.dz_dtheta.middleRows(d * n, d));
    for (int b = 0; b < d; ++b) {
      rows.noalias() += xdot[b] * out.dJ_dtheta.middleRows(d * d * i + d * b, d);
    }
    for (int k = 0; k < latent.NumParameters(); ++k) {
      jacobian->block(d * i, P_field + k, d, 1) = latent.DerivativeOfA(k) * e;
    }
  }
}

}  // namespace diffeoflow
