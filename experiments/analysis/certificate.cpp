#include "experiments/analysis/certificate.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <vector>

#include "experiments/analysis/evaluation.hpp"
#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"
#include "problems/model/learned_system.hpp"
#include "problems/model/natural_gradient_system.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {
namespace {

// A rollout beyond this distance from the goal is counted as diverged: no
// stable model sends a point of the (normalised) box that far.
constexpr double kDivergenceDistance = 1e6;

// Continuation constants (certificate.hpp, section 3). Time steps are in
// units of 1 / lambda_max, the fastest latent decay.
constexpr double kInitialStep = 0.01;
constexpr double kMinimumStep = 1e-9;
constexpr int kMaxAttempts = 20000;
constexpr int kMaxCorrections = 12;
constexpr double kNewtonTolerance = 1e-11;     // at the end of the rollout
constexpr double kPathTolerance = 1e-6;        // at the points before it
constexpr int kFastCorrections = 3;            // grow the step after at most this many
constexpr double kGrowth = 1.5;
constexpr double kMaxFirstCorrection = 0.2;
constexpr double kMaxContraction = 0.5;

std::string FormatPoint(const Eigen::VectorXd& x) {
  std::ostringstream out;
  out << "(";
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    char buffer[32];
    std::snprintf(buffer, sizeof(buffer), "%.4g", x[i]);
    out << (i ? ", " : "") << buffer;
  }
  out << ")";
  return out.str();
}

std::string FormatNumber(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.4g", value);
  return buffer;
}

nlohmann::json OptionalToJson(const std::optional<double>& value) {
  return value ? nlohmann::json(*value) : nlohmann::json(nullptr);
}

nlohmann::json VectorToJson(const Eigen::VectorXd& v) {
  nlohmann::json out = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) out.push_back(v[i]);
  return out;
}

// Per-thread state of the grid check: the system, the RK4 stage buffers and
// the continuation buffers, made once per thread so that the per-point loop
// does not allocate (for euler/rk4 models).
struct GridWorker {
  explicit GridWorker(const Model& model)
      : system(CopyModel(model)),
        d(system.Dim()),
        x(d), s(d), k1(d), k2(d), k3(d), k4(d), z(d), J(d, d), lu(d),
        x_prev(d), z_prev(d), J_prev(d, d), target(d), w0(d), decay(d), residual(d), step(d),
        e(d), tangent(d), tangent_prev(d) {
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(system.model().latent.A());
    Q = eigen.eigenvectors();
    lambda = eigen.eigenvalues();
  }

  double Determinant() {
    if (d == 2) return J(0, 0) * J(1, 1) - J(0, 1) * J(1, 0);
    lu.compute(J);
    return lu.determinant();
  }

  // step = J^-1 rhs; false when J is singular (the same criterion as f).
  bool Solve(const Eigen::VectorXd& rhs, double* det_out) {
    if (d == 2) {
      const double det = J(0, 0) * J(1, 1) - J(0, 1) * J(1, 0);
      *det_out = det;
      if (IsSingularJacobian(J, det)) return false;
      step[0] = (J(1, 1) * rhs[0] - J(0, 1) * rhs[1]) / det;
      step[1] = (-J(1, 0) * rhs[0] + J(0, 0) * rhs[1]) / det;
      return true;
    }
    lu.compute(J);
    *det_out = lu.determinant();
    if (IsSingularJacobian(J, *det_out)) return false;
    step.noalias() = lu.solve(rhs);
    return true;
  }

  LearnedSystem system;
  int d;
  Eigen::VectorXd x, s, k1, k2, k3, k4, z;
  Eigen::MatrixXd J;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  // Continuation: the last accepted point (x_prev, z_prev = d(x_prev),
  // J_prev), the latent target z(t), Q^T (d(x0) - z*) and the spectrum of A.
  Eigen::VectorXd x_prev, z_prev;
  Eigen::MatrixXd J_prev;
  Eigen::VectorXd target, w0, decay, residual, step, e;
  // xdot at the last two accepted points, for the predictor.
  Eigen::VectorXd tangent, tangent_prev;
  Eigen::MatrixXd Q;
  Eigen::VectorXd lambda;
};

struct PointResult {
  double det = std::numeric_limits<double>::quiet_NaN();
  RolloutStatus status = RolloutStatus::kNotReached;
  double end_distance = std::numeric_limits<double>::quiet_NaN();
  double end_speed = std::numeric_limits<double>::quiet_NaN();
  double time = 0.0;
  int evaluations = 0;
};

// The rollout time of section 3: time_constants / lambda_min(A). A = L L^T
// + eps I is positive definite, but a model file's eps can make lambda_min
// tiny; the time is range-checked like a flow time. RK4 rollouts (not
// continuation) take rollout_time / dt steps each, counted as an int: the
// count is checked before it is rounded (5e7 / 0.02 wrapped to a negative
// count).
double CheckedRolloutTime(const Model& model, const CertificateOptions& options,
                          bool continuation) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(model.latent.A(),
                                                              Eigen::EigenvaluesOnly);
  const double lambda_min = eigen.eigenvalues().minCoeff();
  const double time = options.time_constants / lambda_min;
  if (!(lambda_min > 0.0) || !(time <= kMaxHorizon)) {
    throw InputError("certificate options: time_constants / lambda_min(A) = " +
                     FormatNumber(options.time_constants) + " / " + FormatNumber(lambda_min) +
                     " is not a rollout time in (0, " + FormatNumber(kMaxHorizon) + "]");
  }
  constexpr double kMaxRk4Steps = 1e8;
  if (!continuation && !(time / options.dt <= kMaxRk4Steps)) {
    throw InputError("certificate options: rollout time / dt = " + FormatNumber(time / options.dt) +
                     " RK4 steps per rollout, more than the limit of 1e8 (a larger dt or fewer "
                     "time_constants)");
  }
  return time;
}

bool UseContinuation(const CertificateOptions& options, Integrator integrator) {
  if (options.rollout == RolloutMethod::kContinuation) return true;
  if (options.rollout == RolloutMethod::kRk4) return false;
  return integrator != Integrator::kCvodes;
}

// Newton on d(x) = w.target from (w.x, w.z, w.J) = the last accepted point;
// leaves the iterate in w.x, w.z = d(w.x), w.J. True when it converged under
// the contraction tests of section 3. *corrections counts the Newton steps
// (one d(x) query each), *det the det J at the converged point;
// *first_correction is set when the first correction alone is too long.
bool NewtonOnBranch(GridWorker& w, double relative_tolerance, int* corrections, double* det,
                    double* first_correction) {
  const double tolerance = relative_tolerance * std::max(1.0, w.target.cwiseAbs().maxCoeff());
  double previous = std::numeric_limits<double>::infinity();
  *corrections = 0;
  for (;;) {
    w.residual = w.z - w.target;
    const double residual = w.residual.cwiseAbs().maxCoeff();
    if (!std::isfinite(residual)) return false;
    // det of the J the iterate carries: at convergence that is J(x(t_k)).
    if (!w.Solve(w.residual, det)) return false;
    if (residual <= tolerance) return true;
    if (*corrections == kMaxCorrections) return false;
    const double size = w.step.norm();
    if (!std::isfinite(size)) return false;
    if (*corrections == 0 && size > kMaxFirstCorrection) {
      *first_correction = size;
      return false;
    }
    if (*corrections > 0 && size > kMaxContraction * previous) return false;
    previous = size;
    w.x -= w.step;
    w.system.Map(w.x.data(), w.z.data(), w.J.data());
    ++*corrections;
  }
}

// The continuation rollout of section 3 from w.x, where w.z = d(w.x) and w.J
// are already evaluated; the end point is left in w.x (and w.z, w.J).
// It follows z* + exp(-A t) e0 also for a model with the latent rate: the
// path is the same, and as s >= 1 the model is at least as far along it at
// every time, so reaching the goal here within the rollout time implies it.
void ContinuationRollout(const CertificateOptions& options, double rollout_time,
                         const Eigen::VectorXd& goal, GridWorker& w, PointResult* result) {
  const Eigen::VectorXd& z_star = w.system.LatentGoal();
  const double lambda_max = w.lambda.maxCoeff();
  const double stop_distance = options.early_stop_fraction * options.goal_tolerance;
  w.e = w.z - z_star;
  w.w0.noalias() = w.Q.transpose() * w.e;
  double det0 = 0.0;
  if (!w.Solve(w.e, &det0)) {
    result->status = RolloutStatus::kStuck;
    return;
  }
  const bool positive = det0 > 0.0;
  // xdot(0) = J^-1 zdot = -J^-1 A e; Solve left J^-1 e in w.step.
  w.e.noalias() = w.system.model().latent.A() * (w.z - z_star);
  w.Solve(w.e, &det0);
  w.tangent = -w.step;
  double last_dt = 0.0;  // time between the last two accepted points (0: none yet)
  double t = 0.0;
  double dt = kInitialStep / lambda_max;
  int attempts = 0;
  bool rejected = false;
  result->status = RolloutStatus::kNotReached;
  while (t < rollout_time) {
    const double distance = (w.x - goal).norm();
    if (distance <= stop_distance) break;
    if (!std::isfinite(distance) || distance > kDivergenceDistance) {
      result->status = RolloutStatus::kDiverged;
      break;
    }
    if (dt < kMinimumStep / lambda_max || ++attempts > kMaxAttempts) {
      result->status = RolloutStatus::kStuck;
      break;
    }
    const double t_next = std::min(rollout_time, t + dt);
    w.decay = (-t_next * w.lambda.array()).exp().matrix().cwiseProduct(w.w0);
    w.target = z_star;
    w.target.noalias() += w.Q * w.decay;
    w.x_prev = w.x;
    w.z_prev = w.z;
    w.J_prev = w.J;
    int corrections = 0;
    double det = 0.0, first_correction = 0.0;
    bool accepted = false;
    // Predictor: the Taylor step x + h xdot + h^2/2 xddot, xddot by the
    // difference of the last two tangents (plain tangent step at first).
    const double h = t_next - t;
    w.step = h * w.tangent;
    if (last_dt > 0.0) w.step += (0.5 * h * h / last_dt) * (w.tangent - w.tangent_prev);
    const double predicted = w.step.norm();
    if (!(predicted <= kMaxFirstCorrection)) {
      first_correction = predicted;  // rejected below without a query
    } else try {
      w.x += w.step;
      w.system.Map(w.x.data(), w.z.data(), w.J.data());
      ++result->evaluations;
      // The points before the end only carry the path, and each Newton
      // solve aims at z(t_k) itself, so their errors do not accumulate: a
      // looser tolerance there saves a correction per step.
      const double tolerance = t_next == rollout_time ? kNewtonTolerance : kPathTolerance;
      accepted = NewtonOnBranch(w, tolerance, &corrections, &det, &first_correction) &&
                 (det > 0.0) == positive;
    } catch (const NumericalError&) {
      accepted = false;  // the flow failed at a Newton iterate
    }
    result->evaluations += corrections;
    if (accepted) {
      // The new tangent -J^-1 A (z(t) - z*) at the accepted point.
      w.e.noalias() = w.system.model().latent.A() * (w.target - z_star);
      double unused = 0.0;
      w.tangent_prev = w.tangent;
      if (w.Solve(w.e, &unused)) {
        w.tangent = -w.step;
        last_dt = h;
      } else {
        last_dt = 0.0;
      }
      t = t_next;
      // No growth right after a rejection: the step would just be rejected
      // again (the usual step-size control rule).
      if (corrections <= kFastCorrections && !rejected) dt *= kGrowth;
      rejected = false;
    } else {
      w.x = w.x_prev;
      w.z = w.z_prev;
      w.J = w.J_prev;
      // A too-long first correction J^-1 (z(t_k) - z(t_{k-1})) scales about
      // linearly with the step: aim at 0.8 of the cap (a factor < 0.8);
      // otherwise halve.
      dt *= first_correction > 0.0 ? 0.8 * kMaxFirstCorrection / first_correction : 0.5;
      rejected = true;
    }
  }
  result->time = t;
}

// f at w.x from the w.z, w.J that go with it; NaN where J is singular.
double SpeedAtCurrentPoint(GridWorker& w) {
  const LatentDynamics& latent = w.system.model().latent;
  w.target = w.z - w.system.LatentGoal();  // scratch: the rollout is over
  w.e.noalias() = latent.Rate(w.target) * latent.A() * w.target;
  double det = 0.0;
  if (!w.Solve(w.e, &det)) return std::numeric_limits<double>::quiet_NaN();
  return w.step.norm();
}

void CheckPoint(const CertificateOptions& options, double rollout_time, bool continuation,
                const Eigen::VectorXd& goal, GridWorker& w, const Eigen::VectorXd& x0,
                PointResult* result, double* x_end) {
  LearnedSystem& system = w.system;
  Eigen::VectorXd& x = w.x;
  x = x0;
  bool mapped = false;
  try {
    system.Map(x0.data(), w.z.data(), w.J.data());
    result->det = w.Determinant();
    mapped = true;
  } catch (const NumericalError&) {
    // The flow itself failed (cvodes): det stays NaN, which fails the check.
  }
  result->evaluations = 1;
  result->status = RolloutStatus::kNotReached;

  if (continuation) {
    if (mapped) {
      ContinuationRollout(options, rollout_time, goal, w, result);
    } else {
      result->status = RolloutStatus::kStuck;
    }
  } else {
    const int num_steps = static_cast<int>(std::ceil(rollout_time / options.dt - 1e-9));
    const double h = rollout_time / num_steps;
    const double stop_distance = options.early_stop_fraction * options.goal_tolerance;
    int step = 0;
    try {
      for (; step < num_steps; ++step) {
        const double distance = (x - goal).norm();
        if (distance <= stop_distance) break;
        if (!std::isfinite(distance) || distance > kDivergenceDistance) {
          result->status = RolloutStatus::kDiverged;
          break;
        }
        system.Velocity(x.data(), w.k1.data());
        w.s = x + 0.5 * h * w.k1;
        system.Velocity(w.s.data(), w.k2.data());
        w.s = x + 0.5 * h * w.k2;
        system.Velocity(w.s.data(), w.k3.data());
        w.s = x + h * w.k3;
        system.Velocity(w.s.data(), w.k4.data());
        x += (h / 6.0) * (w.k1 + 2.0 * w.k2 + 2.0 * w.k3 + w.k4);
        result->evaluations += 4;
      }
    } catch (const NumericalError&) {
      // f is undefined where J is singular: the system cannot move on.
      result->status = RolloutStatus::kStuck;
    }
    result->time = step * h;
  }
  result->end_distance = (x - goal).norm();
  if (result->status == RolloutStatus::kNotReached) {
    if (!std::isfinite(result->end_distance) || result->end_distance > kDivergenceDistance) {
      result->status = RolloutStatus::kDiverged;
    } else if (result->end_distance <= options.goal_tolerance) {
      result->status = RolloutStatus::kReached;
    } else if (continuation) {
      result->end_speed = SpeedAtCurrentPoint(w);
    } else {
      try {
        system.Velocity(x.data(), w.k1.data());
        ++result->evaluations;
        result->end_speed = w.k1.norm();
      } catch (const NumericalError&) {
        result->status = RolloutStatus::kStuck;
      }
    }
  }
  for (int a = 0; a < w.d; ++a) x_end[a] = x[a];
}

}  // namespace

bool CertificateOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (!(box_scale > 0.0) || !std::isfinite(box_scale)) return fail("box_scale must be > 0");
  if (resolution < 2 || resolution > kMaxGridPointsPerDim) {
    return fail("resolution must be in [2, " + std::to_string(kMaxGridPointsPerDim) + "]");
  }
  if (!(goal_tolerance > 0.0)) return fail("goal_tolerance must be > 0");
  if (!(time_constants > 0.0) || !std::isfinite(time_constants)) {
    return fail("time_constants must be > 0");
  }
  if (!(dt > 0.0) || !std::isfinite(dt)) return fail("dt must be > 0");
  if (!(early_stop_fraction >= 0.0 && early_stop_fraction <= 1.0)) {
    return fail("early_stop_fraction must be in [0, 1]");
  }
  if (!(attractor_speed > 0.0)) return fail("attractor_speed must be > 0");
  if (!(attractor_radius > 0.0)) return fail("attractor_radius must be > 0");
  if (threads < 1) return fail("threads must be >= 1");
  return true;
}

std::string Certificate::VerdictLine() const {
  if (verdict != Verdict::kViolated) return ToString(verdict);
  if (!(min_det_J > 0.0)) {
    return "violated at " + FormatPoint(worst_point) + ": det J = " + FormatNumber(min_det_J);
  }
  const int failing =
      static_cast<int>(std::lround((1.0 - fraction_reaching_goal) * grid_points));
  return "violated: " + std::to_string(failing) + " of " + std::to_string(grid_points) +
         " rollouts do not reach the goal (worst from " + FormatPoint(worst_rollout_start) +
         ", ends " + FormatNumber(worst_rollout_end_distance) + " from x*)";
}

nlohmann::json ToJson(const Certificate& c) {
  return {{"verdict", ToString(c.verdict)},
          {"verdict_line", c.VerdictLine()},
          {"integrator", ToString(c.integrator)},
          {"field", c.field},
          {"rollout", ToString(c.rollout)},
          {"rollout_evaluations", c.rollout_evaluations},
          {"rollout_time", c.rollout_time},
          {"lipschitz_bound", OptionalToJson(c.lipschitz_bound)},
          {"step_bound", OptionalToJson(c.step_bound)},
          {"bound_holds", c.bound_holds},
          {"min_det_J", c.min_det_J},
          {"worst_point", VectorToJson(c.worst_point)},
          {"fraction_reaching_goal", c.fraction_reaching_goal},
          {"spurious_attractors", c.spurious_attractors},
          {"stuck_rollouts", c.stuck_rollouts},
          {"diverged_rollouts", c.diverged_rollouts},
          {"worst_rollout_start", VectorToJson(c.worst_rollout_start)},
          {"worst_rollout_end_distance", c.worst_rollout_end_distance},
          {"grid_points", c.grid_points},
          {"box_lower", VectorToJson(c.box_lower)},
          {"box_upper", VectorToJson(c.box_upper)},
          {"explanation", c.explanation}};
}

nlohmann::json ToJson(const CertificateOptions& o) {
  // threads is left out: the result does not depend on it.
  return {{"box_scale", o.box_scale},
          {"resolution", o.resolution},
          {"goal_tolerance", o.goal_tolerance},
          {"time_constants", o.time_constants},
          {"dt", o.dt},
          {"early_stop_fraction", o.early_stop_fraction},
          {"attractor_speed", o.attractor_speed},
          {"attractor_radius", o.attractor_radius},
          {"rollout", ToString(o.rollout)}};
}

std::string FormatCertificateReport(const Certificate& c) {
  auto optional = [](const std::optional<double>& value) {
    return value ? FormatNumber(*value) : std::string("none");
  };
  std::ostringstream out;
  out << c.VerdictLine() << "\n"
      << "field " << c.field << ", integrator " << ToString(c.integrator) << ", rollouts by "
      << ToString(c.rollout) << "\n"
      << "lipschitz bound: " << optional(c.lipschitz_bound)
      << ", step bound h Lip(Psi): " << optional(c.step_bound)
      << ", bound holds: " << (c.bound_holds ? "yes" : "no") << "\n"
      << "min det J: " << FormatNumber(c.min_det_J) << " at " << FormatPoint(c.worst_point) << "\n"
      << "fraction of rollouts reaching the goal: " << FormatNumber(c.fraction_reaching_goal)
      << " (" << c.grid_points << " grid points, " << c.stuck_rollouts << " stuck, "
      << c.diverged_rollouts << " diverged)\n"
      << "spurious attractors: " << c.spurious_attractors << "\n"
      << c.explanation << "\n";
  return out.str();
}

double StepContraction(RkScheme scheme, double h, double L) {
  if (!(h > 0.0) || !(L >= 0.0)) {
    throw InputError("StepContraction: need h > 0 and L >= 0 (h = " + FormatNumber(h) +
                     ", L = " + FormatNumber(L) + ")");
  }
  const RkTableau tableau = TableauOf(scheme);
  double lip_k = 0.0, lip_psi = 0.0;
  for (int i = 0; i < tableau.num_stages; ++i) {
    lip_k = L * (1.0 + tableau.a[i] * h * lip_k);
    lip_psi += tableau.b[i] * lip_k;
  }
  return h * lip_psi;
}

std::optional<int> SmallestCertifiedSteps(const VectorField& field, RkScheme scheme,
                                          double horizon, int max_steps) {
  if (!(horizon > 0.0) || !std::isfinite(horizon)) {
    throw InputError("SmallestCertifiedSteps: the horizon must be > 0 and finite (got " +
                     FormatNumber(horizon) + ")");
  }
  if (max_steps < 1) {
    throw InputError("SmallestCertifiedSteps: max_steps must be >= 1 (got " +
                     std::to_string(max_steps) + ")");
  }
  const std::optional<double> L = field.LipschitzBound();
  if (!L) return std::nullopt;
  auto certifies = [&](int K) { return StepContraction(scheme, horizon / K, *L) < 1.0; };
  if (!certifies(max_steps)) return std::nullopt;
  // q(T / K) decreases in K (section 5): keep certifies(hi) and, with K = 0
  // as the sentinel, !certifies(lo); bisect to hi = lo + 1.
  int lo = 0, hi = max_steps;
  while (hi - lo > 1) {
    const int mid = lo + (hi - lo) / 2;
    (certifies(mid) ? hi : lo) = mid;
  }
  return hi;
}

RolloutResult CertificateRollout(const Model& model, const Eigen::VectorXd& x0,
                                 const CertificateOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("certificate options: " + error);
  if (x0.size() != model.goal.size()) {
    throw InputError("certificate rollout: x0 needs " + std::to_string(model.goal.size()) +
                     " entries");
  }
  GridWorker worker(model);
  PointResult point;
  RolloutResult result;
  result.x.resize(x0.size());
  const bool continuation = UseContinuation(options, model.flow.integrator);
  const double rollout_time = CheckedRolloutTime(model, options, continuation);
  CheckPoint(options, rollout_time, continuation, model.goal, worker, x0, &point, result.x.data());
  result.status = point.status;
  result.time = point.time;
  result.evaluations = point.evaluations;
  result.end_speed = point.end_speed;
  return result;
}

Certificate CertifyModel(const Model& model, const Eigen::VectorXd& box_lower,
                         const Eigen::VectorXd& box_upper, const CertificateOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("certificate options: " + error);
  const int d = static_cast<int>(model.goal.size());
  if (box_lower.size() != d || box_upper.size() != d) {
    throw InputError("certificate: the box needs " + std::to_string(d) + " entries per bound");
  }
  if (!((box_upper - box_lower).array() > 0.0).all()) {
    throw InputError("certificate: the box needs upper > lower in every coordinate");
  }

  Certificate c;
  c.integrator = model.flow.integrator;
  c.field = model.field->Name();
  const bool continuation = UseContinuation(options, c.integrator);
  c.rollout_time = CheckedRolloutTime(model, options, continuation);
  if (std::pow(static_cast<double>(options.resolution), d) > kMaxCertificateGridPoints) {
    throw InputError("certificate options: resolution^d = " + std::to_string(options.resolution) + "^" +
                     std::to_string(d) + " grid points, more than the limit of " +
                     FormatNumber(kMaxCertificateGridPoints));
  }
  c.rollout = continuation ? RolloutMethod::kContinuation : RolloutMethod::kRk4;
  c.lipschitz_bound = model.field->LipschitzBound();
  const std::optional<RkScheme> scheme = FixedStepScheme(c.integrator);
  std::ostringstream why;
  if (!c.lipschitz_bound) {
    why << "no Lipschitz bound for the field '" << model.field->Name() << "'";
  } else if (!scheme) {
    c.bound_holds = true;
    why << "exact flow of a globally Lipschitz field (Lip(V) <= "
        << FormatNumber(*c.lipschitz_bound) << ")";
  } else {
    const double h = std::abs(model.flow.horizon) / model.flow.steps;
    c.step_bound = StepContraction(*scheme, h, *c.lipschitz_bound);
    c.bound_holds = *c.step_bound < 1.0;
    why << ToString(c.integrator) << " step h Lip(Psi) = " << FormatNumber(*c.step_bound)
        << (c.bound_holds ? " < 1: every step is a diffeomorphism"
                          : " >= 1: the step bound does not hold")
        << " (Lip(V) <= " << FormatNumber(*c.lipschitz_bound) << ", h = " << FormatNumber(h)
        << ", " << model.flow.steps << " steps)";
  }

  const Eigen::VectorXd centre = 0.5 * (box_lower + box_upper);
  const Eigen::VectorXd half = 0.5 * options.box_scale * (box_upper - box_lower);
  c.box_lower = centre - half;
  c.box_upper = centre + half;
  long long n_points = 1;
  for (int a = 0; a < d; ++a) {
    n_points *= options.resolution;
    if (n_points > 100000000) throw InputError("certificate: the grid is too large");
  }
  const int n = static_cast<int>(n_points);
  c.grid_points = n;
  Eigen::MatrixXd points(d, n);
  for (int p = 0; p < n; ++p) {
    int index = p;
    for (int a = 0; a < d; ++a) {
      const int j = index % options.resolution;
      index /= options.resolution;
      points(a, p) = c.box_lower[a] + j * (c.box_upper[a] - c.box_lower[a]) / (options.resolution - 1);
    }
  }

  std::vector<PointResult> results(n);
  Eigen::MatrixXd ends(d, n);
  const int num_threads = std::max(1, std::min(options.threads, n));
  std::atomic<int> next{0};
  // Rollouts differ a lot in length (early stop vs. the full rollout time), so the
  // threads take points one at a time instead of a static partition; each
  // point's result is its own, so the outcome does not depend on the order.
  ParallelFor(num_threads, num_threads, [&](int, int, int) {
    GridWorker worker(model);
    Eigen::VectorXd x0(d);
    for (int p = next++; p < n; p = next++) {
      x0 = points.col(p);
      CheckPoint(options, c.rollout_time, continuation, model.goal, worker, x0, &results[p],
                 ends.col(p).data());
    }
  });

  std::vector<int> failed_with_end;
  int worst = 0, reached = 0, worst_rollout = -1, moving = 0;
  double min_speed = std::numeric_limits<double>::infinity(), max_speed = 0.0;
  std::vector<int> cluster_leaders;
  for (int p = 0; p < n; ++p) {
    const PointResult& r = results[p];
    c.rollout_evaluations += r.evaluations;
    const double worst_det = results[worst].det;
    if (std::isnan(r.det) ? !std::isnan(worst_det) : r.det < worst_det) worst = p;
    switch (r.status) {
      case RolloutStatus::kReached: ++reached; break;
      case RolloutStatus::kStuck: ++c.stuck_rollouts; break;
      case RolloutStatus::kDiverged: ++c.diverged_rollouts; break;
      case RolloutStatus::kNotReached:
        if (!(r.end_speed < options.attractor_speed)) {
          ++moving;
          min_speed = std::min(min_speed, r.end_speed);
          max_speed = std::max(max_speed, r.end_speed);
        } else {
          bool joined = false;
          for (int leader : cluster_leaders) {
            if ((ends.col(p) - ends.col(leader)).norm() <= options.attractor_radius) {
              joined = true;
              break;
            }
          }
          if (!joined) cluster_leaders.push_back(p);
        }
        break;
    }
    if (r.status != RolloutStatus::kReached) {
      if (ends.col(p).allFinite()) failed_with_end.push_back(p);
      const double distance = std::isfinite(r.end_distance) ? r.end_distance
                                                            : std::numeric_limits<double>::infinity();
      if (worst_rollout < 0 || distance > c.worst_rollout_end_distance) {
        worst_rollout = p;
        c.worst_rollout_end_distance = distance;
      }
    }
  }
  c.min_det_J = results[worst].det;
  c.worst_point = points.col(worst);
  c.fraction_reaching_goal = static_cast<double>(reached) / n;
  c.spurious_attractors = static_cast<int>(cluster_leaders.size());
  if (worst_rollout >= 0) c.worst_rollout_start = points.col(worst_rollout);
  c.failed_rollout_ends.resize(d, static_cast<Eigen::Index>(failed_with_end.size()));
  for (size_t i = 0; i < failed_with_end.size(); ++i) {
    c.failed_rollout_ends.col(static_cast<Eigen::Index>(i)) = ends.col(failed_with_end[i]);
  }

  const bool det_ok = c.min_det_J > 0.0;
  const bool rollouts_ok = reached == n;
  why << "; grid " << options.resolution << "^" << d << " on " << FormatPoint(c.box_lower)
      << " - " << FormatPoint(c.box_upper) << ": min det J = " << FormatNumber(c.min_det_J)
      << " at " << FormatPoint(c.worst_point) << "; " << reached << " of " << n
      << " rollouts reach the goal (" << ToString(c.rollout) << ", time "
      << FormatNumber(c.rollout_time) << " = " << FormatNumber(options.time_constants)
      << " / lambda_min(A))";
  if (!rollouts_ok) {
    why << " (" << c.stuck_rollouts << " stuck on a fold, " << c.diverged_rollouts
        << " diverged, " << c.spurious_attractors << " spurious attractor(s), " << moving
        << " still moving at the end";
    if (moving > 0) {
      why << " with |f| in [" << FormatNumber(min_speed) << ", " << FormatNumber(max_speed) << "]";
    }
    why << "; worst from "
        << FormatPoint(c.worst_rollout_start) << ", ends "
        << FormatNumber(c.worst_rollout_end_distance) << " from x*)";
  }
  if (!det_ok || !rollouts_ok) {
    c.verdict = Verdict::kViolated;
    if (!det_ok) why << "; d folds: det J <= 0 at " << FormatPoint(c.worst_point);
    if (c.bound_holds) {
      why << "; the bound holds, so the failure is numerical (time_constants, dt or tolerance)";
    }
  } else {
    c.verdict = c.bound_holds ? Verdict::kCertified : Verdict::kChecked;
  }
  c.explanation = why.str();
  return c;
}

Certificate CertifyModel(const Model& model, const CertificateOptions& options) {
  // LASA data are normalised to [-0.5, 0.5]^d: that is the data box.
  const int d = static_cast<int>(model.goal.size());
  return CertifyModel(model, Eigen::VectorXd::Constant(d, -0.5), Eigen::VectorXd::Constant(d, 0.5),
                      options);
}

}  // namespace diffeoflow
