#pragma once
// Fields linear in their parameters: V(s) = W^T phi(s), W: m x d.
//
// RFF and IGK derive from this and supply the features phi (m), Dphi (m x d)
// and D2phi (m x d x d); every derivative the integrators need follows in
// closed form, with no differentiation through W:
//   V        = W^T phi
//   DV       = W^T Dphi
//   D2V_abc  = sum_i W_ia D2phi_ibc
//   dV_a/dW_ic    = [a == c] phi_i
//   dDV_ab/dW_ic  = [a == c] Dphi_ib
// Reverse mode: W_bar += phi v_bar^T + Dphi DV_bar^T, and for the state
//   s_bar_c += sum_i (W v_bar)_i Dphi_ic + sum_ibc (W DV_bar)_ib D2phi_ibc
// (AccumulateAdjoint: one feature pass for both).
//
// Parameter layout: theta[d*i + c] = W(i, c), so Map<MatrixXd>(theta, d, m)
// is W^T and the d weights of feature i are contiguous.
// Feature storage (column-major): phi[i], Dphi[i + m*b],
// D2phi[i + m*(b + d*c)] = d2 phi_i / ds_b ds_c.
#include <Eigen/Core>

#include "integrators/vector_field.hpp"

namespace diffeoflow {

class LinearField : public VectorField {
 public:
  // Scratch for one thread; subclasses extend it with their own buffers.
  class FeatureWorkspace : public VectorField::Workspace {
   public:
    FeatureWorkspace(int num_features, int dim)
        : phi(num_features),
          Dphi(num_features, dim),
          D2phi(num_features, dim * dim),
          w_v(num_features),
          W_DV(num_features, dim) {}
    Eigen::VectorXd phi;
    Eigen::MatrixXd Dphi;
    Eigen::MatrixXd D2phi;
    // AccumulateAdjoint scratch: W v_bar (m) and W DV_bar (m x d).
    Eigen::VectorXd w_v;
    Eigen::MatrixXd W_DV;
  };

  LinearField(int dim, int num_features);

  int Dim() const override { return d_; }
  int NumFeatures() const { return m_; }
  int NumParameters() const override { return d_ * m_; }
  const Eigen::VectorXd& Parameters() const override { return theta_; }
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) override;

  // W^T as a d x m view of the parameters.
  Eigen::Map<const Eigen::MatrixXd> WeightsTransposed() const {
    return Eigen::Map<const Eigen::MatrixXd>(theta_.data(), d_, m_);
  }

  std::unique_ptr<VectorField::Workspace> NewWorkspace() const override;

  // phi, Dphi, D2phi at s, each only when non-null. workspace is the one
  // NewWorkspace() made (subclasses may keep extra scratch in it).
  virtual void Features(const double* s, double* phi, double* Dphi, double* D2phi,
                        VectorField::Workspace& workspace) const = 0;

  void Evaluate(const double* s, double* v, double* DV, double* D2V,
                VectorField::Workspace& workspace) const override;
  void ParameterJacobian(const double* s, double* dV_dtheta, double* dDV_dtheta,
                         VectorField::Workspace& workspace) const override;
  void AccumulateParameterGradient(const double* s, const double* v_bar,
                                   const double* DV_bar, double* theta_bar,
                                   VectorField::Workspace& workspace) const override;
  void AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                         double* s_bar, double* theta_bar,
                         VectorField::Workspace& workspace) const override;

 protected:
  int d_;
  int m_;
  Eigen::VectorXd theta_;
};

}  // namespace diffeoflow
