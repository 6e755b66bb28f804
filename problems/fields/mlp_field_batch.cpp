// MlpField's batched tape (see mlp_field.hpp, "Batched tape").
// First: the SIMD clones of the elementwise kernels and whether they fuse
// multiply-adds (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "problems/fields/block_gemm.hpp"
#include "problems/fields/fast_exp.hpp"
#include "problems/fields/mlp_field.hpp"

namespace diffeoflow {
namespace {

// Column-major storage with its row count padded for BlockGemm (unless it
// only ever serves as B, which needs no padding); the padding rows stay
// zero, so that they never feed a NaN or stale value into a product.
struct Padded {
  Padded() = default;
  Padded(int rows, int cols, bool pad = true)
      : rows(rows), ld(pad ? PadRows(rows) : rows), data(static_cast<size_t>(ld) * cols, 0.0) {}
  double* col(int c) { return data.data() + static_cast<size_t>(ld) * c; }
  const double* col(int c) const { return data.data() + static_cast<size_t>(ld) * c; }
  int rows = 0, ld = 0;
  std::vector<double> data;
};

// One slot of the tape: the block's input [s | I], the pre-activations
// [z_l | Z_l] of the hidden layers and their exp(min(z_l, 0)). Everything
// else the reverse sweep needs (a_l, T_l, elu', elu'') is elementwise in
// these and is recomputed by the same EluForward, bit for bit: a smaller
// record stays in cache for the reverse sweep, which costs more than the
// elementwise pass (the exponential, the costly part, is kept).
struct BatchRecord {
  int n = 0;  // states recorded; 0: never written
  Padded A0;
  std::vector<Padded> Zc, E;  // index l = 1..L-1 (0 and L empty)
};

// exp(min(z, 0)) of a hidden layer's value columns (Z: w = 1 + d columns
// of ld rows per state; E: one column per state). Every entry goes through
// the exponential, so that the loop has no branch and vectorises; a
// positive z selects the linear branch in EluForward. std::min keeps a NaN.
DIFFEOFLOW_SIMD_CLONES
void EluExp(int ld, int n, int w, const double* __restrict Z, double* __restrict E) {
  for (int p = 0; p < n; ++p) {
    const double* z = Z + static_cast<long>(ld) * w * p;
    double* e = E + static_cast<long>(ld) * p;
    for (int j = 0; j < ld; ++j) e[j] = fast_exp_detail::ExpKernel(std::min(z[j], 0.0));
  }
}

// elu over a hidden layer's block from Z and EluExp's E: A's value columns
// elu(z), its tangent columns elu'(z) Z, and elu', elu'' for the reverse
// sweep.
DIFFEOFLOW_SIMD_CLONES
void EluForward(int ld, int n, int w, const double* __restrict Z, const double* __restrict E,
                double* __restrict A, double* __restrict e1, double* __restrict e2) {
  for (int p = 0; p < n; ++p) {
    const double* z = Z + static_cast<long>(ld) * w * p;
    const double* ep = E + static_cast<long>(ld) * p;
    double* a = A + static_cast<long>(ld) * w * p;
    double* e1p = e1 + static_cast<long>(ld) * p;
    double* e2p = e2 + static_cast<long>(ld) * p;
    for (int j = 0; j < ld; ++j) {
      const double zj = z[j];
      const double e = ep[j];
      const bool positive = zj > 0.0;
      a[j] = positive ? zj : e - 1.0;
      e1p[j] = positive ? 1.0 : e;
      e2p[j] = positive ? 0.0 : e;
    }
    for (int c = 1; c < w; ++c) {
      const double* zc = z + static_cast<long>(ld) * c;
      double* ac = a + static_cast<long>(ld) * c;
      for (int j = 0; j < ld; ++j) ac[j] = e1p[j] * zc[j];
    }
  }
}

// The adjoint of EluForward: Zbar = elu' Tbar on the tangent columns,
// zbar = elu' abar + elu'' sum_c Tbar_c o Z_c (c = 1..d in the per-state
// order) on the value column.
DIFFEOFLOW_SIMD_CLONES
void EluReverse(int ld, int n, int w, const double* __restrict A_bar, const double* __restrict Z,
                const double* __restrict e1, const double* __restrict e2,
                double* __restrict Z_bar) {
  for (int p = 0; p < n; ++p) {
    const long offset = static_cast<long>(ld) * w * p;
    const double* e1p = e1 + static_cast<long>(ld) * p;
    const double* e2p = e2 + static_cast<long>(ld) * p;
    double* zb0 = Z_bar + offset;
    const double* ab0 = A_bar + offset;
    for (int j = 0; j < ld; ++j) zb0[j] = 0.0;
    for (int c = 1; c < w; ++c) {
      const double* ab = ab0 + static_cast<long>(ld) * c;
      const double* zc = Z + offset + static_cast<long>(ld) * c;
      double* zb = zb0 + static_cast<long>(ld) * c;
      for (int j = 0; j < ld; ++j) {
        zb0[j] += ab[j] * zc[j];
        zb[j] = e1p[j] * ab[j];
      }
    }
    for (int j = 0; j < ld; ++j) zb0[j] = e1p[j] * ab0[j] + e2p[j] * zb0[j];
  }
}

}  // namespace

class MlpField::MlpBatchWorkspace final : public VectorField::Workspace {
 public:
  MlpBatchWorkspace(const std::vector<int>& layers, int max_points, int num_slots)
      : max_points(max_points) {
    const int d = layers.front();
    const int L = static_cast<int>(layers.size()) - 1;
    const int cols = (1 + d) * max_points;
    tape.resize(num_slots);
    for (BatchRecord& r : tape) {
      r.A0 = Padded(d, cols, false);
      for (int l = 0; l <= L; ++l) {
        const bool hidden = l > 0 && l < L;
        r.Zc.emplace_back(hidden ? layers[l] : 0, hidden ? cols : 0);
        r.E.emplace_back(hidden ? layers[l] : 0, hidden ? max_points : 0);
      }
    }
    for (int l = 0; l <= L; ++l) {
      const bool hidden = l > 0 && l < L;
      A.emplace_back(l > 0 ? layers[l] : 0, l > 0 ? cols : 0);
      elu1.emplace_back(hidden ? layers[l] : 0, hidden ? max_points : 0);
      elu2.emplace_back(hidden ? layers[l] : 0, hidden ? max_points : 0);
      A_bar.emplace_back(layers[l], cols);
      Z_bar.emplace_back(layers[l], cols);
      if (l > 0) {
        W.emplace_back(layers[l], layers[l - 1]);
        W_T.emplace_back(layers[l - 1], layers[l]);
        W_bar.emplace_back(layers[l], layers[l - 1]);
      }
    }
    s_bar = Padded(d, max_points);
  }
  int max_points;
  std::vector<BatchRecord> tape;
  // One block's [a_l | T_l] (l >= 1; A[L] is [V | DV]), elu' and elu'' per
  // layer, for the call at hand only.
  std::vector<Padded> A, elu1, elu2;
  // Reverse-sweep scratch per layer; W_l and W_l^T padded (index l - 1),
  // copied from theta when the parameters changed (PrepareBatchWeights).
  std::vector<Padded> A_bar, Z_bar, W, W_T, W_bar;
  Padded s_bar;
  std::uint64_t weights_id = 0;  // the MlpField parameter id W, W_T hold (0: none)
};

void MlpField::PrepareBatchWeights(MlpBatchWorkspace& ws) const {
  if (ws.weights_id == parameter_id_) return;
  for (int l = 1; l <= NumLayers(); ++l) {
    const int rows = layers_[l], rows_prev = layers_[l - 1];
    const double* W = theta_.data() + offsets_[l - 1];
    Padded& Wp = ws.W[l - 1];
    Padded& WT = ws.W_T[l - 1];
    for (int k = 0; k < rows_prev; ++k) {
      std::copy(W + rows * k, W + rows * (k + 1), Wp.col(k));
      for (int j = 0; j < rows; ++j) WT.col(j)[k] = W[j + rows * k];
    }
  }
  ws.weights_id = parameter_id_;
}

std::unique_ptr<VectorField::Workspace> MlpField::NewBatchTapeWorkspace(int max_points,
                                                                        int num_slots) const {
  if (max_points < 1 || num_slots < 0) {
    throw std::invalid_argument("MlpField::NewBatchTapeWorkspace: max_points " +
                                std::to_string(max_points) + " and num_slots " +
                                std::to_string(num_slots) + " must be >= 1 and >= 0");
  }
  return std::make_unique<MlpBatchWorkspace>(layers_, max_points, num_slots);
}

void MlpField::EvaluateBatchForTape(int n, const double* s, double* v, double* DV, int slot,
                                    Workspace& workspace) const {
  auto& ws = static_cast<MlpBatchWorkspace&>(workspace);
  if (slot < 0 || slot >= static_cast<int>(ws.tape.size()) || n < 1 || n > ws.max_points) {
    throw std::invalid_argument("MlpField::EvaluateBatchForTape: slot " + std::to_string(slot) +
                                " or n " + std::to_string(n) + " outside the workspace (" +
                                std::to_string(ws.tape.size()) + " slots, " +
                                std::to_string(ws.max_points) + " states)");
  }
  const int d = Dim();
  const int L = NumLayers();
  const int w = 1 + d;  // columns per state
  const int cols = w * n;
  PrepareBatchWeights(ws);
  BatchRecord& r = ws.tape[slot];
  r.n = n;
  // a_0 = s, T_0 = I.
  Padded& A0 = r.A0;
  for (int p = 0; p < n; ++p) {
    for (int c = 0; c < w; ++c) {
      double* column = A0.col(w * p + c);
      for (int b = 0; b < d; ++b) column[b] = c == 0 ? s[d * p + b] : (b == c - 1 ? 1.0 : 0.0);
    }
  }
  for (int l = 1; l <= L; ++l) {
    const int rows = layers_[l], rows_prev = layers_[l - 1];
    const double* bias = theta_.data() + offsets_[l - 1] + rows * rows_prev;
    const Padded& Wp = ws.W[l - 1];
    const bool hidden = l < L;
    Padded& Z = hidden ? r.Zc[l] : ws.A[L];
    const Padded& A_prev = l > 1 ? ws.A[l - 1] : r.A0;
    BlockGemm(Wp.ld, cols, rows_prev, Wp.data.data(), Wp.ld, A_prev.data.data(), 1, A_prev.ld,
              Z.data.data(), Z.ld, false);
    for (int p = 0; p < n; ++p) {
      double* z = Z.col(w * p);
      for (int j = 0; j < rows; ++j) z[j] += bias[j];
    }
    if (!hidden) break;
    EluExp(Z.ld, n, w, Z.data.data(), r.E[l].data.data());
    EluForward(Z.ld, n, w, Z.data.data(), r.E[l].data.data(), ws.A[l].data.data(),
               ws.elu1[l].data.data(), ws.elu2[l].data.data());
  }
  const Padded& AL = ws.A[L];
  for (int p = 0; p < n; ++p) {
    for (int a = 0; a < d; ++a) v[d * p + a] = AL.col(w * p)[a];
    for (int b = 0; b < d; ++b)
      for (int a = 0; a < d; ++a) DV[d * d * p + a + d * b] = AL.col(w * p + 1 + b)[a];
  }
}

void MlpField::AccumulateAdjointBatchFromTape(int n, const double* v_bar, const double* DV_bar,
                                              double* s_bar, double* theta_bar, int slot,
                                              Workspace& workspace) const {
  auto& ws = static_cast<MlpBatchWorkspace&>(workspace);
  if (slot < 0 || slot >= static_cast<int>(ws.tape.size()) || n != ws.tape[slot].n) {
    throw std::invalid_argument(
        "MlpField::AccumulateAdjointBatchFromTape: slot " + std::to_string(slot) + " with n " +
        std::to_string(n) + " has no matching record (EvaluateBatchForTape first)");
  }
  const int d = Dim();
  const int L = NumLayers();
  const int w = 1 + d;
  const int cols = w * n;
  PrepareBatchWeights(ws);
  const BatchRecord& r = ws.tape[slot];
  // Layer L - 1's a, T, elu', elu'' for the first step down.
  if (L > 1) {
    EluForward(r.Zc[L - 1].ld, n, w, r.Zc[L - 1].data.data(), r.E[L - 1].data.data(),
               ws.A[L - 1].data.data(), ws.elu1[L - 1].data.data(), ws.elu2[L - 1].data.data());
  }
  Padded& AL_bar = ws.A_bar[L];
  for (int p = 0; p < n; ++p) {
    for (int a = 0; a < d; ++a) AL_bar.col(w * p)[a] = v_bar ? v_bar[d * p + a] : 0.0;
    for (int b = 0; b < d; ++b)
      for (int a = 0; a < d; ++a)
        AL_bar.col(w * p + 1 + b)[a] = DV_bar ? DV_bar[d * d * p + a + d * b] : 0.0;
  }
  for (int l = L; l >= 1; --l) {
    const int rows = layers_[l], rows_prev = layers_[l - 1];
    const Padded& A_bar = ws.A_bar[l];
    // The output layer is linear: [zbar | Zbar] = [abar | Tbar].
    const Padded* Z_bar = &A_bar;
    if (l < L) {
      Padded& Zb = ws.Z_bar[l];
      EluReverse(Zb.ld, n, w, A_bar.data.data(), r.Zc[l].data.data(), ws.elu1[l].data.data(),
                 ws.elu2[l].data.data(), Zb.data.data());
      // Layer l - 1's values for this step's Wbar_l and the next step's elu.
      if (l > 1) {
        EluForward(r.Zc[l - 1].ld, n, w, r.Zc[l - 1].data.data(), r.E[l - 1].data.data(),
                   ws.A[l - 1].data.data(), ws.elu1[l - 1].data.data(),
                   ws.elu2[l - 1].data.data());
      }
      Z_bar = &Zb;
    }
    // Wbar_l += [zbar | Zbar] [a_{l-1} | T_{l-1}]^T over the block's columns.
    const Padded& A_prev = l > 1 ? ws.A[l - 1] : r.A0;
    Padded& Wb = ws.W_bar[l - 1];
    BlockGemm(Wb.ld, rows_prev, cols, Z_bar->data.data(), Z_bar->ld, A_prev.data.data(),
              A_prev.ld, 1, Wb.data.data(), Wb.ld, false);
    double* W_bar = theta_bar + offsets_[l - 1];
    for (int k = 0; k < rows_prev; ++k) {
      const double* column = Wb.col(k);
      for (int j = 0; j < rows; ++j) W_bar[j + rows * k] += column[j];
    }
    double* b_bar = W_bar + rows * rows_prev;
    for (int p = 0; p < n; ++p) {
      const double* zb0 = Z_bar->col(w * p);
      for (int j = 0; j < rows; ++j) b_bar[j] += zb0[j];
    }
    const Padded& WT = ws.W_T[l - 1];
    if (l > 1) {
      Padded& A_bar_prev = ws.A_bar[l - 1];
      BlockGemm(WT.ld, cols, rows, WT.data.data(), WT.ld, Z_bar->data.data(), 1, Z_bar->ld,
                A_bar_prev.data.data(), A_bar_prev.ld, false);
    } else if (s_bar) {
      // a_0 = s and T_0 = I is constant: only the value columns carry the
      // state adjoint.
      Padded& sb = ws.s_bar;
      BlockGemm(WT.ld, n, rows, WT.data.data(), WT.ld, Z_bar->data.data(), 1, w * Z_bar->ld,
                sb.data.data(), sb.ld, false);
      for (int p = 0; p < n; ++p)
        for (int a = 0; a < d; ++a) s_bar[d * p + a] += sb.col(p)[a];
    }
  }
}

}  // namespace diffeoflow
