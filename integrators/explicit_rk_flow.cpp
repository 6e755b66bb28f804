#include "integrators/explicit_rk_flow.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <utility>

#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"

namespace diffeoflow {
namespace {

// Parameter columns per block of the sensitivity stage update: 64 columns of
// d*d = 4 rows are 2 kB per buffer, so the ~8 buffers a block touches stay in
// L1 while the full d x P / d*d x P workspaces live in L2.
constexpr int kColumnBlock = 64;

// Points staged together before their sensitivity rows are written out.
constexpr int kOutputBlock = 8;

// Points per adjoint wave: chunk gradients of one wave are kept side by side
// (P x kWaveChunks doubles) and summed in chunk order before the next wave.
constexpr int kWaveChunks = 64;

// d = 2 and 3 get fixed-size kernels (the 2 x 2 and 4 x 4 products unroll);
// other dimensions run the same code with dynamic sizes.
template <typename Body>
void DispatchDim(int d, Body&& body) {
  if (d == 2) {
    body(std::integral_constant<int, 2>{});
  } else if (d == 3) {
    body(std::integral_constant<int, 3>{});
  } else {
    body(std::integral_constant<int, Eigen::Dynamic>{});
  }
}

template <int D>
struct Types {
  static constexpr int DD = D == Eigen::Dynamic ? Eigen::Dynamic : D * D;
  using Vec = Eigen::Matrix<double, D, 1>;
  using Mat = Eigen::Matrix<double, D, D>;
  using VecDD = Eigen::Matrix<double, DD, 1>;
  using MatDDxD = Eigen::Matrix<double, DD, D>;
  using MatDDxDD = Eigen::Matrix<double, DD, DD>;
  using MatDxP = Eigen::Matrix<double, D, Eigen::Dynamic>;
  using MatDDxP = Eigen::Matrix<double, DD, Eigen::Dynamic>;
};

}  // namespace

bool ExplicitRkFlow::Options::IsValid(std::string* error) const {
  std::ostringstream message;
  if (scheme != RkScheme::kEuler && scheme != RkScheme::kRk4) {
    message << "scheme: unknown value " << static_cast<int>(scheme);
  } else if (steps < 1) {
    message << "steps must be >= 1, got " << steps;
  } else if (!std::isfinite(horizon)) {
    message << "horizon must be finite, got " << horizon;
  } else if (num_threads < 1) {
    message << "num_threads must be >= 1, got " << num_threads;
  } else if (newton_max_iterations < 1) {
    message << "newton_max_iterations must be >= 1, got " << newton_max_iterations;
  } else if (!(newton_tolerance > 0.0)) {
    message << "newton_tolerance must be > 0, got " << newton_tolerance;
  } else if (batch_points < 0) {
    message << "batch_points must be >= 0, got " << batch_points;
  } else {
    return true;
  }
  if (error) *error = message.str();
  return false;
}

RkTableau TableauOf(RkScheme scheme) {
  RkTableau tableau;
  if (scheme == RkScheme::kEuler) {
    tableau.num_stages = 1;
    tableau.b[0] = 1.0;
  } else {
    tableau.num_stages = 4;
    const double a[4] = {0.0, 0.5, 0.5, 1.0};
    const double b[4] = {1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0};
    std::copy(a, a + 4, tableau.a);
    std::copy(b, b + 4, tableau.b);
  }
  return tableau;
}

ExplicitRkFlow::ExplicitRkFlow(const Options& options) : options_(options) {
  std::string error;
  if (!options_.IsValid(&error)) throw InputError("ExplicitRkFlow options: " + error);
  tableau_ = TableauOf(options_.scheme);
}

ExplicitRkFlow ExplicitRkFlow::Backward() const {
  Options options = options_;
  options.horizon = -options_.horizon;
  return ExplicitRkFlow(options);
}

ExplicitRkFlow::PointWorkspace::PointWorkspace(const VectorField& field, int num_stages_total,
                                               bool parameter_sensitivities,
                                               bool parameter_jacobian)
    : d(field.Dim()),
      P(field.NumParameters()),
      has_dz(parameter_sensitivities || parameter_jacobian),
      has_dJ(parameter_jacobian),
      // One tape slot per stage: any workspace can run the adjoint's sweeps.
      field_workspace(field.NewTapeWorkspace(num_stages_total)) {
  const int dd = d * d;
  y.resize(d);
  y_next.resize(d);
  s.resize(d);
  k.resize(d);
  v.resize(d);
  Y.resize(d, d);
  Y_next.resize(d, d);
  S.resize(d, d);
  K.resize(d, d);
  DV.resize(d, d);
  D2V.resize(d, dd);
  M.resize(dd, d);
  if (has_dz) {
    dy.resize(d, P);
    dy_next.resize(d, P);
    dk.resize(d, P);
    dV_dtheta.resize(d, P);
    ds.resize(d, kColumnBlock);
  }
  if (has_dJ) {
    dY.resize(dd, P);
    dY_next.resize(dd, P);
    dK.resize(dd, P);
    dDV_dtheta.resize(dd, P);
    dS.resize(dd, kColumnBlock);
  }
  stage_s.resize(d, num_stages_total);
  stage_S.resize(dd, num_stages_total);
  stage_DV.resize(dd, num_stages_total);
  y_bar.resize(d);
  y_bar_out.resize(d);
  s_bar.resize(d);
  s_bar_next.resize(d);
  k_bar.resize(d);
  residual.resize(d);
  step.resize(d);
  Y_bar.resize(d, d);
  Y_bar_out.resize(d, d);
  S_bar.resize(d, d);
  S_bar_next.resize(d, d);
  K_bar.resize(d, d);
  DV_bar.resize(d, d);
  point_z_bar.resize(d);
  point_J_bar.resize(d, d);
  lu = Eigen::PartialPivLU<Eigen::MatrixXd>(d);
}

ExplicitRkFlow::PointWorkspace ExplicitRkFlow::NewPointWorkspace(
    const VectorField& field, bool parameter_sensitivities, bool parameter_jacobian) const {
  return PointWorkspace(field, options_.steps * tableau_.num_stages, parameter_sensitivities,
                        parameter_jacobian);
}

namespace {

class RkPointEvaluator final : public Flow::PointEvaluator {
 public:
  RkPointEvaluator(const ExplicitRkFlow& flow, const VectorField& field)
      : flow_(flow), field_(field), workspace_(flow.NewPointWorkspace(field)) {}

  void Evaluate(const double* x, double* z, double* J) override {
    flow_.EvaluatePoint(field_, x, z, J, workspace_);
  }

 private:
  const ExplicitRkFlow& flow_;
  const VectorField& field_;
  ExplicitRkFlow::PointWorkspace workspace_;
};

}  // namespace

std::unique_ptr<Flow::PointEvaluator> ExplicitRkFlow::NewPointEvaluator(
    const VectorField& field) const {
  return std::make_unique<RkPointEvaluator>(*this, field);
}

void ExplicitRkFlow::CheckWorkspace(const VectorField& field, const PointWorkspace& ws) const {
  if (ws.d != field.Dim() || ws.P != field.NumParameters() ||
      ws.stage_s.cols() < options_.steps * tableau_.num_stages) {
    throw std::invalid_argument(
        "ExplicitRkFlow: workspace was made for another field or a shorter scheme");
  }
}

template <int D>
void ExplicitRkFlow::ForwardSweep(const VectorField& field, const double* x, double h,
                                  bool want_J, bool want_dz, bool want_dJ, bool record,
                                  PointWorkspace& ws) const {
  using T = Types<D>;
  const int d = ws.d, dd = d * d, P = ws.P;
  const int num_stages = tableau_.num_stages;
  VectorField::Workspace& fws = *ws.field_workspace;

  ws.y = Eigen::Map<const Eigen::VectorXd>(x, d);
  if (want_J) ws.Y.setIdentity();
  if (want_dz) ws.dy.setZero();
  if (want_dJ) ws.dY.setZero();

  for (int n = 0; n < options_.steps; ++n) {
    Eigen::Map<const typename T::Vec> y(ws.y.data(), d);
    Eigen::Map<typename T::Vec> y_next(ws.y_next.data(), d);
    Eigen::Map<const typename T::Mat> Y(ws.Y.data(), d, d);
    Eigen::Map<typename T::Mat> Y_next(ws.Y_next.data(), d, d);
    Eigen::Map<typename T::Vec> s(ws.s.data(), d);
    Eigen::Map<typename T::Vec> k(ws.k.data(), d);
    Eigen::Map<typename T::Mat> S(ws.S.data(), d, d);
    Eigen::Map<typename T::Mat> K(ws.K.data(), d, d);
    Eigen::Map<const typename T::Mat> DV(ws.DV.data(), d, d);

    for (int i = 0; i < num_stages; ++i) {
      const double ah = tableau_.a[i] * h;
      const double bh = tableau_.b[i] * h;
      // s and S read the previous stage's k and K before they are overwritten.
      if (i == 0) {
        s = y;
        if (want_J) S = Y;
      } else {
        s = y + ah * k;
        if (want_J) S = Y + ah * K;
      }
      const bool need_DV = want_J || want_dz || record;
      // The adjoint's record needs no D2V: the backward pass asks the field
      // for the state adjoint directly (VectorField::AccumulateAdjoint).
      const int col = n * num_stages + i;
      if (record) {
        // The field's tape slot col keeps its intermediates for the reverse pass.
        field.EvaluateForTape(s.data(), k.data(), ws.DV.data(), col, fws);
      } else {
        field.Evaluate(s.data(), k.data(), need_DV ? ws.DV.data() : nullptr,
                       want_dJ ? ws.D2V.data() : nullptr, fws);
      }
      if (record) {
        ws.stage_s.col(col) = s;
        ws.stage_DV.col(col) = Eigen::Map<const Eigen::VectorXd>(ws.DV.data(), dd);
        if (want_J) ws.stage_S.col(col) = Eigen::Map<const Eigen::VectorXd>(ws.S.data(), dd);
      }
      if (i == 0) {
        y_next = y + bh * k;
      } else {
        y_next += bh * k;
      }
      if (want_J) {
        K = DV.lazyProduct(S);
        if (i == 0) {
          Y_next = Y + bh * K;
        } else {
          Y_next += bh * K;
        }
      }
      if (!want_dz) continue;

      field.ParameterJacobian(s.data(), ws.dV_dtheta.data(),
                              want_dJ ? ws.dDV_dtheta.data() : nullptr, fws);
      if (want_dJ) {
        // M_e(a, c) = sum_b D2V(a,b,c) S(b,e): column c of M_e is D2V_c S(:,e).
        for (int e = 0; e < d; ++e) {
          Eigen::Map<typename T::Mat> M_e(ws.M.data() + dd * e, d, d);
          for (int c = 0; c < d; ++c) {
            Eigen::Map<const typename T::Mat> D2V_c(ws.D2V.data() + dd * c, d, d);
            M_e.col(c) = D2V_c.lazyProduct(S.col(e));
          }
        }
      }
      // At the first stage of the first step dy = 0, dY = 0 and S = I, so
      // dk = dV/dtheta and dK = dDV/dtheta exactly.
      const bool first = n == 0 && i == 0;
      for (int c0 = 0; c0 < P; c0 += kColumnBlock) {
        const int nc = std::min(kColumnBlock, P - c0);
        Eigen::Map<typename T::MatDxP> dk(ws.dk.data() + d * c0, d, nc);
        Eigen::Map<const typename T::MatDxP> dV(ws.dV_dtheta.data() + d * c0, d, nc);
        Eigen::Map<const typename T::MatDxP> dy(ws.dy.data() + d * c0, d, nc);
        Eigen::Map<typename T::MatDxP> dy_next(ws.dy_next.data() + d * c0, d, nc);
        // At stage 1, ds = dy and dS = dY: read them in place.
        if (i > 0) {
          Eigen::Map<typename T::MatDxP>(ws.ds.data(), d, nc) = dy + ah * dk;
        }
        Eigen::Map<const typename T::MatDxP> ds(i > 0 ? ws.ds.data() : dy.data(), d, nc);
        if (want_dJ) {
          Eigen::Map<typename T::MatDDxP> dK(ws.dK.data() + dd * c0, dd, nc);
          Eigen::Map<const typename T::MatDDxP> dDV(ws.dDV_dtheta.data() + dd * c0, dd, nc);
          Eigen::Map<const typename T::MatDDxP> dY(ws.dY.data() + dd * c0, dd, nc);
          Eigen::Map<typename T::MatDDxP> dY_next(ws.dY_next.data() + dd * c0, dd, nc);
          if (first) {
            dK = dDV;
          } else {
            if (i > 0) {
              Eigen::Map<typename T::MatDDxP>(ws.dS.data(), dd, nc) = dY + ah * dK;
            }
            const double* dS = i > 0 ? ws.dS.data() : dY.data();
            // Rows a + d*e of a (d*d) x nc block, e fixed: a d x nc view.
            using Rows = Eigen::Map<typename T::MatDxP, 0, Eigen::OuterStride<T::DD>>;
            using ConstRows = Eigen::Map<const typename T::MatDxP, 0, Eigen::OuterStride<T::DD>>;
            const Eigen::OuterStride<T::DD> stride(dd);
            // Column e of dK_p = dDV_p S(:,e) + DV dS_p(:,e) + M_e ds_p,
            // the kron(S^T, I) / kron(I, DV) products without their zeros.
            for (int e = 0; e < d; ++e) {
              Rows dK_e(dK.data() + d * e, d, nc, stride);
              ConstRows dS_e(dS + d * e, d, nc, stride);
              Eigen::Map<const typename T::Mat> M_e(ws.M.data() + dd * e, d, d);
              ConstRows A0(dDV.data(), d, nc, stride);
              if constexpr (D == 2) {
                ConstRows A1(dDV.data() + 2, d, nc, stride);
                dK_e = S(0, e) * A0 + S(1, e) * A1 + DV.lazyProduct(dS_e) + M_e.lazyProduct(ds);
              } else {
                dK_e = S(0, e) * A0 + DV.lazyProduct(dS_e) + M_e.lazyProduct(ds);
                for (int b = 1; b < d; ++b) {
                  dK_e += S(b, e) * ConstRows(dDV.data() + d * b, d, nc, stride);
                }
              }
            }
          }
          if (i == 0) {
            dY_next = dY + bh * dK;
          } else {
            dY_next += bh * dK;
          }
        }
        if (first) {
          dk = dV;
        } else {
          dk = dV + DV.lazyProduct(ds);
        }
        if (i == 0) {
          dy_next = dy + bh * dk;
        } else {
          dy_next += bh * dk;
        }
      }
    }
    // Swapping Eigen matrices exchanges pointers: no copy, no allocation.
    ws.y.swap(ws.y_next);
    if (want_J) ws.Y.swap(ws.Y_next);
    if (want_dz) ws.dy.swap(ws.dy_next);
    if (want_dJ) ws.dY.swap(ws.dY_next);
  }
}

template <int D>
void ExplicitRkFlow::ReverseSweep(const VectorField& field, const double* z_bar,
                                  const double* J_bar, double* theta_bar,
                                  PointWorkspace& ws) const {
  using T = Types<D>;
  const int d = ws.d;
  const int num_stages = tableau_.num_stages;
  const double h = StepSize();
  VectorField::Workspace& fws = *ws.field_workspace;
  const bool with_J = J_bar != nullptr;

  Eigen::Map<typename T::Vec> y_bar(ws.y_bar.data(), d);
  Eigen::Map<typename T::Vec> y_bar_out(ws.y_bar_out.data(), d);
  Eigen::Map<typename T::Vec> s_bar(ws.s_bar.data(), d);
  Eigen::Map<typename T::Vec> s_bar_next(ws.s_bar_next.data(), d);
  Eigen::Map<typename T::Vec> k_bar(ws.k_bar.data(), d);
  Eigen::Map<typename T::Mat> Y_bar(ws.Y_bar.data(), d, d);
  Eigen::Map<typename T::Mat> Y_bar_out(ws.Y_bar_out.data(), d, d);
  Eigen::Map<typename T::Mat> S_bar(ws.S_bar.data(), d, d);
  Eigen::Map<typename T::Mat> S_bar_next(ws.S_bar_next.data(), d, d);
  Eigen::Map<typename T::Mat> K_bar(ws.K_bar.data(), d, d);
  Eigen::Map<typename T::Mat> DV_bar(ws.DV_bar.data(), d, d);

  y_bar_out = Eigen::Map<const typename T::Vec>(z_bar, d);
  if (with_J) Y_bar_out = Eigen::Map<const typename T::Mat>(J_bar, d, d);

  for (int n = options_.steps - 1; n >= 0; --n) {
    y_bar = y_bar_out;
    if (with_J) Y_bar = Y_bar_out;
    for (int i = num_stages - 1; i >= 0; --i) {
      const int col = n * num_stages + i;
      const double bh = tableau_.b[i] * h;
      // s_{i+1} = y + a_{i+1} h k_i feeds k_i's cotangent (none after the last stage).
      const double ah_next = i + 1 < num_stages ? tableau_.a[i + 1] * h : 0.0;
      k_bar = bh * y_bar_out;
      if (i + 1 < num_stages) k_bar += ah_next * s_bar_next;
      if (with_J) {
        Eigen::Map<const typename T::Mat> DV(ws.stage_DV.col(col).data(), d, d);
        Eigen::Map<const typename T::Mat> S(ws.stage_S.col(col).data(), d, d);
        K_bar = bh * Y_bar_out;
        if (i + 1 < num_stages) K_bar += ah_next * S_bar_next;
        DV_bar = K_bar.lazyProduct(S.transpose());
        S_bar = DV.transpose().lazyProduct(K_bar);
        Y_bar += S_bar;
        S_bar_next = S_bar;
      }
      // s_bar = DV^T k_bar + sum_ab DV_bar(a,b) D2V(a,b,:), with theta_bar.
      s_bar.setZero();
      field.AccumulateAdjointFromTape(ws.stage_s.col(col).data(), ws.k_bar.data(),
                                      with_J ? ws.DV_bar.data() : nullptr, ws.s_bar.data(),
                                      theta_bar, col, fws);
      y_bar += s_bar;
      s_bar_next = s_bar;
    }
    y_bar_out = y_bar;
    if (with_J) Y_bar_out = Y_bar;
  }
}

template <int D>
bool ExplicitRkFlow::InverseImpl(const VectorField& field, const double* z, double* x,
                                 PointWorkspace& ws, InverseSummary* summary) const {
  const int d = ws.d;
  const double h = StepSize();
  Eigen::Map<const Eigen::VectorXd> z_map(z, d);
  Eigen::Map<Eigen::VectorXd> x_map(x, d);
  // The backward scheme inverts d_h up to O(h^p): a guess inside Newton's
  // basin for any field the forward scheme resolves.
  ForwardSweep<D>(field, z, -h, false, false, false, false, ws);
  x_map = ws.y;
  const double tolerance = options_.newton_tolerance * std::max(1.0, z_map.cwiseAbs().maxCoeff());
  InverseSummary result;
  for (int iteration = 0;; ++iteration) {
    ForwardSweep<D>(field, x, h, true, false, false, false, ws);
    ws.residual = ws.y - z_map;
    result.iterations = iteration;
    result.residual = ws.residual.cwiseAbs().maxCoeff();
    if (!std::isfinite(result.residual)) break;
    if (result.residual <= tolerance) {
      result.converged = true;
      break;
    }
    if (iteration == options_.newton_max_iterations) break;
    ws.lu.compute(ws.Y);
    ws.step = ws.lu.solve(ws.residual);
    if (!ws.step.allFinite()) break;
    x_map -= ws.step;
  }
  if (summary) *summary = result;
  return result.converged;
}

void ExplicitRkFlow::Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                              const FlowRequest& request, FlowOutputs* outputs) const {
  const int d = field.Dim(), dd = d * d, P = field.NumParameters();
  const int N = static_cast<int>(x.cols());
  if (x.rows() != d) {
    throw std::invalid_argument("ExplicitRkFlow::Evaluate: x has " + std::to_string(x.rows()) +
                                " rows, the field has dimension " + std::to_string(d));
  }
  const bool want_J = request.jacobian;
  const bool want_dz = request.parameter_sensitivities;
  const bool want_dJ = want_dz && want_J && request.jacobian_sensitivities;
  outputs->z.resize(d, N);
  outputs->J.resize(want_J ? dd : 0, want_J ? N : 0);
  outputs->dz_dtheta.resize(want_dz ? d * N : 0, want_dz ? P : 0);
  outputs->dJ_dtheta.resize(want_dJ ? dd * N : 0, want_dJ ? P : 0);
  const double h = StepSize();

  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ParallelFor(N, options_.num_threads, [&](int begin, int end, int) {
      PointWorkspace ws(field, options_.steps * tableau_.num_stages, want_dz, want_dJ);
      // The sensitivity outputs are point-major within each parameter
      // column (column stride d*d*N): one point alone writes d*d doubles per
      // column, one page per column. Staging kOutputBlock points first makes
      // each column write contiguous and cuts the TLB misses by that factor.
      Eigen::MatrixXd dz_block(want_dz ? d * kOutputBlock : 0, want_dz ? P : 0);
      Eigen::MatrixXd dJ_block(want_dJ ? dd * kOutputBlock : 0, want_dJ ? P : 0);
      for (int i0 = begin; i0 < end; i0 += kOutputBlock) {
        const int nb = std::min(kOutputBlock, end - i0);
        for (int j = 0; j < nb; ++j) {
          const int i = i0 + j;
          ForwardSweep<D>(field, x.col(i).data(), h, want_J, want_dz, want_dJ, false, ws);
          outputs->z.col(i) = ws.y;
          if (want_J) outputs->J.col(i) = Eigen::Map<const Eigen::VectorXd>(ws.Y.data(), dd);
          if (want_dz) dz_block.middleRows(d * j, d) = ws.dy;
          if (want_dJ) dJ_block.middleRows(dd * j, dd) = ws.dY;
        }
        if (want_dz) {
          outputs->dz_dtheta.middleRows(static_cast<Eigen::Index>(d) * i0, d * nb) =
              dz_block.topRows(d * nb);
        }
        if (want_dJ) {
          outputs->dJ_dtheta.middleRows(static_cast<Eigen::Index>(dd) * i0, dd * nb) =
              dJ_block.topRows(dd * nb);
        }
      }
    });
  });
}

void ExplicitRkFlow::EvaluatePoint(const VectorField& field, const double* x, double* z,
                                   double* J, PointWorkspace& ws) const {
  CheckWorkspace(field, ws);
  const int d = ws.d;
  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ForwardSweep<D>(field, x, StepSize(), J != nullptr, false, false, false, ws);
  });
  std::copy(ws.y.data(), ws.y.data() + d, z);
  if (J) std::copy(ws.Y.data(), ws.Y.data() + d * d, J);
}

void ExplicitRkFlow::EvaluatePointSensitivities(const VectorField& field, const double* x,
                                                double* z, double* J, double* dz_dtheta,
                                                double* dJ_dtheta, PointWorkspace& ws) const {
  CheckWorkspace(field, ws);
  if (!ws.has_dz || (dJ_dtheta && (!ws.has_dJ || !J))) {
    throw std::invalid_argument(
        "ExplicitRkFlow::EvaluatePointSensitivities: workspace lacks sensitivity buffers, or "
        "dJ_dtheta requested without J");
  }
  const int d = ws.d, P = ws.P;
  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ForwardSweep<D>(field, x, StepSize(), J != nullptr, true, dJ_dtheta != nullptr, false, ws);
  });
  std::copy(ws.y.data(), ws.y.data() + d, z);
  if (J) std::copy(ws.Y.data(), ws.Y.data() + d * d, J);
  std::copy(ws.dy.data(), ws.dy.data() + static_cast<Eigen::Index>(d) * P, dz_dtheta);
  if (dJ_dtheta) {
    std::copy(ws.dY.data(), ws.dY.data() + static_cast<Eigen::Index>(d) * d * P, dJ_dtheta);
  }
}

bool ExplicitRkFlow::InversePoint(const VectorField& field, const double* z, double* x,
                                  PointWorkspace& ws, InverseSummary* summary) const {
  CheckWorkspace(field, ws);
  bool converged = false;
  DispatchDim(ws.d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    converged = InverseImpl<D>(field, z, x, ws, summary);
  });
  return converged;
}

Eigen::MatrixXd ExplicitRkFlow::Inverse(const VectorField& field,
                                        const Eigen::Ref<const Eigen::MatrixXd>& z) const {
  Eigen::MatrixXd x;
  Inverse(field, z, &x, nullptr);
  return x;
}

void ExplicitRkFlow::Inverse(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& z,
                             Eigen::MatrixXd* x, std::vector<InverseSummary>* summaries) const {
  const int d = field.Dim();
  const int N = static_cast<int>(z.cols());
  if (z.rows() != d) {
    throw std::invalid_argument("ExplicitRkFlow::Inverse: z has " + std::to_string(z.rows()) +
                                " rows, the field has dimension " + std::to_string(d));
  }
  x->resize(d, N);
  std::vector<InverseSummary> local;
  std::vector<InverseSummary>& results = summaries ? *summaries : local;
  results.assign(N, InverseSummary{});
  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ParallelFor(N, options_.num_threads, [&](int begin, int end, int) {
      PointWorkspace ws(field, options_.steps * tableau_.num_stages, false, false);
      for (int i = begin; i < end; ++i) {
        InverseImpl<D>(field, z.col(i).data(), x->col(i).data(), ws, &results[i]);
      }
    });
  });
  if (summaries) return;
  for (int i = 0; i < N; ++i) {
    if (!results[i].converged) {
      std::ostringstream message;
      message << "ExplicitRkFlow::Inverse: Newton did not converge at point " << i << " after "
              << results[i].iterations << " iterations (residual " << results[i].residual
              << ", tolerance " << options_.newton_tolerance << " relative)";
      throw NumericalError(message.str());
    }
  }
}

template <typename PointBody>
bool ExplicitRkFlow::ChunkedAdjoint(const VectorField& field, int num_points,
                                    Eigen::VectorXd* theta_bar, PointBody&& point) const {
  const int P = field.NumParameters();
  const int N = num_points;
  theta_bar->setZero(P);
  const int num_chunks = (N + kAdjointChunk - 1) / kAdjointChunk;
  const int threads = std::max(1, std::min(options_.num_threads, std::min(num_chunks, kWaveChunks)));
  // Workspaces outlive the waves: one per thread, made on first use.
  std::vector<std::unique_ptr<PointWorkspace>> workspaces(threads);
  Eigen::MatrixXd chunk_gradients(P, std::min(num_chunks, kWaveChunks));
  std::atomic<bool> failed{false};
  for (int wave = 0; wave < num_chunks && !failed; wave += kWaveChunks) {
    const int wave_chunks = std::min(kWaveChunks, num_chunks - wave);
    chunk_gradients.leftCols(wave_chunks).setZero();
    ParallelFor(wave_chunks, threads, [&](int begin, int end, int t) {
      if (!workspaces[t]) {
        workspaces[t].reset(
            new PointWorkspace(field, options_.steps * tableau_.num_stages, false, false));
      }
      PointWorkspace& ws = *workspaces[t];
      for (int c = begin; c < end; ++c) {
        const int first = (wave + c) * kAdjointChunk;
        const int last = std::min(N, first + kAdjointChunk);
        for (int i = first; i < last; ++i) {
          if (failed.load(std::memory_order_relaxed)) return;
          if (!point(t, i, ws, chunk_gradients.col(c).data())) {
            failed = true;
            return;
          }
        }
      }
    });
    // Chunk order, independent of the thread count: bit-identical sums.
    for (int c = 0; c < wave_chunks; ++c) *theta_bar += chunk_gradients.col(c);
  }
  return !failed;
}

class ExplicitRkFlow::BlockWorkspace {
 public:
  BlockWorkspace(const BatchedTapeField& batched, int d, int block, int num_stages_total)
      : d(d), B(block), field_workspace(batched.NewBatchTapeWorkspace(block, num_stages_total)) {
    const int dd = d * d;
    for (Eigen::MatrixXd* m : {&y, &y_next, &k, &y_bar, &y_bar_out, &s_bar, &s_bar_next, &k_bar,
                               &z_bar}) {
      m->setZero(d, B);
    }
    for (Eigen::MatrixXd* m : {&Y, &Y_next, &K, &Y_bar, &Y_bar_out, &S_bar, &S_bar_next, &K_bar,
                               &DV_bar, &J_bar}) {
      m->setZero(dd, B);
    }
    stage_s.setZero(d, static_cast<Eigen::Index>(B) * num_stages_total);
    stage_S.setZero(dd, static_cast<Eigen::Index>(B) * num_stages_total);
    stage_DV.setZero(dd, static_cast<Eigen::Index>(B) * num_stages_total);
  }
  int d, B;
  std::unique_ptr<VectorField::Workspace> field_workspace;
  // One column per point of the block (J-like quantities: d x d per column).
  Eigen::MatrixXd y, y_next, k, Y, Y_next, K;
  // Adjoint record: stage col's block occupies columns [col B, col B + B).
  Eigen::MatrixXd stage_s, stage_S, stage_DV;
  Eigen::MatrixXd y_bar, y_bar_out, s_bar, s_bar_next, k_bar;
  Eigen::MatrixXd Y_bar, Y_bar_out, S_bar, S_bar_next, K_bar, DV_bar;
  Eigen::MatrixXd z_bar, J_bar;  // the block's cotangents
};

bool ExplicitRkFlow::UsesBatchedAdjoint(const VectorField& field) const {
  return options_.batch_points > 0 && field.Batched() != nullptr;
}

template <int D>
void ExplicitRkFlow::BlockForward(const BatchedTapeField& batched,
                                  const Eigen::Ref<const Eigen::MatrixXd>& x, int first, int nb,
                                  bool with_J, BlockWorkspace& ws) const {
  using T = Types<D>;
  const int d = ws.d, B = ws.B;
  const int num_stages = tableau_.num_stages;
  const double h = StepSize();
  VectorField::Workspace& fws = *ws.field_workspace;
  ws.y.leftCols(nb) = x.middleCols(first, nb);
  if (with_J) {
    for (int p = 0; p < nb; ++p) Eigen::Map<typename T::Mat>(ws.Y.col(p).data(), d, d).setIdentity();
  }
  for (int n = 0; n < options_.steps; ++n) {
    auto y = ws.y.leftCols(nb);
    auto y_next = ws.y_next.leftCols(nb);
    auto k = ws.k.leftCols(nb);
    auto Y = ws.Y.leftCols(nb);
    auto Y_next = ws.Y_next.leftCols(nb);
    auto K = ws.K.leftCols(nb);
    for (int i = 0; i < num_stages; ++i) {
      const double ah = tableau_.a[i] * h;
      const double bh = tableau_.b[i] * h;
      const int col = n * num_stages + i;
      const Eigen::Index offset = static_cast<Eigen::Index>(B) * col;
      auto s = ws.stage_s.middleCols(offset, nb);
      auto S = ws.stage_S.middleCols(offset, nb);
      auto DV = ws.stage_DV.middleCols(offset, nb);
      if (i == 0) {
        s = y;
        if (with_J) S = Y;
      } else {
        s = y + ah * k;
        if (with_J) S = Y + ah * K;
      }
      batched.EvaluateBatchForTape(nb, s.data(), k.data(), DV.data(), col, fws);
      if (i == 0) {
        y_next = y + bh * k;
      } else {
        y_next += bh * k;
      }
      if (!with_J) continue;
      for (int p = 0; p < nb; ++p) {
        Eigen::Map<typename T::Mat>(K.col(p).data(), d, d) =
            Eigen::Map<const typename T::Mat>(DV.col(p).data(), d, d)
                .lazyProduct(Eigen::Map<const typename T::Mat>(S.col(p).data(), d, d));
      }
      if (i == 0) {
        Y_next = Y + bh * K;
      } else {
        Y_next += bh * K;
      }
    }
    ws.y.swap(ws.y_next);
    if (with_J) ws.Y.swap(ws.Y_next);
  }
}

template <int D>
void ExplicitRkFlow::BlockReverse(const BatchedTapeField& batched, int nb, bool with_J,
                                  double* theta_bar, BlockWorkspace& ws) const {
  using T = Types<D>;
  const int d = ws.d, B = ws.B;
  const int num_stages = tableau_.num_stages;
  const double h = StepSize();
  VectorField::Workspace& fws = *ws.field_workspace;
  auto y_bar = ws.y_bar.leftCols(nb);
  auto y_bar_out = ws.y_bar_out.leftCols(nb);
  auto s_bar = ws.s_bar.leftCols(nb);
  auto s_bar_next = ws.s_bar_next.leftCols(nb);
  auto k_bar = ws.k_bar.leftCols(nb);
  auto Y_bar = ws.Y_bar.leftCols(nb);
  auto Y_bar_out = ws.Y_bar_out.leftCols(nb);
  auto S_bar = ws.S_bar.leftCols(nb);
  auto S_bar_next = ws.S_bar_next.leftCols(nb);
  auto K_bar = ws.K_bar.leftCols(nb);
  auto DV_bar = ws.DV_bar.leftCols(nb);
  y_bar_out = ws.z_bar.leftCols(nb);
  if (with_J) Y_bar_out = ws.J_bar.leftCols(nb);
  for (int n = options_.steps - 1; n >= 0; --n) {
    y_bar = y_bar_out;
    if (with_J) Y_bar = Y_bar_out;
    for (int i = num_stages - 1; i >= 0; --i) {
      const int col = n * num_stages + i;
      const Eigen::Index offset = static_cast<Eigen::Index>(B) * col;
      const double bh = tableau_.b[i] * h;
      const double ah_next = i + 1 < num_stages ? tableau_.a[i + 1] * h : 0.0;
      k_bar = bh * y_bar_out;
      if (i + 1 < num_stages) k_bar += ah_next * s_bar_next;
      if (with_J) {
        K_bar = bh * Y_bar_out;
        if (i + 1 < num_stages) K_bar += ah_next * S_bar_next;
        for (int p = 0; p < nb; ++p) {
          Eigen::Map<const typename T::Mat> DV(ws.stage_DV.col(offset + p).data(), d, d);
          Eigen::Map<const typename T::Mat> S(ws.stage_S.col(offset + p).data(), d, d);
          Eigen::Map<const typename T::Mat> Kb(K_bar.col(p).data(), d, d);
          Eigen::Map<typename T::Mat>(DV_bar.col(p).data(), d, d) = Kb.lazyProduct(S.transpose());
          Eigen::Map<typename T::Mat>(S_bar.col(p).data(), d, d) = DV.transpose().lazyProduct(Kb);
        }
        Y_bar += S_bar;
        S_bar_next = S_bar;
      }
      s_bar.setZero();
      batched.AccumulateAdjointBatchFromTape(nb, k_bar.data(), with_J ? DV_bar.data() : nullptr,
                                             s_bar.data(), theta_bar, col, fws);
      y_bar += s_bar;
      s_bar_next = s_bar;
    }
    y_bar_out = y_bar;
    if (with_J) Y_bar_out = Y_bar;
  }
}

template <int D, typename BlockCotangent>
bool ExplicitRkFlow::BatchedAdjoint(const VectorField& field,
                                    const Eigen::Ref<const Eigen::MatrixXd>& x, bool with_J,
                                    BlockCotangent&& cotangent, Eigen::VectorXd* theta_bar,
                                    Eigen::MatrixXd* x_bar) const {
  const BatchedTapeField& batched = *field.Batched();
  const int d = field.Dim(), P = field.NumParameters();
  const int N = static_cast<int>(x.cols());
  const int B = options_.batch_points;
  theta_bar->setZero(P);
  const int num_blocks = (N + B - 1) / B;
  const int threads =
      std::max(1, std::min(options_.num_threads, std::min(num_blocks, kWaveChunks)));
  std::vector<std::unique_ptr<BlockWorkspace>> workspaces(threads);
  Eigen::MatrixXd block_gradients(P, std::min(num_blocks, kWaveChunks));
  std::atomic<bool> failed{false};
  for (int wave = 0; wave < num_blocks && !failed; wave += kWaveChunks) {
    const int wave_blocks = std::min(kWaveChunks, num_blocks - wave);
    block_gradients.leftCols(wave_blocks).setZero();
    ParallelFor(wave_blocks, threads, [&](int begin, int end, int t) {
      if (!workspaces[t]) {
        // No block is longer than N (the goal's adjoint has one point).
        workspaces[t] = std::make_unique<BlockWorkspace>(batched, d, std::min(B, N),
                                                         options_.steps * tableau_.num_stages);
      }
      BlockWorkspace& ws = *workspaces[t];
      for (int c = begin; c < end; ++c) {
        if (failed.load(std::memory_order_relaxed)) return;
        const int first = (wave + c) * B;
        const int nb = std::min(B, N - first);
        BlockForward<D>(batched, x, first, nb, with_J, ws);
        if (with_J) ws.J_bar.leftCols(nb).setZero();
        for (int p = 0; p < nb; ++p) {
          if (!cotangent(t, first + p, p, ws)) {
            failed = true;
            return;
          }
        }
        BlockReverse<D>(batched, nb, with_J, block_gradients.col(c).data(), ws);
        if (x_bar) x_bar->middleCols(first, nb) = ws.y_bar_out.leftCols(nb);
      }
    });
    // Block order, independent of the thread count: bit-identical sums.
    for (int c = 0; c < wave_blocks; ++c) *theta_bar += block_gradients.col(c);
  }
  return !failed;
}

void ExplicitRkFlow::Adjoint(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                             const Eigen::Ref<const Eigen::MatrixXd>& z_bar,
                             const Eigen::Ref<const Eigen::MatrixXd>& J_bar,
                             Eigen::VectorXd* theta_bar, Eigen::MatrixXd* x_bar) const {
  const int d = field.Dim(), dd = d * d;
  const int N = static_cast<int>(x.cols());
  const bool with_J = J_bar.size() > 0;
  if (x.rows() != d || z_bar.rows() != d || z_bar.cols() != N ||
      (with_J && (J_bar.rows() != dd || J_bar.cols() != N))) {
    std::ostringstream message;
    message << "ExplicitRkFlow::Adjoint: expected x and z_bar " << d << " x " << N
            << " and J_bar empty or " << dd << " x " << N << ", got x " << x.rows() << " x "
            << x.cols() << ", z_bar " << z_bar.rows() << " x " << z_bar.cols() << ", J_bar "
            << J_bar.rows() << " x " << J_bar.cols();
    throw std::invalid_argument(message.str());
  }
  if (x_bar) x_bar->resize(d, N);
  if (UsesBatchedAdjoint(field) && N > 0) {
    DispatchDim(d, [&](auto dim) {
      constexpr int D = decltype(dim)::value;
      BatchedAdjoint<D>(field, x, with_J, [&](int, int i, int p, BlockWorkspace& ws) {
        ws.z_bar.col(p) = z_bar.col(i);
        if (with_J) ws.J_bar.col(p) = J_bar.col(i);
        return true;
      }, theta_bar, x_bar);
    });
    return;
  }
  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ChunkedAdjoint(field, N, theta_bar, [&](int, int i, PointWorkspace& ws, double* gradient) {
      ForwardSweep<D>(field, x.col(i).data(), StepSize(), with_J, false, false, true, ws);
      ReverseSweep<D>(field, z_bar.col(i).data(), with_J ? J_bar.col(i).data() : nullptr,
                      gradient, ws);
      if (x_bar) x_bar->col(i) = ws.y_bar_out;
      return true;
    });
  });
}

bool ExplicitRkFlow::FusedAdjoint(const VectorField& field,
                                  const Eigen::Ref<const Eigen::MatrixXd>& x, bool jacobian,
                                  const PointCotangent& cotangent, Eigen::VectorXd* theta_bar,
                                  Eigen::MatrixXd* x_bar) const {
  const int d = field.Dim();
  const int N = static_cast<int>(x.cols());
  if (x.rows() != d) {
    throw std::invalid_argument("ExplicitRkFlow::FusedAdjoint: x has " +
                                std::to_string(x.rows()) + " rows, the field has dimension " +
                                std::to_string(d));
  }
  if (x_bar) x_bar->resize(d, N);
  bool ok = true;
  if (UsesBatchedAdjoint(field) && N > 0) {
    DispatchDim(d, [&](auto dim) {
      constexpr int D = decltype(dim)::value;
      ok = BatchedAdjoint<D>(field, x, jacobian, [&](int t, int i, int p, BlockWorkspace& ws) {
        return cotangent(t, i, ws.y.col(p).data(), jacobian ? ws.Y.col(p).data() : nullptr,
                         ws.z_bar.col(p).data(), jacobian ? ws.J_bar.col(p).data() : nullptr);
      }, theta_bar, x_bar);
    });
    return ok;
  }
  DispatchDim(d, [&](auto dim) {
    constexpr int D = decltype(dim)::value;
    ok = ChunkedAdjoint(field, N, theta_bar,
                        [&](int t, int i, PointWorkspace& ws, double* gradient) {
      ForwardSweep<D>(field, x.col(i).data(), StepSize(), jacobian, false, false, true, ws);
      if (jacobian) ws.point_J_bar.setZero();
      if (!cotangent(t, i, ws.y.data(), jacobian ? ws.Y.data() : nullptr, ws.point_z_bar.data(),
                     jacobian ? ws.point_J_bar.data() : nullptr)) {
        return false;
      }
      ReverseSweep<D>(field, ws.point_z_bar.data(), jacobian ? ws.point_J_bar.data() : nullptr,
                      gradient, ws);
      if (x_bar) x_bar->col(i) = ws.y_bar_out;
      return true;
    });
  });
  return ok;
}

}  // namespace diffeoflow
