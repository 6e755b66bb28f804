#pragma once
// The stability certificate of a fitted model (docs/design.md §5): an
// analytic sufficient condition for d to be a diffeomorphism, and a
// numerical check on a grid over an enlarged box.
//
// 1. Lipschitz bounds of the field V (Euclidean norm, L = Lip(V)):
//    RFF:  V = sum_i w_i tau_i(s),  tau_i = sqrt(2/m) cos(alpha_i^T s + beta_i),
//          DV = -sqrt(2/m) sum_i sin(u_i) w_i alpha_i^T, and |w a^T|_2 = |w| |a|:
//            L <= sqrt(2/m) sum_i |w_i| |alpha_i|
//    IGK:  V = sum_i w_i k_i(s),  k_i = exp(-l |s - c_i|^2),
//          grad k_i = -2 l (s - c_i) k_i, so with r = |s - c_i|
//            |grad k_i| = 2 l r exp(-l r^2) <= sqrt(2 l / e)
//          (the maximum is at r = 1/sqrt(2 l)), and |DV| <= sum_i |w_i| |grad k_i|:
//            L <= sqrt(2 l / e) sum_i |w_i|
//    MLP:  DV = W_L D_{L-1} W_{L-1} ... D_1 W_1 with D_l = diag(elu'(z_l)),
//          0 < elu' <= 1, so |D_l|_2 <= 1 and
//            L <= prod_l |W_l|_2   (spectral norms, by SVD)
//    (w_i = row i of W = the d weights of feature i, theta[d*i + c].)
//    All three fields are globally Lipschitz.
//
// 2. Step condition. One step of the chained explicit scheme is
//    Phi(y) = y + h Psi(y). With
//      s_1 = y, s_i = y + a_i h k_{i-1}, k_i = V(s_i), Psi = sum_i b_i k_i
//    the stage maps have Lipschitz constants
//      Lip(k_1) <= L,   Lip(k_i) <= L (1 + a_i h Lip(k_{i-1})),
//      Lip(Psi) <= sum_i b_i Lip(k_i)          (b_i >= 0 for Euler and RK4)
//    Euler: Lip(Psi) <= L. RK4 (a = 0, 1/2, 1/2, 1; b = 1/6, 1/3, 1/3, 1/6):
//      Lip(k_2) <= L (1 + hL/2),  Lip(k_3) <= L (1 + hL/2 + (hL)^2/4),
//      Lip(k_4) <= L (1 + hL + (hL)^2/2 + (hL)^3/4),
//      Lip(Psi) <= L (1 + hL/2 + (hL)^2/6 + (hL)^3/24).
//    StepContraction() evaluates the recursion numerically and returns
//      q = h Lip(Psi).
//    If q < 1, Phi is a diffeomorphism of R^d: injective, since
//    Phi(x) = Phi(y) gives |x - y| = h |Psi(x) - Psi(y)| <= q |x - y|;
//    surjective, since x = y' - h Psi(x) is a contraction in x (Banach fixed
//    point) for every y'; its Jacobian I + h DPsi has |h DPsi| <= q < 1, so
//    it is nonsingular and det > 0 (det is continuous and never zero along
//    I + t h DPsi, t in [0, 1]); the inverse is C^1 by the inverse function
//    theorem. Note that h L < 1 alone is NOT enough for RK4: q > hL.
//    d = Phi o ... o Phi (K steps, h = T/K) is then a diffeomorphism too.
//    cvodes: the exact time-T flow of a globally Lipschitz field is always a
//    diffeomorphism (the backward flow is its inverse); the computed map is
//    that flow only to the integrator's tolerance, which the grid check
//    covers. bound_holds = true, step_bound empty.
//
// 3. Grid check on the enlarged box: the data box scaled by box_scale about
//    its centre (LASA data and own demonstrations are normalised to
//    [-0.5, 0.5]^d, the default data box), resolution^d points, coordinate 0
//    varying fastest. Any d: d enters through the grid's size (at most
//    kMaxCertificateGridPoints, so resolution <= 158 at d = 3, 44 at d = 4)
//    and the d x d solves (closed form at d = 2, partial-pivoting LU else). At each point:
//    det J(x) (min and the argmin: worst_point), and a rollout of
//    xdot = f(x) = -J(x)^-1 A (d(x) - z*) (LearnedSystem) for the rollout
//    time time_constants / lambda_min(A): a number of time constants of the
//    slowest latent mode, so that a learned A with a slow direction gets the
//    time its trajectories need (near x* the linearisation -J^-1 A J has the
//    spectrum of A, so the approach there is no faster than lambda_min).
//    A rollout
//      - reaches when |x - x*| <= goal_tolerance at its end; it is stopped
//        early once |x - x*| <= early_stop_fraction * goal_tolerance (near a
//        goal where J(x*) is nonsingular f ~ -J^-1 A J (x - x*), an
//        exponentially stable linearisation, so it does not leave again);
//      - is stuck when f is undefined (J singular: the map folds) on the way;
//      - diverges when |x - x*| exceeds 1e6 or x is not finite.
//    The end points of the rollouts that neither reach nor get stuck, where
//    |f| < attractor_speed, are clustered greedily (in grid order, a point
//    joins the first cluster whose first member lies within attractor_radius,
//    else starts one): spurious_attractors is the number of clusters.
//
//    Two ways to compute a rollout (CertificateOptions::rollout):
//    "rk4": classical RK4 on f with step dt, 4 f queries a step (each a flow
//    evaluation with J). "continuation": the exact trajectory without
//    integrating f. Along a solution, d/dt d(x(t)) = J xdot = -A (d - z*),
//    so as long as J(x(t)) stays nonsingular
//      d(x(t)) = z(t) := z* + exp(-A t) (d(x0) - z*)
//    (exp(-A t) = Q diag(exp(-lambda t)) Q^T, A = Q diag(lambda) Q^T), i.e.
//    x(t) is the branch through x0 of the preimages of the latent segment
//    z(t). It is followed by predictor-corrector continuation over a time
//    grid t_0 = 0 < t_1 < ...: the predictor is the Taylor step
//      x_p = x_k + h xdot_k + h^2 / (2 h_prev) (xdot_k - xdot_{k-1}),
//      xdot_k = -J(x_k)^-1 A (z(t_k) - z*)   (the tangent, exact on the path)
//    (h = t_{k+1} - t_k, h_prev = t_k - t_{k-1}; the first step drops the
//    second-order term), the corrector Newton on d(x) = z(t_{k+1}) from x_p:
//      x <- x - J(x)^-1 (d(x) - z(t_{k+1}))
//    to max_a |d(x) - z|_a <= tol max(1, max_a |z|_a), tol = 1e-11 at the
//    end of the rollout and 1e-6 at the points before it (each corrector aims at
//    z(t_{k+1}) itself, so path errors do not accumulate; they only move the
//    start of the next corrector). A step is accepted only if
//      - |x_p - x_k| and the first correction are at most 0.2 (normalised
//        units), and every later correction is at most 1/2 of the one before
//        (Newton contracts: under an affine-covariant Lipschitz condition the
//        start then lies in the Newton-Kantorovich ball, whose unique root
//        is the branch point x(t_{k+1}), as x_p is within O(h^2 (h + h_prev))
//        of it, so
//        the iteration does not jump to another preimage); at most 12
//        corrections;
//      - det J(x(t_{k+1})) has the sign of det J(x0) and J is not singular
//        (IsSingularJacobian): a sign change means the path crossed a fold,
//        where the exact trajectory would have stopped (f blows up).
//    Otherwise h is halved (or scaled to 0.8 of the 0.2 cap when that
//    failed); after an accepted step with at most 3 corrections that did not
//    follow a rejection it grows by 1.5, so the time grid becomes geometric
//    where the latent error exp(-t) decays smoothly. The first step is
//    0.01 / lambda_max. When the step falls below 1e-9 / lambda_max, or after
//    20000 attempts, the
//    rollout is stuck: continuation cannot proceed, i.e. the branch turns
//    back at a fold of d (J singular on the way; the tests check that the
//    stuck end points have sigma_min(J) / sigma_max(J) < 1e-3). The end point is the
//    preimage of z(rollout_time) on the branch (or the early-stop point); it
//    reaches iff it is within goal_tolerance of x*. A non-reaching end point
//    is a near-root of d(x) = z*, i.e. (up to |exp(-A rollout_time)|) another
//    equilibrium of f: a spurious attractor, clustered as above.
//    Relative to "rk4" this checks the same properties of the true
//    trajectory, without RK4's truncation error (which near a fold, where f
//    is large, can step over the fold instead of stopping).
//    "auto" (default) uses continuation for euler/rk4 models and rk4 for
//    cvodes models: their d is the true flow only to the integrator's
//    tolerance, too coarse for the 1e-11 Newton test, and each query
//    allocates.
//
// 4. Verdict:
//    "violated"  min det J <= 0 somewhere on the grid, or some rollout does
//                not reach the goal (explanation names the worst point);
//    "certified" the analytic bound holds and the grid check passes
//                (min det J > 0 and every rollout reaches);
//    "checked"   the grid check passes but no bound holds.
//    Only "certified" is a proof (that d is a diffeomorphism, hence f is
//    globally defined and x* globally asymptotically stable); the grid check
//    is evidence on the enlarged box only.
//
// 5. Step count (SmallestCertifiedSteps): the smallest K with
//    StepContraction(scheme, T / K, L) < 1. q(h) = h Lip(Psi) is a
//    polynomial in h L with non-negative coefficients (a_i, b_i >= 0), hence
//    increasing in h and decreasing in K, so the K that certify form an
//    interval [K_min, inf) and K_min is found by bisection.
//
// Cost: resolution^d rollouts; "rk4": up to rollout_time/dt RK4 steps, 4 f(x)
// queries each; "continuation": 1 + (number of corrections) d(x), J(x)
// queries per continuation step. The count is set by the Newton basin of d:
// a few tens per rollout on a smooth map, more where det J varies over
// orders of magnitude on the box (BM_Certify/continuation and /rk4 in
// results/benchmarks measure both). Threads split the grid points dynamically, one
// LearnedSystem each.
#include <array>
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "integrators/vector_field.hpp"
#include "problems/model/model.hpp"

namespace diffeoflow {

// How a certificate rollout is computed (section 3): kAuto picks
// continuation unless the model integrates with cvodes.
enum class RolloutMethod { kAuto, kContinuation, kRk4 };
template <>
struct EnumNames<RolloutMethod> {
  static constexpr std::string_view kWhat = "rollout";
  static constexpr std::array<std::pair<RolloutMethod, std::string_view>, 3> kValues = {
      {{RolloutMethod::kAuto, "auto"},
       {RolloutMethod::kContinuation, "continuation"},
       {RolloutMethod::kRk4, "rk4"}}};
};

struct CertificateOptions {
  double box_scale = 3.0;       // enlarged box = data box scaled about its centre
  int resolution = 41;          // grid points per coordinate (>= 2)
  double goal_tolerance = 1e-2; // normalised units
  double time_constants = 20.0; // rollout time in units of 1 / lambda_min(A)
  double dt = 0.02;             // RK4 step of the rollouts (rollout "rk4" only)
  double early_stop_fraction = 0.1;  // stop once within this fraction of goal_tolerance
  double attractor_speed = 1e-3;     // |f| below this at a non-reaching end point
  double attractor_radius = 0.05;    // clustering radius of spurious attractors
  int threads = 2;
  RolloutMethod rollout = RolloutMethod::kAuto;

  // False with a message naming the offending option otherwise.
  bool IsValid(std::string* error) const;
};

// Section 4.
enum class Verdict { kCertified, kChecked, kViolated };
template <>
struct EnumNames<Verdict> {
  static constexpr std::string_view kWhat = "verdict";
  static constexpr std::array<std::pair<Verdict, std::string_view>, 3> kValues = {
      {{Verdict::kCertified, "certified"},
       {Verdict::kChecked, "checked"},
       {Verdict::kViolated, "violated"}}};
};

struct Certificate {
  Verdict verdict = Verdict::kViolated;
  Integrator integrator = Integrator::kRk4;
  std::string field;                      // the field's Name()
  RolloutMethod rollout = RolloutMethod::kContinuation;  // the method used (never kAuto)
  long long rollout_evaluations = 0;      // d(x) queries made by the rollouts
  double rollout_time = 0.0;              // time_constants / lambda_min(A)
  std::optional<double> lipschitz_bound;  // bound on Lip(V)
  std::optional<double> step_bound;       // h Lip(Psi) (euler, rk4)
  bool bound_holds = false;
  double min_det_J = 0.0;
  Eigen::VectorXd worst_point;            // argmin det J on the grid
  double fraction_reaching_goal = 0.0;
  int spurious_attractors = 0;
  int stuck_rollouts = 0;                 // f undefined on the way (fold)
  int diverged_rollouts = 0;
  Eigen::VectorXd worst_rollout_start;    // non-reaching start farthest from x* at the end (empty if none)
  // End points (d x n, grid order) of the rollouts that did not reach the
  // goal and ended at a finite point: where a stuck rollout met a fold, or a
  // spurious attractor. Barrier refinement puts the barrier there. Not in
  // ToJson (the counts and the worst start are).
  Eigen::MatrixXd failed_rollout_ends;
  double worst_rollout_end_distance = 0.0;
  int grid_points = 0;
  Eigen::VectorXd box_lower, box_upper;   // the enlarged box
  std::string explanation;

  // "certified", "checked", or "violated at (x1, ..., xd): det J = ..." /
  // "violated: n of N rollouts ...".
  std::string VerdictLine() const;
};

nlohmann::json ToJson(const Certificate& certificate);

enum class RolloutStatus { kReached, kNotReached, kStuck, kDiverged };
template <>
struct EnumNames<RolloutStatus> {
  static constexpr std::string_view kWhat = "rollout status";
  static constexpr std::array<std::pair<RolloutStatus, std::string_view>, 4> kValues = {
      {{RolloutStatus::kReached, "reached"},
       {RolloutStatus::kNotReached, "not_reached"},
       {RolloutStatus::kStuck, "stuck"},
       {RolloutStatus::kDiverged, "diverged"}}};
};

// One rollout of section 3.
struct RolloutResult {
  RolloutStatus status = RolloutStatus::kNotReached;
  Eigen::VectorXd x;          // end point
  double time = 0.0;          // time reached (< rollout_time on early stop or when stuck)
  double end_speed = 0.0;     // |f(x)| at the end (NaN when undefined)
  int evaluations = 0;        // d(x) queries (one per f query for rk4)
};

// The rollout of section 3 from x0 (d entries) with options.rollout
// ("auto" resolved as in section 3). Throws InputError on bad options.
RolloutResult CertificateRollout(const Model& model, const Eigen::VectorXd& x0,
                                 const CertificateOptions& options);

// The options that change the result (all but threads), keyed by member name.
nlohmann::json ToJson(const CertificateOptions& options);

// The human report that certify, eval and fit print: the verdict line first,
// then field and integrator, the bounds, min det J, the fraction of rollouts
// reaching the goal, the attractor count and the explanation; one line each,
// ending in a newline.
std::string FormatCertificateReport(const Certificate& certificate);

// q = h Lip(Psi) of section 2 for one step of size h (> 0) of the scheme
// (its tableau, TableauOf) on a field with Lipschitz constant L >= 0;
// throws InputError otherwise.
double StepContraction(RkScheme scheme, double h, double L);

// Section 5: the smallest K in [1, max_steps] with
// StepContraction(scheme, horizon / K, field.LipschitzBound()) < 1;
// empty when the field has no bound or no such K exists. Throws InputError
// unless horizon > 0 (finite) and max_steps >= 1.
std::optional<int> SmallestCertifiedSteps(const VectorField& field, RkScheme scheme,
                                          double horizon, int max_steps);

// The certificate of section 1-4. box_lower/box_upper: the data box (d each,
// upper > lower). Throws InputError on a bad box or options.
Certificate CertifyModel(const Model& model, const Eigen::VectorXd& box_lower,
                         const Eigen::VectorXd& box_upper, const CertificateOptions& options);

// The same on the normalised LASA data box [-0.5, 0.5]^d, d = model.goal.size().
Certificate CertifyModel(const Model& model, const CertificateOptions& options);

}  // namespace diffeoflow
