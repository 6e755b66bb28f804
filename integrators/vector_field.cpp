#include "integrators/vector_field.hpp"

#include <vector>

namespace diffeoflow {

void VectorField::AccumulateParameterGradient(const double* s,
                                              const double* v_bar,
                                              const double* DV_bar,
                                              double* theta_bar,
                                              Workspace& workspace) const {
  const int d = Dim();
  const int P = NumParameters();
  // Allocates: the default exists for correctness; hot fields override it.
  std::vector<double> dV(static_cast<size_t>(d) * P);
  std::vector<double> dDV(DV_bar ? static_cast<size_t>(d) * d * P : 0);
  ParameterJacobian(s, dV.data(), DV_bar ? dDV.data() : nullptr, workspace);
  Eigen::Map<const Eigen::MatrixXd> dV_dtheta(dV.data(), d, P);
  Eigen::Map<Eigen::VectorXd> grad(theta_bar, P);
  grad.noalias() += dV_dtheta.transpose() * Eigen::Map<const Eigen::VectorXd>(v_bar, d);
  if (DV_bar) {
    Eigen::Map<const Eigen::MatrixXd> dDV_dtheta(dDV.data(), d * d, P);
    grad.noalias() +=
        dDV_dtheta.transpose() * Eigen::Map<const Eigen::VectorXd>(DV_bar, d * d);
  }
}

void VectorField::AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                    double* s_bar, double* theta_bar,
                                    Workspace& workspace) const {
  const int d = Dim();
  const int size = d + d * d + (DV_bar ? d * d * d : 0);
  // d <= 4 (v, DV, D2V: at most 84 doubles) stays on the stack.
  double local[4 + 16 + 64];
  std::vector<double> heap;
  double* buffer = local;
  if (d > 4) {
    heap.resize(static_cast<size_t>(size));
    buffer = heap.data();
  }
  double* v = buffer;
  double* DV = v + d;
  double* D2V = DV_bar ? DV + d * d : nullptr;
  Evaluate(s, v, DV, D2V, workspace);
  Eigen::Map<Eigen::VectorXd> sb(s_bar, d);
  sb.noalias() += Eigen::Map<const Eigen::MatrixXd>(DV, d, d).transpose() *
                  Eigen::Map<const Eigen::VectorXd>(v_bar, d);
  if (DV_bar) {
    // D2V as (d*d) x d: column c holds dDV(a,b)/ds_c at row a + d*b.
    sb.noalias() += Eigen::Map<const Eigen::MatrixXd>(D2V, d * d, d).transpose() *
                    Eigen::Map<const Eigen::VectorXd>(DV_bar, d * d);
  }
  AccumulateParameterGradient(s, v_bar, DV_bar, theta_bar, workspace);
}

std::unique_ptr<VectorField::Workspace> VectorField::NewTapeWorkspace(int) const {
  return NewWorkspace();
}

void VectorField::EvaluateForTape(const double* s, double* v, double* DV, int,
                                  Workspace& workspace) const {
  Evaluate(s, v, DV, nullptr, workspace);
}

void VectorField::AccumulateAdjointFromTape(const double* s, const double* v_bar,
                                            const double* DV_bar, double* s_bar,
                                            double* theta_bar, int,
                                            Workspace& workspace) const {
  AccumulateAdjoint(s, v_bar, DV_bar, s_bar, theta_bar, workspace);
}

}  // namespace diffeoflow
