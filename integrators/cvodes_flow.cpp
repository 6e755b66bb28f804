// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"
#include "integrators/cvodes_flow.hpp"

#include <cvodes/cvodes.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunnonlinsol/sunnonlinsol_fixedpoint.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <sstream>
#include <vector>

#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"

namespace diffeoflow {

bool CvodesFlowOptions::IsValid(std::string* error) const {
  auto fail = [error](const char* key, double value, const char* why) {
    if (error) {
      std::ostringstream message;
      message << "cvodes." << key << " = " << value << ": " << why;
      *error = message.str();
    }
    return false;
  };
  if (!std::isfinite(horizon)) return fail("horizon", horizon, "must be finite");
  if (!(rtol > 0.0 && rtol < 1.0)) return fail("rtol", rtol, "must lie in (0, 1)");
  // atol > 0 keeps every error weight finite: J's off-diagonal entries start at 0.
  if (!(atol > 0.0 && std::isfinite(atol))) return fail("atol", atol, "must be positive");
  if (!(sensitivity_rtol < 0.0 || (sensitivity_rtol > 0.0 && sensitivity_rtol < 1.0)))
    return fail("sensitivity_rtol", sensitivity_rtol, "must lie in (0, 1), or < 0 for rtol");
  if (!(sensitivity_atol < 0.0 || (sensitivity_atol > 0.0 && std::isfinite(sensitivity_atol))))
    return fail("sensitivity_atol", sensitivity_atol, "must be positive, or < 0 for atol");
  if (max_steps < 1) return fail("max_steps", static_cast<double>(max_steps), "must be >= 1");
  if (max_order < 1 || max_order > 12)
    return fail("max_order", max_order, "must lie in 1..12 (Adams)");
  if (points_per_block < 1) return fail("points_per_block", points_per_block, "must be >= 1");
  if (sensitivity_points_per_block < 1)
    return fail("sensitivity_points_per_block", sensitivity_points_per_block, "must be >= 1");
  if (num_threads < 1) return fail("num_threads", num_threads, "must be >= 1");
  return true;
}

namespace {

// The point stride of the vectors the current thread's CVODES instance is
// working on. N_Vector ops are plain function pointers with no user data, and
// each CVODES instance lives on one thread, so a thread-local is the only
// channel; BlockIntegrator sets it right before each CVode call.
thread_local int t_point_stride = 1;
// The leading entries of each point's stride that the norm sees (the rest,
// the augmented state's parameter sensitivities without error control, have
// no weights and are skipped).
thread_local int t_point_controlled = 1;

// max_i sqrt(mean_k (x_ik w_ik)^2) over the points i of a stacked vector,
// k over the controlled entries: every point passes the error test on its
// own (CVODES compares the norm with 1). NaN is propagated so that CVODES
// sees a failed test.
sunrealtype PointMaxWrmsNorm(N_Vector x, N_Vector w) {
  const sunindextype n = NV_LENGTH_S(x);
  const double* xd = NV_DATA_S(x);
  const double* wd = NV_DATA_S(w);
  const int stride = t_point_stride;
  const int controlled = t_point_controlled;
  double worst = 0.0;
  for (sunindextype i0 = 0; i0 < n; i0 += stride) {
    double sum = 0.0;
    for (int k = 0; k < controlled; ++k) {
      const double e = xd[i0 + k] * wd[i0 + k];
      sum += e * e;
    }
    if (std::isnan(sum)) return sum;
    worst = std::max(worst, sum);
  }
  return std::sqrt(worst / controlled);
}

// CVODES's WRMS norm over the whole block, restricted to the controlled
// entries of each point (ErrorNorm::kBlockRms for the augmented state).
sunrealtype ControlledBlockRmsNorm(N_Vector x, N_Vector w) {
  const sunindextype n = NV_LENGTH_S(x);
  const double* xd = NV_DATA_S(x);
  const double* wd = NV_DATA_S(w);
  const int stride = t_point_stride;
  const int controlled = t_point_controlled;
  double sum = 0.0;
  long count = 0;
  for (sunindextype i0 = 0; i0 < n; i0 += stride) {
    for (int k = 0; k < controlled; ++k) {
      const double e = xd[i0 + k] * wd[i0 + k];
      sum += e * e;
    }
    count += controlled;
  }
  return std::sqrt(sum / static_cast<double>(count));
}

// Compiled replacements for the serial N_Vector operations CVODES uses per
// step. Debian's libsundials_nvecserial is built without optimisation (every
// element goes through the stack), and these loops dominate the time with
// sensitivities in a profile. Same semantics as the
// serial versions, element by element, so any aliasing of the output with an
// input that the serial versions allow is allowed here too. The vector-array
// operations are left unset: CVODES then calls these per vector.
namespace fast_ops {

inline double* Data(N_Vector v) { return NV_DATA_S(v); }
inline sunindextype Length(N_Vector v) { return NV_LENGTH_S(v); }

// The kernels. Elementwise; without FMA (the default, simd_clones.hpp) every
// clone rounds identically, and a == 1 or b == 1 gives the same bits as the
// serial versions' special cases (multiplication by +-1 is exact).
DIFFEOFLOW_SIMD_CLONES
void Axpby(sunindextype n, double a, const double* x, double b, const double* y, double* z) {
  for (sunindextype i = 0; i < n; ++i) z[i] = a * x[i] + b * y[i];
}

DIFFEOFLOW_SIMD_CLONES
void Axpy(sunindextype n, double a, const double* x, const double* y, double* z) {
  for (sunindextype i = 0; i < n; ++i) z[i] = a * x[i] + y[i];
}

DIFFEOFLOW_SIMD_CLONES
void Ax(sunindextype n, double a, const double* x, double* z) {
  for (sunindextype i = 0; i < n; ++i) z[i] = a * x[i];
}

DIFFEOFLOW_SIMD_CLONES
void XTimesY(sunindextype n, const double* x, const double* y, double* z) {
  for (sunindextype i = 0; i < n; ++i) z[i] = x[i] * y[i];
}

DIFFEOFLOW_SIMD_CLONES
double SumOfWeightedSquares(sunindextype n, const double* x, const double* w) {
  double sum = 0.0;
  for (sunindextype i = 0; i < n; ++i) {
    const double e = x[i] * w[i];
    sum += e * e;
  }
  return sum;
}

void LinearSum(sunrealtype a, N_Vector x, sunrealtype b, N_Vector y, N_Vector z) {
  if (b == 1.0) {
    Axpy(Length(x), a, Data(x), Data(y), Data(z));
  } else if (a == 1.0) {
    Axpy(Length(x), b, Data(y), Data(x), Data(z));
  } else {
    Axpby(Length(x), a, Data(x), b, Data(y), Data(z));
  }
}

void Const(sunrealtype c, N_Vector z) { std::fill(Data(z), Data(z) + Length(z), c); }

void Prod(N_Vector x, N_Vector y, N_Vector z) { XTimesY(Length(x), Data(x), Data(y), Data(z)); }

void Div(N_Vector x, N_Vector y, N_Vector z) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  const double* yd = Data(y);
  double* zd = Data(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = xd[i] / yd[i];
}

void Scale(sunrealtype c, N_Vector x, N_Vector z) {
  if (c == 1.0) {
    if (Data(x) != Data(z)) std::copy(Data(x), Data(x) + Length(x), Data(z));
  } else {
    Ax(Length(x), c, Data(x), Data(z));
  }
}

void Abs(N_Vector x, N_Vector z) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double* zd = Data(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = std::abs(xd[i]);
}

void Inv(N_Vector x, N_Vector z) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double* zd = Data(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = 1.0 / xd[i];
}

void AddConst(N_Vector x, sunrealtype b, N_Vector z) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double* zd = Data(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = xd[i] + b;
}

sunrealtype MaxNorm(N_Vector x) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double m = 0.0;
  for (sunindextype i = 0; i < n; ++i) m = std::max(m, std::abs(xd[i]));
  return m;
}

sunrealtype Min(N_Vector x) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double m = xd[0];
  for (sunindextype i = 1; i < n; ++i) m = std::min(m, xd[i]);
  return m;
}

sunrealtype WrmsNorm(N_Vector x, N_Vector w) {
  return std::sqrt(SumOfWeightedSquares(Length(x), Data(x), Data(w)) /
                   static_cast<double>(Length(x)));
}

sunbooleantype InvTest(N_Vector x, N_Vector z) {
  const sunindextype n = Length(x);
  const double* xd = Data(x);
  double* zd = Data(z);
  sunbooleantype no_zero = SUNTRUE;
  for (sunindextype i = 0; i < n; ++i) {
    if (xd[i] == 0.0) {
      no_zero = SUNFALSE;
    } else {
      zd[i] = 1.0 / xd[i];
    }
  }
  return no_zero;
}

// z = sum_k c_k X_k, vector by vector (as the serial version); z may be X_0.
int LinearCombination(int nvec, sunrealtype* c, N_Vector* X, N_Vector z) {
  const sunindextype n = Length(z);
  double* zd = Data(z);
  if (nvec == 1) {
    Scale(c[0], X[0], z);
    return 0;
  }
  LinearSum(c[0], X[0], c[1], X[1], z);
  for (int k = 2; k < nvec; ++k) Axpy(n, c[k], Data(X[k]), zd, zd);
  return 0;
}

// Z_k = a_k x + Y_k; Z_k may be Y_k.
int ScaleAddMulti(int nvec, sunrealtype* a, N_Vector x, N_Vector* Y, N_Vector* Z) {
  for (int k = 0; k < nvec; ++k) Axpy(Length(x), a[k], Data(x), Data(Y[k]), Data(Z[k]));
  return 0;
}

void Install(N_Vector v) {
  N_Vector_Ops ops = v->ops;
  ops->nvlinearsum = LinearSum;
  ops->nvconst = Const;
  ops->nvprod = Prod;
  ops->nvdiv = Div;
  ops->nvscale = Scale;
  ops->nvabs = Abs;
  ops->nvinv = Inv;
  ops->nvaddconst = AddConst;
  ops->nvmaxnorm = MaxNorm;
  ops->nvmin = Min;
  ops->nvwrmsnorm = WrmsNorm;
  ops->nvinvtest = InvTest;
  ops->nvlinearcombination = LinearCombination;
  ops->nvscaleaddmulti = ScaleAddMulti;
}

}  // namespace fast_ops

// True when all n entries are finite: x * 0 is 0 for finite x and NaN
// otherwise; 8 independent sums, so that the loop vectorises.
bool AllFinite(const double* x, long n) {
  double lanes[8] = {};
  long k = 0;
  for (; k + 8 <= n; k += 8)
    for (int j = 0; j < 8; ++j) lanes[j] += x[k + j] * 0.0;
  for (; k < n; ++k) lanes[0] += x[k] * 0.0;
  double sum = 0.0;
  for (double lane : lanes) sum += lane;
  return sum == 0.0;
}

// jt_dot = DV jt (d x d, column-major).
template <int kD>
inline void VariationalRhs(int d_runtime, const double* __restrict DV,
                           const double* __restrict jt, double* __restrict jt_dot) {
  const int d = kD > 0 ? kD : d_runtime;
  for (int b = 0; b < d; ++b) {
    for (int a = 0; a < d; ++a) {
      double sum = 0.0;
      for (int c = 0; c < d; ++c) sum += DV[a + d * c] * jt[c + d * b];
      jt_dot[a + d * b] = sum;
    }
  }
}

// The sensitivity right-hand side of one point for all P parameters (header
// formula). Returns a sum of everything written, a cheap finiteness probe
// (accumulated per output entry, so that the probe adds no dependency chain
// across parameters). The per-parameter work is O(d^3) with d known at
// compile time for d <= 3, so the inner loops unroll; M is scratch of d*d
// entries for kD = 0. Parameter p's s_p and ds_p/dt are s[p] + offset and
// s_dot[p] + offset, or, with s == nullptr (the augmented state, kContiguous),
// s0 + offset + p_stride * p and s_dot0 + offset + p_stride * p.
template <int kD, bool kJacobian>
double PointSensitivityRhs(int d_runtime, int P, long offset, const double* __restrict DV,
                           const double* __restrict D2V, const double* __restrict jt,
                           const double* __restrict dV, const double* __restrict dDV,
                           double* const* s, double* const* s_dot, double* scratch,
                           const double* s0 = nullptr, double* s_dot0 = nullptr,
                           long p_stride = 0) {
  const int d = kD > 0 ? kD : d_runtime;
  const int dd = d * d;
  double local[kD > 0 ? kD * kD : 1];
  double* __restrict M = kD > 0 ? local : scratch;
  constexpr int kLanes = kD > 0 ? kD + kD * kD : 1;
  double check[kLanes] = {};
  auto lane = [](int k) { return kLanes == 1 ? 0 : k; };
  for (int p = 0; p < P; ++p) {
    const double* __restrict g = s ? s[p] + offset : s0 + offset + p_stride * p;
    double* __restrict g_dot = s ? s_dot[p] + offset : s_dot0 + offset + p_stride * p;
    const double* dVp = dV + static_cast<long>(d) * p;
    for (int a = 0; a < d; ++a) {
      double sum = dVp[a];
      for (int b = 0; b < d; ++b) sum += DV[a + d * b] * g[b];
      g_dot[a] = sum;
      check[lane(a)] += sum;
    }
    if constexpr (kJacobian) {
      const double* __restrict G = g + d;
      double* __restrict G_dot = g_dot + d;
      const double* dDVp = dDV + static_cast<long>(dd) * p;
      // M = D2V . g + dDV/dtheta_p, so that G_dot = M Jt + DV G.
      for (int ab = 0; ab < dd; ++ab) {
        double m = dDVp[ab];
        for (int c = 0; c < d; ++c) m += D2V[ab + dd * c] * g[c];
        M[ab] = m;
      }
      for (int b = 0; b < d; ++b) {
        for (int a = 0; a < d; ++a) {
          double sum = 0.0;
          for (int c = 0; c < d; ++c) sum += M[a + d * c] * jt[c + d * b] + DV[a + d * c] * G[c + d * b];
          G_dot[a + d * b] = sum;
          check[lane(d + a + d * b)] += sum;
        }
      }
    }
  }
  double total = 0.0;
  for (int k = 0; k < kLanes; ++k) total += check[k];
  return total;
}

// One CVODES instance (and SUNContext) for blocks of a fixed number of
// points; owned by one thread, reused across its blocks with CVodeReInit and
// CVodeSensReInit.
//
// Nonlinear solver: fixed-point (functional) iteration, with no Anderson
// acceleration. The flow is non-stiff (h Lip(V) stays well below 1 at the
// steps the accuracy needs), so the Adams corrector converges in 1-3
// iterations of one RHS call each. Newton would need a linear solve per
// iteration for each of the P sensitivity systems: with the dense solver on
// the stacked (block*(d+d^2))-sized state that is O(n^2) per sensitivity per
// iteration, i.e. hundreds of times the cost of the sensitivity RHS itself.
class BlockIntegrator {
 public:
  BlockIntegrator(const CvodesFlowOptions& options, const VectorField& field, bool jacobian,
                  bool sensitivities, int num_points)
      : options_(options),
        field_(field),
        workspace_(field.NewWorkspace()),
        d_(field.Dim()),
        P_(field.NumParameters()),
        n_(num_points),
        jacobian_(jacobian),
        sensitivities_(sensitivities && P_ > 0),
        augmented_(sensitivities_ &&
                   options.sensitivity_method == CvodesSensitivityMethod::kAugmented),
        base_(jacobian ? d_ + d_ * d_ : d_),
        stride_(augmented_ ? base_ * (1 + P_) : base_),
        controlled_(augmented_ && !options.sensitivity_error_control ? base_ : stride_),
        v_(d_),
        DV_(d_ * d_),
        D2V_(d_ * d_ * d_),
        M_(d_ * d_) {
    try {
      Create();
    } catch (...) {
      Release();  // the destructor does not run for a half-built object
      throw;
    }
  }

  ~BlockIntegrator() { Release(); }

  BlockIntegrator(const BlockIntegrator&) = delete;
  BlockIntegrator& operator=(const BlockIntegrator&) = delete;

  int num_points() const { return n_; }

  // Integrates points [begin, begin + num_points()) of x to T and writes
  // their rows/columns of *outputs.
  void Integrate(const Eigen::Ref<const Eigen::MatrixXd>& x, int begin, FlowOutputs* outputs,
                 CvodesFlowStats* stats) {
    begin_ = begin;
    cvodes_error_.clear();
    cvodes_warning_.clear();
    rhs_error_.clear();
    double* y = NV_DATA_S(y_);
    if (augmented_) N_VConst(0.0, y_);  // s(0) = 0
    for (int i = 0; i < n_; ++i) {
      double* yi = y + static_cast<long>(i) * stride_;
      for (int a = 0; a < d_; ++a) yi[a] = x(a, begin + i);
      if (jacobian_) {
        for (int k = 0; k < d_ * d_; ++k) yi[d_ + k] = 0.0;
        for (int a = 0; a < d_; ++a) yi[d_ + a + d_ * a] = 1.0;
      }
    }
    Setup(CVodeReInit(memory_, 0.0, y_), "CVodeReInit");
    if (sensitivities_ && !augmented_) {
      for (int p = 0; p < P_; ++p) N_VConst(0.0, yS_[p]);
      Setup(CVodeSensReInit(memory_, ism_, yS_), "CVodeSensReInit");
    }
    const double T = options_.horizon;
    Setup(CVodeSetStopTime(memory_, T), "CVodeSetStopTime");

    t_point_stride = stride_;
    t_point_controlled = controlled_;
    sunrealtype t = 0.0;
    int flag = CVode(memory_, T, y_, &t, CV_NORMAL);
    if (flag < 0) Fail(flag);
    if (sensitivities_ && !augmented_) {
      flag = CVodeGetSens(memory_, &t, yS_);
      if (flag < 0) Fail(flag);
    }
    AccumulateStats(stats);
    WriteOutputs(outputs);
  }

 private:
  void Create() {
    if (SUNContext_Create(nullptr, &context_) != 0) Setup(-1, "SUNContext_Create");
    y_ = N_VNew_Serial(static_cast<sunindextype>(n_) * stride_, context_);
    if (!y_) Setup(-1, "N_VNew_Serial");
    // Clones (CVODES's internal vectors, the sensitivities, the nonlinear
    // solvers' vectors) copy the ops table, so this reaches every norm.
    fast_ops::Install(y_);
    if (options_.error_norm == CvodesErrorNorm::kPointMax) {
      y_->ops->nvwrmsnorm = PointMaxWrmsNorm;
    } else if (controlled_ < stride_) {
      y_->ops->nvwrmsnorm = ControlledBlockRmsNorm;
    }
    N_VConst(0.0, y_);

    memory_ = CVodeCreate(CV_ADAMS, context_);
    if (!memory_) Setup(-1, "CVodeCreate");
    Setup(CVodeSetErrHandlerFn(memory_, &BlockIntegrator::ErrorHandler, this),
          "CVodeSetErrHandlerFn");
    // Before CVodeInit, so that only max_order + 1 history arrays are allocated.
    Setup(CVodeSetMaxOrd(memory_, options_.max_order), "CVodeSetMaxOrd");
    Setup(CVodeInit(memory_, &BlockIntegrator::Rhs, 0.0, y_), "CVodeInit");
    if (augmented_) {
      Setup(CVodeWFtolerances(memory_, &BlockIntegrator::ErrorWeights), "CVodeWFtolerances");
    } else {
      Setup(CVodeSStolerances(memory_, options_.rtol, options_.atol), "CVodeSStolerances");
    }
    Setup(CVodeSetUserData(memory_, this), "CVodeSetUserData");
    Setup(CVodeSetMaxNumSteps(memory_, options_.max_steps), "CVodeSetMaxNumSteps");
    nonlinear_solver_ = SUNNonlinSol_FixedPoint(y_, 0, context_);
    if (!nonlinear_solver_) Setup(-1, "SUNNonlinSol_FixedPoint");
    Setup(CVodeSetNonlinearSolver(memory_, nonlinear_solver_), "CVodeSetNonlinearSolver");

    if (sensitivities_) {
      dV_.resize(static_cast<size_t>(d_) * P_);
      if (jacobian_) dDV_.resize(static_cast<size_t>(d_) * d_ * P_);
      s_ptr_.resize(P_);
      s_dot_ptr_.resize(P_);
    }
    if (augmented_ && n_ <= kStagePoints) {
      stage_dz_.resize(static_cast<size_t>(kStagePoints) * d_ * P_);
      if (jacobian_) stage_dJ_.resize(static_cast<size_t>(kStagePoints) * d_ * d_ * P_);
    }
    if (sensitivities_ && !augmented_) {
      yS_ = N_VCloneVectorArray(P_, y_);
      if (!yS_) Setup(-1, "N_VCloneVectorArray");
      for (int p = 0; p < P_; ++p) N_VConst(0.0, yS_[p]);
      const bool simultaneous =
          options_.sensitivity_method == CvodesSensitivityMethod::kSimultaneous;
      ism_ = simultaneous ? CV_SIMULTANEOUS : CV_STAGGERED;
      Setup(CVodeSensInit(memory_, P_, ism_, &BlockIntegrator::SensitivityRhs, yS_),
            "CVodeSensInit");
      const double srtol = options_.sensitivity_rtol > 0 ? options_.sensitivity_rtol : options_.rtol;
      const double satol = options_.sensitivity_atol > 0 ? options_.sensitivity_atol : options_.atol;
      sensitivity_atol_.assign(P_, satol);
      Setup(CVodeSensSStolerances(memory_, srtol, sensitivity_atol_.data()),
            "CVodeSensSStolerances");
      Setup(CVodeSetSensErrCon(memory_, options_.sensitivity_error_control ? SUNTRUE : SUNFALSE),
            "CVodeSetSensErrCon");
      sensitivity_solver_ =
          SUNNonlinSol_FixedPointSens(simultaneous ? P_ + 1 : P_, y_, 0, context_);
      if (!sensitivity_solver_) Setup(-1, "SUNNonlinSol_FixedPointSens");
      Setup(simultaneous ? CVodeSetNonlinearSolverSensSim(memory_, sensitivity_solver_)
                         : CVodeSetNonlinearSolverSensStg(memory_, sensitivity_solver_),
            "CVodeSetNonlinearSolverSens");
    }
  }

  void Release() {
    if (memory_) CVodeFree(&memory_);
    memory_ = nullptr;
    if (yS_) N_VDestroyVectorArray(yS_, P_);
    yS_ = nullptr;
    if (y_) N_VDestroy(y_);
    y_ = nullptr;
    if (nonlinear_solver_) SUNNonlinSolFree(nonlinear_solver_);
    nonlinear_solver_ = nullptr;
    if (sensitivity_solver_) SUNNonlinSolFree(sensitivity_solver_);
    sensitivity_solver_ = nullptr;
    if (context_) SUNContext_Free(&context_);
  }

  // Converts a failed setup call into a NumericalError (these fail only on
  // allocation failure or a programming error).
  void Setup(int flag, const char* call) {
    if (flag >= 0) return;
    std::ostringstream message;
    message << "CvodesFlow: " << call << " failed (flag " << flag << ")";
    if (!cvodes_error_.empty()) message << ": " << cvodes_error_;
    throw NumericalError(message.str());
  }

  [[noreturn]] void Fail(int flag) {
    sunrealtype t_reached = 0.0;
    CVodeGetCurrentTime(memory_, &t_reached);
    char* name = CVodeGetReturnFlagName(flag);
    std::ostringstream message;
    message.precision(10);
    message << "CvodesFlow: CVODES failed on points [" << begin_ << ", " << begin_ + n_ << ")";
    const int worst = WorstPoint();
    if (worst >= 0) message << " (largest local error estimate at point " << worst << ")";
    message << " at t = " << t_reached << " of T = " << options_.horizon << ": "
            << (name ? name : "unknown flag") << " (" << flag << ")";
    std::free(name);
    if (!cvodes_error_.empty()) message << ": " << cvodes_error_;
    if (!rhs_error_.empty()) message << "; " << rhs_error_;
    if (!cvodes_warning_.empty()) message << " [warning: " << cvodes_warning_ << "]";
    throw NumericalError(message.str());
  }

  // The point with the largest weighted local error estimate of the last
  // attempted step, or -1 when CVODES has none.
  int WorstPoint() {
    long steps = 0;
    CVodeGetNumSteps(memory_, &steps);
    N_Vector error = N_VClone(y_);
    N_Vector weight = N_VClone(y_);
    int worst = -1;
    if (error && weight && CVodeGetEstLocalErrors(memory_, error) == CV_SUCCESS &&
        CVodeGetErrWeights(memory_, weight) == CV_SUCCESS) {
      const double* e = NV_DATA_S(error);
      const double* w = NV_DATA_S(weight);
      double largest = -1.0;
      for (int i = 0; i < n_; ++i) {
        double sum = 0.0;
        for (int k = 0; k < controlled_; ++k) {
          const double ek = e[static_cast<long>(i) * stride_ + k] * w[static_cast<long>(i) * stride_ + k];
          sum += ek * ek;
        }
        if (std::isnan(sum)) sum = std::numeric_limits<double>::infinity();
        if (sum > largest) {
          largest = sum;
          worst = begin_ + i;
        }
      }
      if (largest <= 0.0) worst = -1;
    }
    if (error) N_VDestroy(error);
    if (weight) N_VDestroy(weight);
    return worst;
  }

  void AccumulateStats(CvodesFlowStats* stats) const {
    if (!stats) return;
    long steps = 0, rhs = 0, test_failures = 0, conv_failures = 0;
    CVodeGetNumSteps(memory_, &steps);
    CVodeGetNumRhsEvals(memory_, &rhs);
    CVodeGetNumErrTestFails(memory_, &test_failures);
    CVodeGetNumNonlinSolvConvFails(memory_, &conv_failures);
    stats->num_blocks += 1;
    stats->steps += steps;
    stats->max_block_steps = std::max(stats->max_block_steps, steps);
    stats->rhs_evaluations += rhs;
    stats->error_test_failures += test_failures;
    stats->nonlinear_convergence_failures += conv_failures;
    if (augmented_) {
      stats->sensitivity_rhs_evaluations += rhs;  // every RHS call is a sensitivity RHS
    } else if (sensitivities_) {
      long sens_rhs = 0, sens_test_failures = 0, sens_conv_failures = 0;
      CVodeGetSensNumRhsEvals(memory_, &sens_rhs);
      CVodeGetSensNumErrTestFails(memory_, &sens_test_failures);
      CVodeGetSensNumNonlinSolvConvFails(memory_, &sens_conv_failures);
      stats->sensitivity_rhs_evaluations += sens_rhs;
      stats->error_test_failures += sens_test_failures;
      stats->nonlinear_convergence_failures += sens_conv_failures;
    }
  }


 public:
  // Writes the staged sensitivity rows (see WriteOutputs) to *outputs.
  void Flush(FlowOutputs* outputs) {
    if (stage_count_ == 0) return;
    const int dd = d_ * d_;
    const long rows_z = static_cast<long>(kStagePoints) * d_;
    const long rows_J = static_cast<long>(kStagePoints) * dd;
    for (int p = 0; p < P_; ++p) {
      const double* from = stage_dz_.data() + rows_z * p;
      std::copy(from, from + static_cast<long>(stage_count_) * d_,
                outputs->dz_dtheta.col(p).data() + static_cast<long>(d_) * stage_begin_);
      if (jacobian_) {
        const double* fromJ = stage_dJ_.data() + rows_J * p;
        std::copy(fromJ, fromJ + static_cast<long>(stage_count_) * dd,
                  outputs->dJ_dtheta.col(p).data() + static_cast<long>(dd) * stage_begin_);
      }
    }
    stage_count_ = 0;
  }

 private:
  // Augmented sensitivities of blocks of at most kStagePoints points are
  // staged for up to kStagePoints consecutive points, so that each output
  // column gets one contiguous piece per flush instead of one scattered
  // write per point (the columns are d*N and d*d*N doubles apart: one
  // page, and one TLB miss, per column per point otherwise). Call Flush
  // after the last block.
  void WriteOutputs(FlowOutputs* outputs) {
    const double* y = NV_DATA_S(y_);
    const int dd = d_ * d_;
    bool finite = true;
    for (int i = 0; i < n_; ++i) {
      const double* yi = y + static_cast<long>(i) * stride_;
      for (int a = 0; a < d_; ++a) outputs->z(a, begin_ + i) = yi[a];
      if (jacobian_)
        for (int k = 0; k < dd; ++k) outputs->J(k, begin_ + i) = yi[d_ + k];
      for (int k = 0; k < base_; ++k) finite = finite && std::isfinite(yi[k]);
    }
    if (augmented_ && n_ <= kStagePoints) {
      if (stage_count_ > 0 &&
          (begin_ != stage_begin_ + stage_count_ || stage_count_ + n_ > kStagePoints))
        Flush(outputs);
      if (stage_count_ == 0) stage_begin_ = begin_;
      const long rows_z = static_cast<long>(kStagePoints) * d_;
      const long rows_J = static_cast<long>(kStagePoints) * dd;
      for (int i = 0; i < n_; ++i) {
        const double* yi = y + static_cast<long>(i) * stride_;
        const long slot = stage_count_ + i;
        for (int p = 0; p < P_; ++p) {
          const double* si = yi + static_cast<long>(base_) * (1 + p);
          double* dz = stage_dz_.data() + rows_z * p + d_ * slot;
          for (int a = 0; a < d_; ++a) dz[a] = si[a];
          if (jacobian_) {
            double* dJ = stage_dJ_.data() + rows_J * p + dd * slot;
            for (int k = 0; k < dd; ++k) dJ[k] = si[d_ + k];
          }
        }
        finite = finite && AllFinite(yi + base_, stride_ - base_);
      }
      stage_count_ += n_;
    } else if (augmented_) {
      // Point by point: each point's sensitivities are contiguous in y.
      for (int i = 0; i < n_; ++i) {
        const double* yi = y + static_cast<long>(i) * stride_;
        const long point = begin_ + i;
        for (int p = 0; p < P_; ++p) {
          const double* si = yi + static_cast<long>(base_) * (1 + p);
          double* dz = outputs->dz_dtheta.col(p).data() + d_ * point;
          for (int a = 0; a < d_; ++a) dz[a] = si[a];
          if (jacobian_) {
            double* dJ = outputs->dJ_dtheta.col(p).data() + dd * point;
            for (int k = 0; k < dd; ++k) dJ[k] = si[d_ + k];
          }
        }
        finite = finite && AllFinite(yi + base_, stride_ - base_);
      }
    } else if (sensitivities_) {
      for (int p = 0; p < P_; ++p) {
        const double* sp = NV_DATA_S(yS_[p]);
        double* dz = outputs->dz_dtheta.col(p).data();
        double* dJ = jacobian_ ? outputs->dJ_dtheta.col(p).data() : nullptr;
        for (int i = 0; i < n_; ++i) {
          const double* si = sp + static_cast<long>(i) * stride_;
          const long point = begin_ + i;
          for (int a = 0; a < d_; ++a) dz[d_ * point + a] = si[a];
          if (dJ)
            for (int k = 0; k < dd; ++k) dJ[dd * point + k] = si[d_ + k];
          for (int k = 0; k < stride_; ++k) finite = finite && std::isfinite(si[k]);
        }
      }
    }
    if (!finite) {
      std::ostringstream message;
      message << "CvodesFlow: CVODES reached T = " << options_.horizon
              << " with non-finite results on points [" << begin_ << ", " << begin_ + n_ << ")";
      throw NumericalError(message.str());
    }
  }

  static void ErrorHandler(int error_code, const char* module, const char* function, char* msg,
                           void* user_data) {
    auto* self = static_cast<BlockIntegrator*>(user_data);
    std::string text = std::string(module ? module : "") + "::" + (function ? function : "") +
                       ": " + (msg ? msg : "");
    if (error_code == CV_WARNING) {
      if (self->cvodes_warning_.empty()) self->cvodes_warning_ = text;
    } else {
      self->cvodes_error_ = text;
    }
  }

  void RecordNonFinite(const char* what, int i, double t, const double* yi) {
    std::ostringstream message;
    message.precision(10);
    message << "the field's " << what << " is not finite at point " << begin_ + i << ", t = " << t
            << ", gamma = (";
    for (int a = 0; a < d_; ++a) message << (a ? ", " : "") << yi[a];
    message << ")";
    rhs_error_ = message.str();
  }

  template <int kD>
  int StateRhs(double t, const double* y, double* ydot) {
    for (int i = 0; i < n_; ++i) {
      const double* yi = y + static_cast<long>(i) * stride_;
      double* out = ydot + static_cast<long>(i) * stride_;
      field_.Evaluate(yi, out, jacobian_ ? DV_.data() : nullptr, nullptr, *workspace_);
      if (jacobian_) VariationalRhs<kD>(d_, DV_.data(), yi + d_, out + d_);
      double check = 0.0;
      for (int k = 0; k < stride_; ++k) check += out[k];
      // Recoverable: a too-long trial step may have left the field's domain
      // of sane values; CVODES retries shorter and fails if it persists.
      if (!std::isfinite(check)) {
        RecordNonFinite("value", i, t, yi);
        return 1;
      }
    }
    return 0;
  }

  // The augmented state's right-hand side: per point, the state part as in
  // StateRhs and all P sensitivities (contiguous after it) from one field
  // evaluation with D2V and one ParameterJacobian.
  template <int kD, bool kJacobian>
  int AugmentedRhs(double t, const double* y, double* ydot) {
    for (int i = 0; i < n_; ++i) {
      const long offset = static_cast<long>(i) * stride_;
      const double* yi = y + offset;
      double* out = ydot + offset;
      field_.Evaluate(yi, out, DV_.data(), kJacobian ? D2V_.data() : nullptr, *workspace_);
      if constexpr (kJacobian) VariationalRhs<kD>(d_, DV_.data(), yi + d_, out + d_);
      double check = 0.0;
      for (int k = 0; k < base_; ++k) check += out[k];
      if (!std::isfinite(check)) {
        RecordNonFinite("value", i, t, yi);
        return 1;
      }
      field_.ParameterJacobian(yi, dV_.data(), kJacobian ? dDV_.data() : nullptr, *workspace_);
      check = PointSensitivityRhs<kD, kJacobian>(
          d_, P_, offset, DV_.data(), D2V_.data(), yi + d_, dV_.data(),
          kJacobian ? dDV_.data() : nullptr, nullptr, nullptr, M_.data(), y + base_, ydot + base_,
          base_);
      if (!std::isfinite(check)) {
        RecordNonFinite("parameter sensitivity right-hand side", i, t, yi);
        return 1;
      }
    }
    return 0;
  }

  // Error weights of the augmented state, w = 1 / (rtol |y| + atol): the
  // state part with rtol/atol; the sensitivities with the sensitivity
  // tolerances under error control, else 0 (they are never read: the norms
  // stop at controlled_ entries per point).
  static int ErrorWeights(N_Vector y, N_Vector ewt, void* user_data) {
    auto* self = static_cast<BlockIntegrator*>(user_data);
    const CvodesFlowOptions& o = self->options_;
    const double srtol = o.sensitivity_rtol > 0 ? o.sensitivity_rtol : o.rtol;
    const double satol = o.sensitivity_atol > 0 ? o.sensitivity_atol : o.atol;
    const double* yd = NV_DATA_S(y);
    double* w = NV_DATA_S(ewt);
    const bool zero_rest = self->controlled_ < self->stride_ && w != self->zeroed_weights_;
    for (int i = 0; i < self->n_; ++i) {
      const long i0 = static_cast<long>(i) * self->stride_;
      for (int k = 0; k < self->base_; ++k) w[i0 + k] = 1.0 / (o.rtol * std::abs(yd[i0 + k]) + o.atol);
      if (self->controlled_ == self->stride_) {
        for (long k = self->base_; k < self->stride_; ++k)
          w[i0 + k] = 1.0 / (srtol * std::abs(yd[i0 + k]) + satol);
      } else if (zero_rest) {
        std::fill(w + i0 + self->base_, w + i0 + self->stride_, 0.0);
      }
    }
    if (zero_rest) self->zeroed_weights_ = w;
    return 0;
  }

  template <int kD, bool kJacobian>
  int SensitivityRhsImpl(double t, const double* y, N_Vector* yS, N_Vector* ySdot) {
    for (int p = 0; p < P_; ++p) {
      s_ptr_[p] = NV_DATA_S(yS[p]);
      s_dot_ptr_[p] = NV_DATA_S(ySdot[p]);
    }
    for (int i = 0; i < n_; ++i) {
      const double* yi = y + static_cast<long>(i) * stride_;
      field_.Evaluate(yi, v_.data(), DV_.data(), kJacobian ? D2V_.data() : nullptr, *workspace_);
      field_.ParameterJacobian(yi, dV_.data(), kJacobian ? dDV_.data() : nullptr, *workspace_);
      const double check = PointSensitivityRhs<kD, kJacobian>(
          d_, P_, static_cast<long>(i) * stride_, DV_.data(), D2V_.data(), yi + d_, dV_.data(),
          kJacobian ? dDV_.data() : nullptr, s_ptr_.data(), s_dot_ptr_.data(), M_.data());
      if (!std::isfinite(check)) {
        RecordNonFinite("parameter sensitivity right-hand side", i, t, yi);
        return 1;
      }
    }
    return 0;
  }

  template <int kD>
  int SensitivityRhsDim(double t, const double* y, N_Vector* yS, N_Vector* ySdot) {
    return jacobian_ ? SensitivityRhsImpl<kD, true>(t, y, yS, ySdot)
                     : SensitivityRhsImpl<kD, false>(t, y, yS, ySdot);
  }

  static int Rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* user_data) {
    auto* self = static_cast<BlockIntegrator*>(user_data);
    try {
      if (self->augmented_) {
        const bool J = self->jacobian_;
        switch (self->d_) {
          case 1: return J ? self->AugmentedRhs<1, true>(t, NV_DATA_S(y), NV_DATA_S(ydot))
                           : self->AugmentedRhs<1, false>(t, NV_DATA_S(y), NV_DATA_S(ydot));
          case 2: return J ? self->AugmentedRhs<2, true>(t, NV_DATA_S(y), NV_DATA_S(ydot))
                           : self->AugmentedRhs<2, false>(t, NV_DATA_S(y), NV_DATA_S(ydot));
          case 3: return J ? self->AugmentedRhs<3, true>(t, NV_DATA_S(y), NV_DATA_S(ydot))
                           : self->AugmentedRhs<3, false>(t, NV_DATA_S(y), NV_DATA_S(ydot));
          default: return J ? self->AugmentedRhs<0, true>(t, NV_DATA_S(y), NV_DATA_S(ydot))
                            : self->AugmentedRhs<0, false>(t, NV_DATA_S(y), NV_DATA_S(ydot));
        }
      }
      switch (self->d_) {
        case 1: return self->StateRhs<1>(t, NV_DATA_S(y), NV_DATA_S(ydot));
        case 2: return self->StateRhs<2>(t, NV_DATA_S(y), NV_DATA_S(ydot));
        case 3: return self->StateRhs<3>(t, NV_DATA_S(y), NV_DATA_S(ydot));
        default: return self->StateRhs<0>(t, NV_DATA_S(y), NV_DATA_S(ydot));
      }
    } catch (const std::exception& e) {
      // Exceptions must not unwind through CVODES's C frames.
      self->rhs_error_ = std::string("the field threw: ") + e.what();
    } catch (...) {
      self->rhs_error_ = "the field threw an unknown exception";
    }
    return -1;
  }

  static int SensitivityRhs(int, sunrealtype t, N_Vector y, N_Vector, N_Vector* yS,
                            N_Vector* ySdot, void* user_data, N_Vector, N_Vector) {
    auto* self = static_cast<BlockIntegrator*>(user_data);
    try {
      switch (self->d_) {
        case 1: return self->SensitivityRhsDim<1>(t, NV_DATA_S(y), yS, ySdot);
        case 2: return self->SensitivityRhsDim<2>(t, NV_DATA_S(y), yS, ySdot);
        case 3: return self->SensitivityRhsDim<3>(t, NV_DATA_S(y), yS, ySdot);
        default: return self->SensitivityRhsDim<0>(t, NV_DATA_S(y), yS, ySdot);
      }
    } catch (const std::exception& e) {
      self->rhs_error_ = std::string("the field threw: ") + e.what();
    } catch (...) {
      self->rhs_error_ = "the field threw an unknown exception";
    }
    return -1;
  }

  const CvodesFlowOptions& options_;
  const VectorField& field_;
  std::unique_ptr<VectorField::Workspace> workspace_;
  const int d_;
  const int P_;
  const int n_;
  const bool jacobian_;
  const bool sensitivities_;
  const bool augmented_;   // sensitivities appended to the state (kAugmented)
  const int base_;         // gamma (and J) per point: d or d + d*d
  const int stride_;       // per point in y: base_, or base_ * (1 + P) augmented
  const int controlled_;   // leading entries per point under error control
  const double* zeroed_weights_ = nullptr;  // the ewt data whose tail is zeroed
  static constexpr int kStagePoints = 8;
  std::vector<double> stage_dz_, stage_dJ_;  // (kStagePoints d) x P, (kStagePoints d d) x P
  int stage_begin_ = 0, stage_count_ = 0;
  int ism_ = CV_STAGGERED;
  int begin_ = 0;

  SUNContext context_ = nullptr;
  void* memory_ = nullptr;
  N_Vector y_ = nullptr;
  N_Vector* yS_ = nullptr;
  SUNNonlinearSolver nonlinear_solver_ = nullptr;
  SUNNonlinearSolver sensitivity_solver_ = nullptr;

  std::vector<double> v_, DV_, D2V_, M_, dV_, dDV_;
  std::vector<double> sensitivity_atol_;
  std::vector<double*> s_ptr_, s_dot_ptr_;
  std::string cvodes_error_, cvodes_warning_, rhs_error_;
};

}  // namespace

CvodesFlow::CvodesFlow(const CvodesFlowOptions& options) : options_(options) {
  std::string error;
  if (!options_.IsValid(&error)) throw InputError(error);
}

void CvodesFlowStats::Accumulate(const CvodesFlowStats& other) {
  num_blocks += other.num_blocks;
  steps += other.steps;
  max_block_steps = std::max(max_block_steps, other.max_block_steps);
  rhs_evaluations += other.rhs_evaluations;
  sensitivity_rhs_evaluations += other.sensitivity_rhs_evaluations;
  error_test_failures += other.error_test_failures;
  nonlinear_convergence_failures += other.nonlinear_convergence_failures;
}

void CvodesFlow::Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                          const FlowRequest& request, FlowOutputs* outputs) const {
  Evaluate(field, x, request, outputs, nullptr);
}

void CvodesFlow::Evaluate(const VectorField& field, const Eigen::Ref<const Eigen::MatrixXd>& x,
                          const FlowRequest& request, FlowOutputs* outputs,
                          CvodesFlowStats* stats) const {
  if (request.jacobian && request.parameter_sensitivities && !request.jacobian_sensitivities) {
    // The augmented system carries dJ/dtheta whenever it carries J, so J and
    // dz/dtheta come from two integrations, which together cost far less.
    FlowRequest positions = request;
    positions.jacobian = false;
    Evaluate(field, x, positions, outputs, stats);
    FlowRequest jacobian_only;
    FlowOutputs jacobian_outputs;
    CvodesFlowStats jacobian_stats;
    Evaluate(field, x, jacobian_only, &jacobian_outputs, stats ? &jacobian_stats : nullptr);
    outputs->J = std::move(jacobian_outputs.J);
    if (stats) stats->Accumulate(jacobian_stats);
    return;
  }
  const int d = field.Dim();
  if (x.rows() != d) {
    throw InputError("CvodesFlow: points have " + std::to_string(x.rows()) +
                     " rows, the field '" + field.Name() + "' has dimension " + std::to_string(d));
  }
  const int N = static_cast<int>(x.cols());
  for (int i = 0; i < N; ++i) {
    if (!x.col(i).allFinite()) {
      throw InputError("CvodesFlow: point " + std::to_string(i) + " is not finite");
    }
  }
  const int P = field.NumParameters();
  const bool jacobian = request.jacobian;
  const bool sensitivities = request.parameter_sensitivities;

  outputs->z.resize(d, N);
  outputs->J.resize(jacobian ? d * d : 0, jacobian ? N : 0);
  outputs->dz_dtheta.resize(sensitivities ? d * N : 0, sensitivities ? P : 0);
  outputs->dJ_dtheta.resize(sensitivities && jacobian ? d * d * N : 0,
                            sensitivities && jacobian ? P : 0);
  if (stats) *stats = CvodesFlowStats();

  if (options_.horizon == 0.0) {
    // CVODES refuses tout == t0; the time-0 flow is the identity.
    outputs->z = x;
    if (jacobian) {
      outputs->J.setZero();
      for (int a = 0; a < d; ++a) outputs->J.row(a + d * a).setOnes();
    }
    outputs->dz_dtheta.setZero();
    outputs->dJ_dtheta.setZero();
    return;
  }
  if (N == 0) return;

  // Blocks depend on N and points_per_block only: the larger ones first, so
  // that a thread's contiguous run of blocks changes size at most once.
  const int block_size =
      sensitivities && P > 0 && options_.sensitivity_method == CvodesSensitivityMethod::kAugmented
          ? options_.sensitivity_points_per_block
          : options_.points_per_block;
  const int num_blocks = (N + block_size - 1) / block_size;
  const int base = N / num_blocks;
  const int larger = N % num_blocks;
  auto block_begin = [&](int k) { return k * base + std::min(k, larger); };

  const int num_threads = std::max(1, std::min(options_.num_threads, num_blocks));
  std::vector<CvodesFlowStats> thread_stats(num_threads);
  ParallelFor(num_blocks, num_threads, [&](int first, int last, int thread) {
    std::unique_ptr<BlockIntegrator> integrator;
    for (int k = first; k < last; ++k) {
      const int begin = block_begin(k);
      const int size = block_begin(k + 1) - begin;
      if (!integrator || integrator->num_points() != size) {
        if (integrator) integrator->Flush(outputs);
        integrator.reset();
        integrator = std::make_unique<BlockIntegrator>(options_, field, jacobian, sensitivities,
                                                       size);
      }
      integrator->Integrate(x, begin, outputs, &thread_stats[thread]);
    }
    if (integrator) integrator->Flush(outputs);
  });
  if (stats) {
    for (const auto& s : thread_stats) stats->Accumulate(s);
  }
}

Eigen::MatrixXd CvodesFlow::Inverse(const VectorField& field,
                                    const Eigen::Ref<const Eigen::MatrixXd>& z) const {
  CvodesFlowOptions backward = options_;
  backward.horizon = -options_.horizon;
  FlowRequest request;
  request.jacobian = false;
  FlowOutputs outputs;
  CvodesFlow(backward).Evaluate(field, z, request, &outputs);
  return outputs.z;
}

}  // namespace diffeoflow
