#include "problems/losses/demonstration_fit_problem.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cassert>
#include <cmath>
#include <numeric>
#include <vector>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

DemonstrationFitProblem::DemonstrationFitProblem(const DemonstrationSet& demonstrations,
                                                 const VectorField& field, const Flow& flow,
                                                 const LatentDynamics& latent,
                                                 const DemonstrationFitOptions& options)
    : field_(field.Clone()),
      flow_(flow),
      latent_(latent),
      options_(options),
      goal_(demonstrations.goal),
      x_(demonstrations.StackedPositions()),
      x_dot_(demonstrations.StackedVelocities()),
      demos_(demonstrations.demos) {
  if (demonstrations.Dim() != field.Dim()) {
    throw InputError("the field's dimension (" + std::to_string(field.Dim()) +
                     ") differs from the demonstrations' (" +
                     std::to_string(demonstrations.Dim()) + ")");
  }
  if (options.points_per_block < 1) throw InputError("points_per_block must be at least 1");
  if (!(options.tikhonov >= 0.0)) throw InputError("tikhonov must be non-negative");
  if (!(options.trajectory_weight >= 0.0) || !std::isfinite(options.trajectory_weight)) {
    throw InputError("trajectory_weight must be finite and non-negative");
  }
  if (!(options.goal_weight >= 0.0) || !std::isfinite(options.goal_weight)) {
    throw InputError("goal_weight must be finite and non-negative");
  }
  if (options.loss == Loss::kTrajectory && options.trajectory_weight > 0.0) {
    throw InputError("trajectory_weight adds R3 to the velocity or latent loss; with loss = "
                     "trajectory leave it at 0");
  }
  options.collocation.Validate();
  if (options.loss != Loss::kTrajectory) {
    const int N = static_cast<int>(x_.cols());
    for (int begin = 0; begin < N; begin += options.points_per_block) {
      blocks_.push_back({BlockKind::kData, begin, std::min(options.points_per_block, N - begin)});
    }
  }
  if (options.loss == Loss::kTrajectory || options.trajectory_weight > 0.0) {
    for (int demo = 0; demo < static_cast<int>(demos_.size()); ++demo) {
      blocks_.push_back(
          {BlockKind::kTrajectory, demo, static_cast<int>(demos_[demo].x.cols())});
    }
  }

  const CollocationOptions& collocation = options.collocation;
  const auto* linear = dynamic_cast<const LinearField*>(field_.get());
  bool smoothness_in_quadratic = false;
  if (collocation.IsActive()) {
    collocation_points_ = CollocationPoints(field.Dim(), collocation);
    collocation_scale_ =
        static_cast<double>(x_.cols()) / static_cast<double>(collocation_points_.cols());
    if (linear != nullptr && collocation.HasSmoothness()) {
      smoothness_in_quadratic = true;
      Eigen::MatrixXd Q =
          SmoothnessGram(*linear, collocation_points_, collocation, collocation_scale_);
      Q.diagonal().array() += options.tikhonov;
      Eigen::LLT<Eigen::MatrixXd> llt(Q);
      if (llt.info() == Eigen::Success) {
        quadratic_factor_ = llt.matrixL();
      } else {
        // Semi-definite (tikhonov = 0 and fewer collocation rows than
        // features): Q = U S U^T = (U S^1/2)(U S^1/2)^T.
        Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(Q);
        quadratic_factor_ =
            eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
      }
    }
  }
  if (options.tikhonov > 0.0 || smoothness_in_quadratic) {
    blocks_.push_back({BlockKind::kQuadratic, 0, 0});
  }
  const int n_collocation = static_cast<int>(collocation_points_.cols());
  if (collocation.HasSmoothness() && !smoothness_in_quadratic) {
    for (int begin = 0; begin < n_collocation; begin += options.points_per_block) {
      blocks_.push_back({BlockKind::kSmoothness, begin,
                         std::min(options.points_per_block, n_collocation - begin)});
    }
  }
  if (collocation.HasBarrier()) {
    const Eigen::MatrixXd& extra = options.extra_barrier_points;
    if (extra.cols() > 0 && extra.rows() != field.Dim()) {
      throw InputError("extra barrier points have " + std::to_string(extra.rows()) +
                       " rows; the state dimension is " + std::to_string(field.Dim()));
    }
    barrier_points_.resize(field.Dim(), n_collocation + extra.cols());
    barrier_points_.leftCols(n_collocation) = collocation_points_;
    // Without extra points `extra` is 0 x 0, not d x 0: assigning it to the
    // empty block breaks Eigen's size check (an assertion, found under the
    // asan preset).
    if (extra.cols() > 0) barrier_points_.rightCols(extra.cols()) = extra;
    const int n_barrier = static_cast<int>(barrier_points_.cols());
    for (int begin = 0; begin < n_barrier; begin += options.points_per_block) {
      blocks_.push_back({BlockKind::kBarrier, begin,
                         std::min(options.points_per_block, n_barrier - begin)});
    }
  }
}

int DemonstrationFitProblem::NumParameters() const {
  return field_->NumParameters() + latent_.NumParameters();
}

int DemonstrationFitProblem::NumBlocks() const { return static_cast<int>(blocks_.size()); }

int DemonstrationFitProblem::SmoothnessRowsPerPoint() const {
  const int d = field_->Dim();
  return (options_.collocation.dv_weight > 0.0 ? d * d : 0) +
         (options_.collocation.v_weight > 0.0 ? d : 0);
}

int DemonstrationFitProblem::BlockSize(int block) const {
  const Block& b = blocks_[block];
  switch (b.kind) {
    case BlockKind::kData: return b.count * field_->Dim();
    case BlockKind::kTrajectory: return b.count * field_->Dim();
    case BlockKind::kQuadratic: return field_->NumParameters();
    case BlockKind::kSmoothness: return b.count * SmoothnessRowsPerPoint();
    case BlockKind::kBarrier: return b.count;
  }
  return 0;
}

std::string DemonstrationFitProblem::BlockName(int block) const {
  const Block& b = blocks_[block];
  const std::string index = std::string("[").append(std::to_string(block)).append("]");
  switch (b.kind) {
    case BlockKind::kData: return ToString(options_.loss) + index;
    case BlockKind::kTrajectory: return "trajectory" + index;
    case BlockKind::kQuadratic: return "quadratic";
    case BlockKind::kSmoothness: return "smoothness" + index;
    case BlockKind::kBarrier: return "barrier" + index;
  }
  return "unknown";
}

Eigen::VectorXd DemonstrationFitProblem::InitialParameters() const {
  Eigen::VectorXd theta(NumParameters());
  theta << field_->Parameters(), latent_.Parameters();
  return theta;
}

void DemonstrationFitProblem::EvaluateQuadratic(const double* theta, double* residuals,
                                                Eigen::MatrixXd* jacobian) const {
  const int P = NumParameters();
  const int P_field = field_->NumParameters();
  if (quadratic_factor_.size() == 0) {
    const double weight = std::sqrt(options_.tikhonov);
    for (int p = 0; p < P_field; ++p) residuals[p] = weight * theta[p];
    if (jacobian) {
      jacobian->setZero(P_field, P);
      jacobian->leftCols(P_field).diagonal().setConstant(weight);
    }
    return;
  }
  const int d = field_->Dim();
  const int m = static_cast<int>(quadratic_factor_.rows());
  const Eigen::Map<const Eigen::MatrixXd> Wt(theta, d, m);
  // Residual d*j + c = (W^T L)(c, j) = sum_i L(i, j) W(i, c).
  Eigen::Map<Eigen::MatrixXd>(residuals, d, m).noalias() = Wt * quadratic_factor_;
  if (jacobian) {
    jacobian->setZero(P_field, P);
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < m; ++i) {
        const double value = quadratic_factor_(i, j);
        if (value == 0.0) continue;
        for (int c = 0; c < d; ++c) (*jacobian)(d * j + c, d * i + c) = value;
      }
    }
  }
}

void DemonstrationFitProblem::EvaluateSmoothness(const PointRange& range, const VectorField& field,
                                                 double* residuals,
                                                 Eigen::MatrixXd* jacobian) const {
  const int d = field.Dim();
  const int P = NumParameters();
  const int P_field = field.NumParameters();
  const int rows_per_point = SmoothnessRowsPerPoint();
  const double dv_scale = std::sqrt(options_.collocation.dv_weight * collocation_scale_);
  const double v_scale = std::sqrt(options_.collocation.v_weight * collocation_scale_);
  const bool with_dv = options_.collocation.dv_weight > 0.0;
  const bool with_v = options_.collocation.v_weight > 0.0;
  auto workspace = field.NewWorkspace();
  Eigen::VectorXd v(d);
  Eigen::MatrixXd DV(d, d);
  Eigen::MatrixXd dV_dtheta, dDV_dtheta;
  if (jacobian) {
    jacobian->setZero(range.count * rows_per_point, P);
    dV_dtheta.resize(d, P_field);
    dDV_dtheta.resize(d * d, P_field);
  }
  for (int k = 0; k < range.count; ++k) {
    const double* s = collocation_points_.col(range.begin + k).data();
    field.Evaluate(s, v.data(), DV.data(), nullptr, *workspace);
    double* r = residuals + k * rows_per_point;
    int row = k * rows_per_point;
    if (jacobian) {
      field.ParameterJacobian(s, with_v ? dV_dtheta.data() : nullptr,
                              with_dv ? dDV_dtheta.data() : nullptr, *workspace);
    }
    if (with_dv) {
      for (int ab = 0; ab < d * d; ++ab) r[ab] = dv_scale * DV.data()[ab];
      if (jacobian) jacobian->block(row, 0, d * d, P_field) = dv_scale * dDV_dtheta;
      r += d * d;
      row += d * d;
    }
    if (with_v) {
      for (int a = 0; a < d; ++a) r[a] = v_scale * v[a];
      if (jacobian) jacobian->block(row, 0, d, P_field) = v_scale * dV_dtheta;
    }
  }
}

void DemonstrationFitProblem::EvaluateBarrier(const PointRange& range, const VectorField& field,
                                              double* residuals,
                                              Eigen::MatrixXd* jacobian) const {
  const int d = field.Dim();
  const int P = NumParameters();
  const int P_field = field.NumParameters();
  const double scale = std::sqrt(options_.collocation.barrier_weight * collocation_scale_);
  const double floor = options_.collocation.det_floor;
  const auto points = barrier_points_.middleCols(range.begin, range.count);
  FlowRequest request;
  request.jacobian = true;
  FlowOutputs out;
  flow_.Evaluate(field, points, request, &out);
  Eigen::MatrixXd cofactors(d, d);
  if (jacobian) {
    jacobian->setZero(range.count, P);
    // The barrier is inactive almost everywhere in a good fit: pay for the
    // sensitivities only when some point of the block is below the floor.
    bool active = false;
    for (int k = 0; k < range.count && !active; ++k) {
      active = DeterminantAndCofactors(out.J.col(k).data(), d, cofactors.data()) < floor;
    }
    if (active) {
      request.parameter_sensitivities = true;
      flow_.Evaluate(field, points, request, &out);
    }
  }
  for (int k = 0; k < range.count; ++k) {
    const double det = DeterminantAndCofactors(out.J.col(k).data(), d, cofactors.data());
    const double gap = floor - det;
    residuals[k] = gap > 0.0 ? scale * gap : 0.0;
    if (!jacobian || gap <= 0.0) continue;
    for (int b = 0; b < d; ++b) {
      for (int a = 0; a < d; ++a) {
        jacobian->block(k, 0, 1, P_field).noalias() -=
            (scale * cofactors(a, b)) * out.dJ_dtheta.row(d * d * k + a + d * b);
      }
    }
  }
}

bool DemonstrationFitProblem::EvaluateBlock(int block, const double* theta, double* residuals,
                                            double* jacobian_row_major) const {
  const int P = NumParameters();
  const int P_field = field_->NumParameters();
  const int rows = BlockSize(block);
  Eigen::MatrixXd jacobian;
  Eigen::MatrixXd* wanted = jacobian_row_major ? &jacobian : nullptr;
  const Block& b = blocks_[block];
  try {
    if (b.kind == BlockKind::kQuadratic) {
      EvaluateQuadratic(theta, residuals, wanted);
    } else {
      std::unique_ptr<VectorField> field = field_->Clone();
      field->SetParameters(Eigen::Map<const Eigen::VectorXd>(theta, P_field));
      LatentDynamics latent = latent_;
      latent.SetParameters(
          Eigen::Map<const Eigen::VectorXd>(theta + P_field, latent.NumParameters()));
      if (b.kind == BlockKind::kSmoothness) {
        EvaluateSmoothness(Range(block), *field, residuals, wanted);
      } else if (b.kind == BlockKind::kBarrier) {
        EvaluateBarrier(Range(block), *field, residuals, wanted);
      } else if (b.kind == BlockKind::kTrajectory) {
        EvaluateTrajectory(b.begin, *field, latent, residuals, wanted);
      } else if (options_.loss == Loss::kVelocity) {
        EvaluateVelocity(Range(block), *field, latent, residuals, wanted);
      } else {
        EvaluateLatent(Range(block), *field, latent, residuals, wanted);
      }
    }
  } catch (const NumericalError&) {
    // A folded map or a failed integration: the solver rejects this theta.
    return false;
  }
  if (!Eigen::Map<const Eigen::VectorXd>(residuals, rows).allFinite()) return false;
  if (jacobian_row_major) {
    if (!jacobian.allFinite()) return false;
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        jacobian_row_major, rows, P) = jacobian;
  }
  return true;
}

bool DemonstrationFitProblem::CostAndGradient(const std::vector<int>& blocks, const double* theta,
                                              double* cost, double* gradient) const {
  if (options_.loss != Loss::kVelocity || !flow_.HasAdjoint()) {
    return FitProblem::CostAndGradient(blocks, theta, cost, gradient);
  }
  if (blocks.empty()) {
    std::vector<int> all(NumBlocks());
    std::iota(all.begin(), all.end(), 0);
    return VelocityCostAndGradientAdjoint(all, theta, cost, gradient);
  }
  return VelocityCostAndGradientAdjoint(blocks, theta, cost, gradient);
}

bool DemonstrationFitProblem::VelocityCostAndGradientAdjoint(const std::vector<int>& chosen,
                                                             const double* theta, double* cost,
                                                             double* gradient) const {
  const Flow& flow = flow_;
  const int d = field_->Dim();
  const int P = NumParameters();
  const int P_field = field_->NumParameters();
  Eigen::Map<Eigen::VectorXd> grad(gradient, P);
  grad.setZero();
  *cost = 0.0;

  // A block listed twice counts twice, as in the default J^T r sum.
  int n = 0;          // data points
  int n_barrier = 0;  // barrier collocation points
  std::vector<int> smoothness;
  for (int b : chosen) {
    assert(b >= 0 && b < NumBlocks());
    switch (blocks_[b].kind) {
      case BlockKind::kData: n += blocks_[b].count; break;
      case BlockKind::kBarrier: n_barrier += blocks_[b].count; break;
      case BlockKind::kSmoothness: smoothness.push_back(b); break;
      case BlockKind::kTrajectory: {
        // No adjoint of the Newton inverse: J^T r of the block's Jacobian.
        const int rows = BlockSize(b);
        Eigen::VectorXd r(rows);
        Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> jacobian(rows, P);
        if (!EvaluateBlock(b, theta, r.data(), jacobian.data())) return false;
        *cost += 0.5 * r.squaredNorm();
        grad.noalias() += jacobian.transpose() * r;
        break;
      }
      case BlockKind::kQuadratic: {
        Eigen::VectorXd r(P_field);
        EvaluateQuadratic(theta, r.data(), nullptr);
        *cost += 0.5 * r.squaredNorm();
        if (quadratic_factor_.size() == 0) {
          grad.head(P_field) += std::sqrt(options_.tikhonov) * r;
        } else {
          const int m = static_cast<int>(quadratic_factor_.rows());
          Eigen::Map<Eigen::MatrixXd>(grad.data(), d, m).noalias() +=
              Eigen::Map<const Eigen::MatrixXd>(r.data(), d, m) * quadratic_factor_.transpose();
        }
        break;
      }
    }
  }
  if (n == 0 && n_barrier == 0 && smoothness.empty()) {
    return std::isfinite(*cost) && grad.allFinite();
  }

  std::unique_ptr<VectorField> field = field_->Clone();
  field->SetParameters(Eigen::Map<const Eigen::VectorXd>(theta, P_field));
  LatentDynamics latent = latent_;
  latent.SetParameters(Eigen::Map<const Eigen::VectorXd>(theta + P_field, latent.NumParameters()));
  const Eigen::MatrixXd& A = latent.A();

  if (!smoothness.empty()) {
    const double dv_weight = options_.collocation.dv_weight * collocation_scale_;
    const double v_weight = options_.collocation.v_weight * collocation_scale_;
    auto workspace = field->NewWorkspace();
    Eigen::VectorXd v(d), v_bar(d), theta_bar = Eigen::VectorXd::Zero(P_field);
    Eigen::MatrixXd DV(d, d), DV_bar(d, d);
    for (int b : smoothness) {
      for (int k = 0; k < blocks_[b].count; ++k) {
        const double* s = collocation_points_.col(blocks_[b].begin + k).data();
        field->Evaluate(s, v.data(), DV.data(), nullptr, *workspace);
        *cost += 0.5 * (dv_weight * DV.squaredNorm() + v_weight * v.squaredNorm());
        v_bar = v_weight * v;
        DV_bar = dv_weight * DV;
        field->AccumulateParameterGradient(s, v_bar.data(), DV_bar.data(), theta_bar.data(),
                                           *workspace);
      }
    }
    grad.head(P_field) += theta_bar;
  }
  if (n == 0 && n_barrier == 0) return std::isfinite(*cost) && grad.allFinite();

  // Columns: the data points, then the barrier points.
  const int n_points = n + n_barrier;
  Eigen::MatrixXd points(d, n_points);
  Eigen::MatrixXd x_dot(d, n);
  int column = 0;
  int barrier_column = n;
  for (int b : chosen) {
    const Block& block = blocks_[b];
    if (block.kind == BlockKind::kData) {
      points.middleCols(column, block.count) = x_.middleCols(block.begin, block.count);
      x_dot.middleCols(column, block.count) = x_dot_.middleCols(block.begin, block.count);
      column += block.count;
    } else if (block.kind == BlockKind::kBarrier) {
      points.middleCols(barrier_column, block.count) =
          barrier_points_.middleCols(block.begin, block.count);
      barrier_column += block.count;
    }
  }

  try {
    // z* first, so that each point's cotangent can be formed right after
    // its own forward sweep inside FusedAdjoint (one sweep per point instead
    // of Evaluate followed by Adjoint's replay).
    Eigen::VectorXd z_star(d);
    flow.NewPointEvaluator(*field)->Evaluate(goal_.data(), z_star.data(), nullptr);

    // Per-point results, summed afterwards in point order (bit-identical for
    // any thread count); per-thread scratch, so no allocation per point.
    struct Scratch {
      explicit Scratch(int d) : J(d, d), cofactors(d, d), lu(d), e(d), u(d), g(d), r(d), u_bar(d) {}
      Eigen::MatrixXd J, cofactors;
      Eigen::PartialPivLU<Eigen::MatrixXd> lu;
      Eigen::VectorXd e, u, g, r, u_bar;
    };
    std::vector<Scratch> scratch(flow.NumThreads(), Scratch(d));
    Eigen::VectorXd point_cost = Eigen::VectorXd::Zero(n_points);
    Eigen::MatrixXd e_bar_all = Eigen::MatrixXd::Zero(d, n), u_bar_all(d, n), e_all(d, n);
    const double barrier_weight = options_.collocation.barrier_weight * collocation_scale_;
    const double det_floor = options_.collocation.det_floor;
    auto cotangent = [&](int t, int i, const double* z, const double* J_data, double* z_bar,
                         double* J_bar) {
      Scratch& s = scratch[t];
      Eigen::Map<Eigen::VectorXd> zb(z_bar, d);
      Eigen::Map<Eigen::MatrixXd> Jb(J_bar, d, d);
      if (i >= n) {
        // A barrier point: only its det J enters C.
        zb.setZero();
        const double gap =
            det_floor - DeterminantAndCofactors(J_data, d, s.cofactors.data());
        if (gap > 0.0) {
          point_cost[i] = 0.5 * barrier_weight * gap * gap;
          Jb = (-barrier_weight * gap) * s.cofactors;
        } else {
          Jb.setZero();
        }
        return true;
      }
      s.J = Eigen::Map<const Eigen::MatrixXd>(J_data, d, d);
      s.lu.compute(s.J);
      if (IsSingularJacobian(s.J, s.lu.determinant())) return false;
      s.e = Eigen::Map<const Eigen::VectorXd>(z, d) - z_star;
      s.u.noalias() = A * s.e;
      s.g = s.lu.solve(s.u);
      s.r = x_dot.col(i) + s.g;  // xdot - f with f = -g
      point_cost[i] = 0.5 * s.r.squaredNorm();
      s.u_bar = s.lu.transpose().solve(s.r);
      Jb.noalias() = -s.u_bar * s.g.transpose();
      zb.noalias() = A.transpose() * s.u_bar;  // z_bar_i = e_bar_i
      e_bar_all.col(i) = zb;
      u_bar_all.col(i) = s.u_bar;
      e_all.col(i) = s.e;
      return true;
    };
    Eigen::VectorXd theta_bar;
    if (!flow.FusedAdjoint(*field, points, /*jacobian=*/true, cotangent, &theta_bar)) {
      return false;  // a singular J at some data point
    }
    Eigen::VectorXd z_star_bar = Eigen::VectorXd::Zero(d);
    Eigen::MatrixXd A_bar = Eigen::MatrixXd::Zero(d, d);
    for (int i = 0; i < n; ++i) {
      z_star_bar -= e_bar_all.col(i);
      A_bar.noalias() += u_bar_all.col(i) * e_all.col(i).transpose();
    }
    double point_cost_sum = 0.0;
    for (int i = 0; i < n_points; ++i) point_cost_sum += point_cost[i];
    *cost += point_cost_sum;
    grad.head(P_field) += theta_bar;
    if (n > 0) {
      // The goal's adjoint: z* enters every e_i; its J does not enter C.
      Eigen::VectorXd theta_bar_goal;
      flow.Adjoint(*field, goal_, z_star_bar, Eigen::MatrixXd(), &theta_bar_goal);
      grad.head(P_field) += theta_bar_goal;
    }
    for (int k = 0; k < latent.NumParameters(); ++k) {
      grad[P_field + k] += (A_bar.array() * latent.DerivativeOfA(k).array()).sum();
    }
  } catch (const NumericalError&) {
    // A failed integration: the solver rejects this theta.
    return false;
  }
  return std::isfinite(*cost) && grad.allFinite();
}

void DemonstrationFitProblem::EvaluateVelocity(const PointRange& range, const VectorField& field,
                                               const LatentDynamics& latent, double* residuals,
                                               Eigen::MatrixXd* jacobian) const {
  const int d = field.Dim();
  const NaturalGradientSystem system(field, flow_, goal_, latent);
  Eigen::MatrixXd f;
  system.VelocityAndSensitivities(x_.middleCols(range.begin, range.count), &f, jacobian);
  Eigen::Map<Eigen::MatrixXd>(residuals, d, range.count) =
      x_dot_.middleCols(range.begin, range.count) - f;
  if (jacobian) *jacobian = -*jacobian;
}

void DemonstrationFitProblem::EvaluateLatent(const PointRange& range, const VectorField& field,
                                             const LatentDynamics& latent, double* residuals,
                                             Eigen::MatrixXd* jacobian) const {
  const int d = field.Dim();
  const int n = range.count;
  const int P_field = field.NumParameters();
  Eigen::MatrixXd points(d, n + 1);
  points.leftCols(n) = x_.middleCols(range.begin, n);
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
    auto block = jacobian->block(d * i, 0, d, P_field);
    block.noalias() = A * (out.dz_dtheta.middleRows(d * i, d) - out.dz_dtheta.middleRows(d * n, d));
    for (int b = 0; b < d; ++b) {
      block.noalias() += xdot[b] * out.dJ_dtheta.middleRows(d * d * i + d * b, d);
    }
    for (int k = 0; k < latent.NumParameters(); ++k) {
      jacobian->block(d * i, P_field + k, d, 1) = latent.DerivativeOfA(k) * e;
    }
  }
}

void DemonstrationFitProblem::EvaluateTrajectory(int demo, const VectorField& field,
                                                 const LatentDynamics& latent, double* residuals,
                                                 Eigen::MatrixXd* jacobian) const {
  const int d = field.Dim();
  const Demonstration& demonstration = demos_[demo];
  const int n = static_cast<int>(demonstration.x.cols());
  const int P_field = field.NumParameters();
  const int P_latent = latent.NumParameters();
  // R3 alone has weight 1; added to another loss, trajectory_weight.
  const double scale =
      options_.loss == Loss::kTrajectory ? 1.0 : std::sqrt(options_.trajectory_weight);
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

  Eigen::MatrixXd w(d, n);
  std::vector<Eigen::MatrixXd> propagators(n);
  for (int j = 0; j < n; ++j) {
    propagators[j] = latent.Propagator(demonstration.t[j]);
    w.col(j) = z_star + propagators[j] * (z0 - z_star);
  }
  const Eigen::MatrixXd x_hat = flow_.Inverse(field, w);
  Eigen::Map<Eigen::MatrixXd> r(residuals, d, n);
  r = scale * (x_hat - demonstration.x);
  const double end_scale = std::sqrt(1.0 + options_.goal_weight);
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
  const Eigen::VectorXd e0 = z0 - z_star;
  Eigen::MatrixXd dw(d, P_field + P_latent);
  for (int j = 0; j < n; ++j) {
    const Eigen::MatrixXd J = Eigen::Map<const Eigen::MatrixXd>(out.J.col(j).data(), d, d);
    dw.leftCols(P_field) = dz_star + propagators[j] * (dz0 - dz_star);
    dw.leftCols(P_field) -= out.dz_dtheta.middleRows(d * j, d);
    if (P_latent > 0) {
      const std::vector<Eigen::MatrixXd> dpropagator =
          latent.PropagatorDerivatives(demonstration.t[j]);
      for (int k = 0; k < P_latent; ++k) dw.col(P_field + k) = dpropagator[k] * e0;
    }
    jacobian->middleRows(d * j, d) =
        (j == n - 1 ? scale * end_scale : scale) * J.partialPivLu().solve(dw);
  }
}

}  // namespace diffeoflow
