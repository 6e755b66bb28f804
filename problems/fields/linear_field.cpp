#include "problems/fields/linear_field.hpp"

#include <stdexcept>
#include <string>

namespace diffeoflow {

LinearField::LinearField(int dim, int num_features)
    : d_(dim), m_(num_features), theta_(Eigen::VectorXd::Zero(dim * num_features)) {
  if (dim < 1 || num_features < 1) {
    throw std::invalid_argument("LinearField: dimension and feature count must be positive");
  }
}

void LinearField::SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  if (theta.size() != theta_.size()) {
    throw std::invalid_argument("LinearField::SetParameters: expected " +
                                std::to_string(theta_.size()) + " parameters, got " +
                                std::to_string(theta.size()));
  }
  theta_ = theta;
}

std::unique_ptr<VectorField::Workspace> LinearField::NewWorkspace() const {
  return std::make_unique<FeatureWorkspace>(m_, d_);
}

void LinearField::Evaluate(const double* s, double* v, double* DV, double* D2V,
                           VectorField::Workspace& workspace) const {
  auto& ws = static_cast<FeatureWorkspace&>(workspace);
  Features(s, ws.phi.data(), DV ? ws.Dphi.data() : nullptr, D2V ? ws.D2phi.data() : nullptr,
           workspace);
  const auto Wt = WeightsTransposed();
  Eigen::Map<Eigen::VectorXd>(v, d_).noalias() = Wt * ws.phi;
  if (DV) Eigen::Map<Eigen::MatrixXd>(DV, d_, d_).noalias() = Wt * ws.Dphi;
  if (D2V) Eigen::Map<Eigen::MatrixXd>(D2V, d_, d_ * d_).noalias() = Wt * ws.D2phi;
}

void LinearField::ParameterJacobian(const double* s, double* dV_dtheta, double* dDV_dtheta,
                                    VectorField::Workspace& workspace) const {
  auto& ws = static_cast<FeatureWorkspace&>(workspace);
  Features(s, ws.phi.data(), dDV_dtheta ? ws.Dphi.data() : nullptr, nullptr, workspace);
  const int P = NumParameters();
  if (dV_dtheta) {
    Eigen::Map<Eigen::MatrixXd> dV(dV_dtheta, d_, P);
    dV.setZero();
    for (int i = 0; i < m_; ++i)
      for (int c = 0; c < d_; ++c) dV(c, d_ * i + c) = ws.phi[i];
  }
  if (dDV_dtheta) {
    Eigen::Map<Eigen::MatrixXd> dDV(dDV_dtheta, d_ * d_, P);
    dDV.setZero();
    for (int i = 0; i < m_; ++i)
      for (int c = 0; c < d_; ++c)
        for (int b = 0; b < d_; ++b) dDV(c + d_ * b, d_ * i + c) = ws.Dphi(i, b);
  }
}

void LinearField::AccumulateParameterGradient(const double* s, const double* v_bar,
                                              const double* DV_bar, double* theta_bar,
                                              VectorField::Workspace& workspace) const {
  auto& ws = static_cast<FeatureWorkspace&>(workspace);
  Features(s, ws.phi.data(), DV_bar ? ws.Dphi.data() : nullptr, nullptr, workspace);
  Eigen::Map<Eigen::MatrixXd> Wt_bar(theta_bar, d_, m_);
  Wt_bar.noalias() += Eigen::Map<const Eigen::VectorXd>(v_bar, d_) * ws.phi.transpose();
  if (DV_bar) {
    Wt_bar.noalias() += Eigen::Map<const Eigen::MatrixXd>(DV_bar, d_, d_) * ws.Dphi.transpose();
  }
}

void LinearField::AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                    double* s_bar, double* theta_bar,
                                    VectorField::Workspace& workspace) const {
  auto& ws = static_cast<FeatureWorkspace&>(workspace);
  Features(s, ws.phi.data(), ws.Dphi.data(), DV_bar ? ws.D2phi.data() : nullptr, workspace);
  const auto Wt = WeightsTransposed();
  const Eigen::Map<const Eigen::VectorXd> vb(v_bar, d_);
  Eigen::Map<Eigen::VectorXd> sb(s_bar, d_);
  Eigen::Map<Eigen::MatrixXd> Wt_bar(theta_bar, d_, m_);
  // s_bar += Dphi^T (W v_bar) = DV^T v_bar.
  ws.w_v.noalias() = Wt.transpose() * vb;
  sb.noalias() += ws.Dphi.transpose() * ws.w_v;
  Wt_bar.noalias() += vb * ws.phi.transpose();
  if (!DV_bar) return;
  const Eigen::Map<const Eigen::MatrixXd> DVb(DV_bar, d_, d_);
  // s_bar_c += sum_ib (W DV_bar)_ib D2phi_ibc = sum_ab DV_bar_ab D2V_abc.
  ws.W_DV.noalias() = Wt.transpose() * DVb;
  for (int c = 0; c < d_; ++c) {
    for (int b = 0; b < d_; ++b) sb[c] += ws.D2phi.col(b + d_ * c).dot(ws.W_DV.col(b));
  }
  Wt_bar.noalias() += DVb * ws.Dphi.transpose();
}

}  // namespace diffeoflow
