// MlpField's batched tape (see mlp_field.hpp, "Batched tape").
#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "problems/block_gemm.hpp"
#include "problems/fast_exp.hpp"
#include "problems/mlp_field.hpp"

namespace diffeoflow {
namespace {

// Column-major storage with its row count padded for BlockGemm; the padding
// rows stay zero, so that they never feed a NaN or stale value into a product.
struct Padded {
  Padded() = default;
  Padded(int rows, int cols) : rows(rows), ld(PadRows(rows)), data(static_cast<size_t>(ld) * cols, 0.0) {}
  double* col(int c) { return data.data() + static_cast<size_t>(ld) * c; }
  const double* col(int c) const { return data.data() + static_cast<size_t>(ld) * c; }
  int rows = 0, ld = 0;
  std::vector<double> data;
};

// Layer l's forward intermediates for n states: A (n_l x (1 + d) n), the
// pre-activations Zc and elu', elu'' (n_l x n) of a hidden layer.
struct BatchRecord {
  int n = 0;  // states recorded; 0: never written
  std::vector<Padded> A, Zc, elu1, elu2;
};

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
      for (int l = 0; l <= L; ++l) {
        r.A.emplace_back(layers[l], cols);
        const bool hidden = l > 0 && l < L;
        r.Zc.emplace_back(hidden ? layers[l] : 0, hidden ? cols : 0);
        r.elu1.emplace_back(hidden ? layers[l] : 0, hidden ? max_points : 0);
        r.elu2.emplace_back(hidden ? layers[l] : 0, hidden ? max_points : 0);
      }
    }
    for (int l = 0; l <= L; ++l) {
      A_bar.emplace_back(layers[l], cols);
      Z_bar.emplace_back(layers[l], cols);
      if (l > 0) {
        W.emplace_back(layers[l], layers[l - 1]);
        W_T.emplace_back(layers[l - 1], layers[l]);
        W_bar.emplace_back(layers[l], layers[l - 1]);
      }
    }
    exp_buffer.resize(static_cast<size_t>(PadRows(*std::max_element(layers.begin(), layers.end()))) *
                      max_points);
    s_bar = Padded(d, max_points);
  }
  int max_points;
  std::vector<BatchRecord> tape;
  // Reverse-sweep scratch per layer; W_l and W_l^T padded (index l - 1),
  // copied from theta at each call, which costs O(P) against the O(n P)
  // products.
  std::vector<Padded> A_bar, Z_bar, W, W_T, W_bar;
  std::vector<double> exp_buffer;
  Padded s_bar;
};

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
  BatchRecord& r = ws.tape[slot];
  r.n = n;
  // a_0 = s, T_0 = I.
  Padded& A0 = r.A[0];
  for (int p = 0; p < n; ++p) {
    for (int c = 0; c < w; ++c) {
      double* column = A0.col(w * p + c);
      for (int b = 0; b < d; ++b) column[b] = c == 0 ? s[d * p + b] : (b == c - 1 ? 1.0 : 0.0);
    }
  }
  for (int l = 1; l <= L; ++l) {
    const int rows = layers_[l], rows_prev = layers_[l - 1];
    const double* W = theta_.data() + offsets_[l - 1];
    const double* bias = W + rows * rows_prev;
    Padded& Wp = ws.W[l - 1];
    for (int k = 0; k < rows_prev; ++k) std::copy(W + rows * k, W + rows * (k + 1), Wp.col(k));
    const bool hidden = l < L;
    Padded& Z = hidden ? r.Zc[l] : r.A[l];
    const Padded& A_prev = r.A[l - 1];
    BlockGemm(Wp.ld, cols, rows_prev, Wp.data.data(), Wp.ld, A_prev.data.data(), 1, A_prev.ld,
              Z.data.data(), Z.ld, false);
    for (int p = 0; p < n; ++p) {
      double* z = Z.col(w * p);
      for (int j = 0; j < rows; ++j) z[j] += bias[j];
    }
    if (!hidden) break;
    // elu(z) = exp(min(z, 0)) - 1 for z <= 0: one vectorised exp over the
    // block (the exp of a positive z is never used).
    const int ld = Z.ld;
    double* e = ws.exp_buffer.data();
    for (int p = 0; p < n; ++p) {
      const double* z = Z.col(w * p);
      for (int j = 0; j < ld; ++j) e[ld * p + j] = std::min(z[j], 0.0);
    }
    FastExp(e, e, ld * n);
    Padded& A = r.A[l];
    for (int p = 0; p < n; ++p) {
      double* e1 = r.elu1[l].col(p);
      double* e2 = r.elu2[l].col(p);
      const double* ep = e + ld * p;
      const double* z = Z.col(w * p);
      double* a = A.col(w * p);
      for (int j = 0; j < ld; ++j) {
        const bool positive = z[j] > 0.0;
        a[j] = positive ? z[j] : ep[j] - 1.0;
        e1[j] = positive ? 1.0 : ep[j];
        e2[j] = positive ? 0.0 : ep[j];
      }
      for (int c = 1; c < w; ++c) {
        const double* zc = Z.col(w * p + c);
        double* ac = A.col(w * p + c);
        for (int j = 0; j < ld; ++j) ac[j] = e1[j] * zc[j];
      }
    }
  }
  const Padded& AL = r.A[L];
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
  const BatchRecord& r = ws.tape[slot];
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
      const Padded& Zc = r.Zc[l];
      const int ld = Zb.ld;
      for (int p = 0; p < n; ++p) {
        const double* e1 = r.elu1[l].col(p);
        const double* e2 = r.elu2[l].col(p);
        double* zb0 = Zb.col(w * p);
        const double* ab0 = A_bar.col(w * p);
        for (int j = 0; j < ld; ++j) zb0[j] = 0.0;
        // Curvature sum over c = 1..d in the per-state order.
        for (int c = 1; c < w; ++c) {
          const double* ab = A_bar.col(w * p + c);
          const double* zc = Zc.col(w * p + c);
          double* zb = Zb.col(w * p + c);
          for (int j = 0; j < ld; ++j) {
            zb0[j] += ab[j] * zc[j];
            zb[j] = e1[j] * ab[j];
          }
        }
        for (int j = 0; j < ld; ++j) zb0[j] = e1[j] * ab0[j] + e2[j] * zb0[j];
      }
      Z_bar = &Zb;
    }
    // Wbar_l += [zbar | Zbar] [a_{l-1} | T_{l-1}]^T over the block's columns.
    const Padded& A_prev = r.A[l - 1];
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
    const double* W = theta_.data() + offsets_[l - 1];
    Padded& WT = ws.W_T[l - 1];
    for (int k = 0; k < rows_prev; ++k)
      for (int j = 0; j < rows; ++j) WT.col(j)[k] = W[j + rows * k];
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
