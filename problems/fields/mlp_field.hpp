#pragma once
// Neural-ODE generator (docs/design.md §1.4): V(s) = MLP_theta(s), ELU on the hidden
// layers, linear output.
//   a_0 = s;  z_l = W_l a_{l-1} + b_l;  a_l = elu(z_l) (l < L),  V = a_L = z_L
//   elu(z) = z (z > 0), exp(z) - 1 (z <= 0);  elu' = 1 | exp(z);  elu'' = 0 | exp(z)
// (elu is C^1; elu'' jumps at z = 0, so D2V is discontinuous on the sets
// z_lj(s) = 0: finite-difference checks must not straddle them.)
// Layer sizes n_0 = d, n_1, ..., n_L = d (default [d, 50, 50, d]).
//
// State derivatives by forward tangents, T_l = da_l/ds (n_l x d), T_0 = I:
//   Z_l = W_l T_{l-1},   T_l = diag(elu'(z_l)) Z_l,   DV = T_L
//   H_l = d2a_l/ds2 (n_l x d x d), H_0 = 0, G_l = W_l H_{l-1}:
//   H_l[j,b,c] = elu''(z_lj) Z_l[j,b] Z_l[j,c] + elu'(z_lj) G_l[j,b,c],  D2V = G_L
// Parameter derivatives by reverse mode through [a_l | T_l] (n_l x (1+d)):
//   given abar_l, Tbar_l:  zbar = elu' abar + elu'' rowsum(Tbar o Z),  Zbar = elu' Tbar
//   Wbar_l += [zbar | Zbar] [a_{l-1} | T_{l-1}]^T,  bbar_l += zbar,
//   [abar_{l-1} | Tbar_{l-1}] = W_l^T [zbar | Zbar]
// which costs O(d P) per AccumulateParameterGradient (P parameters), the
// same as one forward pass with tangents. ParameterJacobian runs it d + d^2
// times with unit seeds. AccumulateAdjoint continues the same sweep to
// a_0 = s (T_0 = I is constant): s_bar += W_1^T zbar_1 = DV^T v_bar +
// sum_ab DV_bar(a,b) D2V(a,b,:), without forming D2V (O(d P) flops).
//
// Parameter layout: layer by layer, l = 1..L: vec(W_l) column-major
// (W_l(j, k) at offset_l + j + n_l k), then b_l (n_l entries).
// P = sum_l n_l (n_{l-1} + 1). LayerOffset(l - 1) gives offset_l.
//
// Initialisation (documented so that it can be reproduced): PyTorch's default
// for nn.Linear, W and b ~ U(-1/sqrt(n_{l-1}), 1/sqrt(n_{l-1})), drawn in the
// parameter order above from std::mt19937_64(seed) with
// U01 = ((rng() >> 11) + 0.5) * 2^-53, value = bound (2 U01 - 1).
//
// Batched tape (BatchedTapeField, problems/fields/mlp_field_batch.cpp): a block of
// n states runs the same recurrences with [a_l | T_l] of all states side by
// side, n_l x ((1 + d) n) (state p in columns p (1 + d) .. p (1 + d) + d),
// so that each layer's W_l [a | T], W_l^T [zbar | Zbar] and
// [zbar | Zbar] [a | T]^T are matrix-matrix products (BlockGemm), and the
// parameter gradient of the block is summed inside the product. elu on the
// block uses FastExp (within 2 ulp of std::exp) instead of std::expm1, so
// batched and per-state results agree to rounding, not bit for bit.
//
// The full state (for a model file): the layer sizes and theta (P). The seed
// only generated the initial theta. Restore with MlpField(layers, any seed)
// followed by SetParameters(theta).
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "integrators/vector_field.hpp"

namespace diffeoflow {

struct MlpForwardRecord;  // mlp_field.cpp

class MlpField final : public VectorField, public BatchedTapeField {
 public:
  // layers = [d, n_1, ..., n_{L-1}, d], at least [d, d]; every size >= 1 and
  // the first equal to the last. Throws InputError otherwise.
  MlpField(std::vector<int> layers, std::uint64_t seed);
  // The default architecture [dim, 50, 50, dim].
  MlpField(int dim, std::uint64_t seed);

  std::string Name() const override { return "mlp"; }
  int Dim() const override { return layers_.front(); }
  int NumParameters() const override { return static_cast<int>(theta_.size()); }
  const Eigen::VectorXd& Parameters() const override { return theta_; }
  void SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) override;
  std::optional<double> LipschitzBound() const override;

  const std::vector<int>& Layers() const { return layers_; }
  std::uint64_t Seed() const { return seed_; }
  int NumLayers() const { return static_cast<int>(layers_.size()) - 1; }  // L
  // Offset of W_{l+1} in theta for l = 0..L-1; b_{l+1} follows at
  // LayerOffset(l) + n_{l+1} n_l.
  int LayerOffset(int l) const { return offsets_[l]; }

  std::unique_ptr<VectorField> Clone() const override;
  std::unique_ptr<Workspace> NewWorkspace() const override;

  void Evaluate(const double* s, double* v, double* DV, double* D2V,
                Workspace& workspace) const override;
  void ParameterJacobian(const double* s, double* dV_dtheta, double* dDV_dtheta,
                         Workspace& workspace) const override;
  void AccumulateParameterGradient(const double* s, const double* v_bar, const double* DV_bar,
                                   double* theta_bar, Workspace& workspace) const override;
  // The same reverse sweep, continued to a_0 = s: s_bar += W_1^T zbar_1.
  // O(P) per call, D2V never formed.
  void AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                         double* s_bar, double* theta_bar, Workspace& workspace) const override;
  // The tape (VectorField): a slot keeps [a_l | T_l], [z_l | Z_l], elu' and
  // elu'' of every layer, so AccumulateAdjointFromTape is the reverse sweep
  // alone (bit-identical to AccumulateAdjoint). A slot outside the tape
  // throws std::invalid_argument in EvaluateForTape and falls back to
  // AccumulateAdjoint in AccumulateAdjointFromTape.
  std::unique_ptr<Workspace> NewTapeWorkspace(int num_slots) const override;
  void EvaluateForTape(const double* s, double* v, double* DV, int slot,
                       Workspace& workspace) const override;
  void AccumulateAdjointFromTape(const double* s, const double* v_bar, const double* DV_bar,
                                 double* s_bar, double* theta_bar, int slot,
                                 Workspace& workspace) const override;

  const BatchedTapeField* Batched() const override { return this; }
  std::unique_ptr<Workspace> NewBatchTapeWorkspace(int max_points, int num_slots) const override;
  void EvaluateBatchForTape(int n, const double* s, double* v, double* DV, int slot,
                            Workspace& workspace) const override;
  void AccumulateAdjointBatchFromTape(int n, const double* v_bar, const double* DV_bar,
                                      double* s_bar, double* theta_bar, int slot,
                                      Workspace& workspace) const override;

 private:
  class MlpBatchWorkspace;
  class MlpWorkspace;
  // Fills the record's [a_l | T_l] with the first `columns` columns
  // (1: value only, 1 + d: value and tangents).
  void Forward(const double* s, int columns, MlpForwardRecord& record) const;
  // Reverse sweep from a record made by Forward (with at least `columns`
  // columns); s_bar += dL/ds when non-null.
  void Reverse(const double* v_bar, const double* DV_bar, int columns, double* theta_bar,
               double* s_bar, const MlpForwardRecord& record, MlpWorkspace& ws) const;

  std::vector<int> layers_;
  std::vector<int> offsets_;
  std::uint64_t seed_;
  Eigen::VectorXd theta_;
  // Names the current theta_ (new at construction and at every
  // SetParameters, unique in the process, kept by copies along with theta_),
  // so that a batch workspace can keep its padded copies of W_l and W_l^T
  // until the parameters change.
  std::uint64_t parameter_id_ = 0;
  static std::uint64_t NewParameterId();
  void PrepareBatchWeights(MlpBatchWorkspace& ws) const;
};

}  // namespace diffeoflow
