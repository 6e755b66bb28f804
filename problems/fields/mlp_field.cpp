#include "problems/fields/mlp_field.hpp"

#include <Eigen/SVD>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

#include "integrators/base/errors.hpp"
#include "problems/random_draws.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {

// Forward intermediates at one state, per layer l = 0..L: [a_l | T_l],
// [z_l | Z_l], elu'(z_l), elu''(z_l).
struct MlpForwardRecord {
  explicit MlpForwardRecord(const std::vector<int>& layers) {
    const int d = layers.front();
    for (int n : layers) {
      A.emplace_back(n, 1 + d);
      Zc.emplace_back(n, 1 + d);
      elu1.emplace_back(n);
      elu2.emplace_back(n);
    }
  }
  std::vector<Eigen::MatrixXd> A, Zc;
  std::vector<Eigen::VectorXd> elu1, elu2;
};

class MlpField::MlpWorkspace final : public VectorField::Workspace {
 public:
  MlpWorkspace(const std::vector<int>& layers, int tape_slots) : current(layers) {
    const int d = layers.front();
    const int L = static_cast<int>(layers.size()) - 1;
    P = 0;
    for (int l = 0; l <= L; ++l) {
      const int n = layers[l];
      A_bar.emplace_back(n, 1 + d);
      Z_bar.emplace_back(n, 1 + d);
      H.emplace_back(n, d * d);
      G.emplace_back(n, d * d);
      if (l > 0) P += n * (layers[l - 1] + 1);
    }
    grad.resize(P);
    tape.reserve(tape_slots);
    for (int k = 0; k < tape_slots; ++k) tape.emplace_back(layers);
  }
  int P;
  MlpForwardRecord current;         // every call but the tape's
  std::vector<MlpForwardRecord> tape;  // EvaluateForTape slots
  // Per layer: adjoints of [a_l | T_l] and [z_l | Z_l], second derivatives
  // H_l and G_l (pre-activation).
  std::vector<Eigen::MatrixXd> A_bar, Z_bar;
  std::vector<Eigen::MatrixXd> H, G;
  Eigen::VectorXd grad;
};

std::uint64_t MlpField::NewParameterId() {
  static std::atomic<std::uint64_t> next{1};
  return next.fetch_add(1, std::memory_order_relaxed);
}

MlpField::MlpField(std::vector<int> layers, std::uint64_t seed)
    : layers_(std::move(layers)), seed_(seed), parameter_id_(NewParameterId()) {
  if (layers_.size() < 2 || layers_.size() > static_cast<size_t>(kMaxHiddenLayers) + 2) {
    throw InputError("MLP layer sizes: expected [d, hidden..., d] with at most " +
                     std::to_string(kMaxHiddenLayers) + " hidden layers, got " +
                     std::to_string(layers_.size()) + " sizes");
  }
  for (size_t l = 0; l < layers_.size(); ++l) {
    const int max = l == 0 || l + 1 == layers_.size() ? kMaxDim : kMaxLayerWidth;
    if (layers_[l] < 1 || layers_[l] > max) {
      throw InputError("MLP layer sizes: layer " + std::to_string(l) + " has size " +
                       std::to_string(layers_[l]) + ", expected 1 to " + std::to_string(max));
    }
  }
  if (layers_.front() != layers_.back()) {
    throw InputError("MLP layer sizes: the output size " + std::to_string(layers_.back()) +
                     " must equal the input size " + std::to_string(layers_.front()));
  }
  // Counted in 64 bits and checked before theta_ is sized: the products of
  // wide layers overflow int.
  long long count = 0;
  for (size_t l = 1; l < layers_.size(); ++l) {
    count += static_cast<long long>(layers_[l]) * (layers_[l - 1] + 1);
  }
  if (count > kMaxFieldParameters) {
    throw InputError("MLP layer sizes: " + std::to_string(count) + " parameters, more than the limit of " +
                     std::to_string(kMaxFieldParameters));
  }
  int P = 0;
  for (size_t l = 1; l < layers_.size(); ++l) {
    offsets_.push_back(P);
    P += layers_[l] * (layers_[l - 1] + 1);
  }
  theta_.resize(P);
  std::mt19937_64 rng(seed);
  for (size_t l = 1; l < layers_.size(); ++l) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(layers_[l - 1]));
    const int count = layers_[l] * (layers_[l - 1] + 1);
    for (int k = 0; k < count; ++k) {
      theta_[offsets_[l - 1] + k] = bound * (2.0 * OpenUniform(rng) - 1.0);
    }
  }
}

MlpField::MlpField(int dim, std::uint64_t seed) : MlpField(std::vector<int>{dim, 50, 50, dim}, seed) {}

// prod_l |W_l|_2, spectral norms (experiments/analysis/certificate.hpp, section 1).
std::optional<double> MlpField::LipschitzBound() const {
  double product = 1.0;
  for (int l = 0; l < NumLayers(); ++l) {
    const Eigen::Map<const Eigen::MatrixXd> W(theta_.data() + LayerOffset(l), layers_[l + 1], layers_[l]);
    product *= Eigen::JacobiSVD<Eigen::MatrixXd>(W).singularValues()(0);
  }
  return product;
}

void MlpField::SetParameters(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  if (theta.size() != theta_.size()) {
    throw std::invalid_argument("MlpField::SetParameters: expected " +
                                std::to_string(theta_.size()) + " parameters, got " +
                                std::to_string(theta.size()));
  }
  theta_ = theta;
  parameter_id_ = NewParameterId();
}

std::unique_ptr<VectorField> MlpField::Clone() const { return std::make_unique<MlpField>(*this); }

std::unique_ptr<VectorField::Workspace> MlpField::NewWorkspace() const {
  return std::make_unique<MlpWorkspace>(layers_, 0);
}

std::unique_ptr<VectorField::Workspace> MlpField::NewTapeWorkspace(int num_slots) const {
  return std::make_unique<MlpWorkspace>(layers_, std::max(num_slots, 0));
}

void MlpField::Forward(const double* s, int columns, MlpForwardRecord& r) const {
  const int d = Dim();
  const int L = NumLayers();
  Eigen::MatrixXd& A0 = r.A[0];
  for (int b = 0; b < d; ++b) A0(b, 0) = s[b];
  if (columns > 1) A0.rightCols(d).setIdentity();
  for (int l = 1; l <= L; ++l) {
    const int n = layers_[l], n_prev = layers_[l - 1];
    const Eigen::Map<const Eigen::MatrixXd> W(theta_.data() + offsets_[l - 1], n, n_prev);
    const Eigen::Map<const Eigen::VectorXd> bias(theta_.data() + offsets_[l - 1] + n * n_prev, n);
    Eigen::MatrixXd& Zc = r.Zc[l];
    // lazyProduct: tiny right-hand sides (1 + d columns), where the
    // coefficient-based kernel beats GEMM's packing and never allocates.
    Zc.leftCols(columns) = W.lazyProduct(r.A[l - 1].leftCols(columns));
    Zc.col(0) += bias;
    Eigen::MatrixXd& A = r.A[l];
    if (l == L) {
      A.leftCols(columns) = Zc.leftCols(columns);
      break;
    }
    for (int j = 0; j < n; ++j) {
      const double z = Zc(j, 0);
      double e1 = 1.0, e2 = 0.0;
      if (z > 0.0) {
        A(j, 0) = z;
      } else {
        A(j, 0) = std::expm1(z);
        e1 = e2 = std::exp(z);
      }
      r.elu1[l][j] = e1;
      r.elu2[l][j] = e2;
      for (int c = 1; c < columns; ++c) A(j, c) = e1 * Zc(j, c);
    }
  }
}

void MlpField::Evaluate(const double* s, double* v, double* DV, double* D2V,
                        Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  const int d = Dim();
  const int L = NumLayers();
  const bool tangents = DV != nullptr || D2V != nullptr;
  const MlpForwardRecord& r = ws.current;
  Forward(s, tangents ? 1 + d : 1, ws.current);
  const Eigen::MatrixXd& AL = r.A[L];
  for (int a = 0; a < d; ++a) v[a] = AL(a, 0);
  if (DV) {
    for (int b = 0; b < d; ++b)
      for (int a = 0; a < d; ++a) DV[a + d * b] = AL(a, 1 + b);
  }
  if (!D2V) return;
  ws.H[0].setZero();
  for (int l = 1; l <= L; ++l) {
    const int n = layers_[l], n_prev = layers_[l - 1];
    const Eigen::Map<const Eigen::MatrixXd> W(theta_.data() + offsets_[l - 1], n, n_prev);
    Eigen::MatrixXd& G = ws.G[l];
    G = W.lazyProduct(ws.H[l - 1]);
    if (l == L) break;
    const Eigen::MatrixXd& Zc = r.Zc[l];
    Eigen::MatrixXd& H = ws.H[l];
    for (int c = 0; c < d; ++c)
      for (int b = 0; b < d; ++b)
        for (int j = 0; j < n; ++j)
          H(j, b + d * c) =
              r.elu2[l][j] * Zc(j, 1 + b) * Zc(j, 1 + c) + r.elu1[l][j] * G(j, b + d * c);
  }
  const Eigen::MatrixXd& GL = ws.G[L];
  for (int k = 0; k < d * d; ++k)
    for (int a = 0; a < d; ++a) D2V[a + d * k] = GL(a, k);
}

void MlpField::Reverse(const double* v_bar, const double* DV_bar, int columns,
                       double* theta_bar, double* s_bar, const MlpForwardRecord& r,
                       MlpWorkspace& ws) const {
  const int d = Dim();
  const int L = NumLayers();
  Eigen::MatrixXd& AL_bar = ws.A_bar[L];
  for (int a = 0; a < d; ++a) AL_bar(a, 0) = v_bar ? v_bar[a] : 0.0;
  if (columns > 1) {
    for (int b = 0; b < d; ++b)
      for (int a = 0; a < d; ++a) AL_bar(a, 1 + b) = DV_bar[a + d * b];
  }
  for (int l = L; l >= 1; --l) {
    const int n = layers_[l], n_prev = layers_[l - 1];
    const Eigen::Map<const Eigen::MatrixXd> W(theta_.data() + offsets_[l - 1], n, n_prev);
    const Eigen::MatrixXd& A_bar = ws.A_bar[l];
    Eigen::MatrixXd& Z_bar = ws.Z_bar[l];
    if (l == L) {
      Z_bar.leftCols(columns) = A_bar.leftCols(columns);
    } else {
      const Eigen::MatrixXd& Zc = r.Zc[l];
      for (int j = 0; j < n; ++j) {
        const double e1 = r.elu1[l][j];
        double curvature = 0.0;
        for (int c = 1; c < columns; ++c) {
          curvature += A_bar(j, c) * Zc(j, c);
          Z_bar(j, c) = e1 * A_bar(j, c);
        }
        Z_bar(j, 0) = e1 * A_bar(j, 0) + r.elu2[l][j] * curvature;
      }
    }
    Eigen::Map<Eigen::MatrixXd> W_bar(theta_bar + offsets_[l - 1], n, n_prev);
    Eigen::Map<Eigen::VectorXd> b_bar(theta_bar + offsets_[l - 1] + n * n_prev, n);
    W_bar += Z_bar.leftCols(columns).lazyProduct(r.A[l - 1].leftCols(columns).transpose());
    b_bar += Z_bar.col(0);
    if (l > 1) {
      ws.A_bar[l - 1].leftCols(columns) = W.transpose().lazyProduct(Z_bar.leftCols(columns));
    } else if (s_bar) {
      // a_0 = s; T_0 = I does not depend on s, so only column 0 carries
      // the state adjoint (the curvature of T_l is already in zbar).
      Eigen::Map<Eigen::VectorXd>(s_bar, n_prev).noalias() +=
          W.transpose().lazyProduct(Z_bar.col(0));
    }
  }
}

void MlpField::AccumulateParameterGradient(const double* s, const double* v_bar,
                                           const double* DV_bar, double* theta_bar,
                                           Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  const int columns = DV_bar ? 1 + Dim() : 1;
  Forward(s, columns, ws.current);
  Reverse(v_bar, DV_bar, columns, theta_bar, nullptr, ws.current, ws);
}

void MlpField::AccumulateAdjoint(const double* s, const double* v_bar, const double* DV_bar,
                                 double* s_bar, double* theta_bar, Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  const int columns = DV_bar ? 1 + Dim() : 1;
  Forward(s, columns, ws.current);
  Reverse(v_bar, DV_bar, columns, theta_bar, s_bar, ws.current, ws);
}

void MlpField::EvaluateForTape(const double* s, double* v, double* DV, int slot,
                               Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  if (slot < 0 || slot >= static_cast<int>(ws.tape.size())) {
    throw std::invalid_argument("MlpField::EvaluateForTape: slot " + std::to_string(slot) +
                                " outside the workspace's tape of " +
                                std::to_string(ws.tape.size()));
  }
  const int d = Dim();
  MlpForwardRecord& r = ws.tape[slot];
  Forward(s, 1 + d, r);
  const Eigen::MatrixXd& AL = r.A[NumLayers()];
  for (int a = 0; a < d; ++a) v[a] = AL(a, 0);
  for (int b = 0; b < d; ++b)
    for (int a = 0; a < d; ++a) DV[a + d * b] = AL(a, 1 + b);
}

void MlpField::AccumulateAdjointFromTape(const double* s, const double* v_bar,
                                         const double* DV_bar, double* s_bar,
                                         double* theta_bar, int slot,
                                         Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  if (slot < 0 || slot >= static_cast<int>(ws.tape.size())) {
    // No record: recompute (the same numbers, only slower).
    AccumulateAdjoint(s, v_bar, DV_bar, s_bar, theta_bar, workspace);
    return;
  }
  Reverse(v_bar, DV_bar, DV_bar ? 1 + Dim() : 1, theta_bar, s_bar, ws.tape[slot], ws);
}

void MlpField::ParameterJacobian(const double* s, double* dV_dtheta, double* dDV_dtheta,
                                 Workspace& workspace) const {
  auto& ws = static_cast<MlpWorkspace&>(workspace);
  const int d = Dim();
  const int P = NumParameters();
  Forward(s, dDV_dtheta ? 1 + d : 1, ws.current);
  // Unit seeds, one reverse sweep per output entry; the forward pass is shared.
  double unit[64];
  double* seed = d * d <= 64 ? unit : nullptr;
  std::vector<double> large;  // only for d > 8
  if (!seed) {
    large.resize(static_cast<size_t>(d) * d);
    seed = large.data();
  }
  if (dV_dtheta) {
    Eigen::Map<Eigen::MatrixXd> dV(dV_dtheta, d, P);
    for (int a = 0; a < d; ++a) {
      for (int k = 0; k < d; ++k) seed[k] = k == a ? 1.0 : 0.0;
      ws.grad.setZero();
      Reverse(seed, nullptr, 1, ws.grad.data(), nullptr, ws.current, ws);
      dV.row(a) = ws.grad.transpose();
    }
  }
  if (dDV_dtheta) {
    Eigen::Map<Eigen::MatrixXd> dDV(dDV_dtheta, d * d, P);
    for (int ab = 0; ab < d * d; ++ab) {
      for (int k = 0; k < d * d; ++k) seed[k] = k == ab ? 1.0 : 0.0;
      ws.grad.setZero();
      Reverse(nullptr, seed, 1 + d, ws.grad.data(), nullptr, ws.current, ws);
      dDV.row(ab) = ws.grad.transpose();
    }
  }
}

}  // namespace diffeoflow
