#pragma once
// Checks shared by the vector-field tests (rff, igk, mlp): every derivative a
// VectorField offers against central differences of the field's own values,
// plus consistency between the entry points.
//
// Error measure: max |analytic - numeric| / scale, with scale the largest of
// |numeric| and |g| (the differenced function itself), so that the check is
// relative even where a field is tiny (IGK far from its centres) and the
// rounding error eps |g| / h of the difference stays under control.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "integrators/vector_field.hpp"
#include "tests/support/finite_difference.hpp"

namespace diffeoflow::testing {

inline ::testing::AssertionResult RelativelyNear(const Eigen::MatrixXd& analytic,
                                                 const Eigen::MatrixXd& numeric,
                                                 double function_scale, double tol) {
  const double scale =
      std::max({numeric.cwiseAbs().maxCoeff(), function_scale, 1e-300});
  // DerivativesNear is absolute below 1: hand it quantities of order 1.
  return DerivativesNear(analytic / scale, numeric / scale, tol);
}

struct FieldValues {
  Eigen::VectorXd v;
  Eigen::MatrixXd DV;   // d x d
  Eigen::MatrixXd D2V;  // (d*d) x d: column c holds d(DV)/ds_c, vectorised
};

inline FieldValues EvaluateAll(const VectorField& field, const Eigen::VectorXd& s,
                               VectorField::Workspace& ws) {
  const int d = field.Dim();
  FieldValues out{Eigen::VectorXd(d), Eigen::MatrixXd(d, d), Eigen::MatrixXd(d * d, d)};
  field.Evaluate(s.data(), out.v.data(), out.DV.data(), out.D2V.data(), ws);
  return out;
}

// DV and D2V against central differences in s, and the entry points with
// fewer outputs against the full one.
inline void CheckStateDerivatives(const VectorField& field, const Eigen::VectorXd& s, double h,
                                  double tol) {
  const int d = field.Dim();
  auto ws = field.NewWorkspace();
  const FieldValues all = EvaluateAll(field, s, *ws);

  auto value_of_s = [&](const Eigen::VectorXd& y) {
    Eigen::VectorXd out(d);
    field.Evaluate(y.data(), out.data(), nullptr, nullptr, *ws);
    return out;
  };
  auto jacobian_of_s = [&](const Eigen::VectorXd& y) {
    Eigen::VectorXd value(d), out(d * d);
    field.Evaluate(y.data(), value.data(), out.data(), nullptr, *ws);
    return out;
  };
  EXPECT_TRUE(RelativelyNear(all.DV, CentralDifferenceJacobian(value_of_s, s, h),
                             all.v.cwiseAbs().maxCoeff(), tol))
      << "DV at s = " << s.transpose();
  EXPECT_TRUE(RelativelyNear(all.D2V, CentralDifferenceJacobian(jacobian_of_s, s, h),
                             all.DV.cwiseAbs().maxCoeff(), tol))
      << "D2V at s = " << s.transpose();

  // Fast paths (value only; value and DV) agree with the full evaluation up
  // to summation order: 1e-13 relative to the largest term's scale.
  Eigen::VectorXd v_only(d), v_dv(d);
  Eigen::MatrixXd DV_only(d, d);
  field.Evaluate(s.data(), v_only.data(), nullptr, nullptr, *ws);
  field.Evaluate(s.data(), v_dv.data(), DV_only.data(), nullptr, *ws);
  const double v_scale = std::max(1e-300, all.v.cwiseAbs().maxCoeff());
  const double dv_scale = std::max(1e-300, all.DV.cwiseAbs().maxCoeff());
  EXPECT_LE((v_only - all.v).cwiseAbs().maxCoeff(), 1e-13 * std::max(v_scale, dv_scale));
  EXPECT_LE((v_dv - all.v).cwiseAbs().maxCoeff(), 1e-13 * std::max(v_scale, dv_scale));
  EXPECT_LE((DV_only - all.DV).cwiseAbs().maxCoeff(), 1e-13 * std::max(v_scale, dv_scale));
}

// dV/dtheta and dDV/dtheta against central differences in theta, and the
// reverse-mode gradient against the dense Jacobians (with and without DV_bar,
// accumulating onto a non-zero theta_bar).
inline void CheckParameterDerivatives(const VectorField& field, const Eigen::VectorXd& s,
                                      double h, double tol) {
  const int d = field.Dim();
  const int P = field.NumParameters();
  auto ws = field.NewWorkspace();
  Eigen::MatrixXd dV(d, P), dDV(d * d, P);
  field.ParameterJacobian(s.data(), dV.data(), dDV.data(), *ws);
  const FieldValues all = EvaluateAll(field, s, *ws);

  auto probe = field.Clone();
  const Eigen::VectorXd theta = field.Parameters();
  auto value_of_theta = [&](const Eigen::VectorXd& p) {
    probe->SetParameters(p);
    Eigen::VectorXd out(d);
    probe->Evaluate(s.data(), out.data(), nullptr, nullptr, *ws);
    return out;
  };
  auto jacobian_of_theta = [&](const Eigen::VectorXd& p) {
    probe->SetParameters(p);
    Eigen::VectorXd value(d), out(d * d);
    probe->Evaluate(s.data(), value.data(), out.data(), nullptr, *ws);
    return out;
  };
  EXPECT_TRUE(RelativelyNear(dV, CentralDifferenceJacobian(value_of_theta, theta, h),
                             all.v.cwiseAbs().maxCoeff(), tol))
      << "dV/dtheta at s = " << s.transpose();
  EXPECT_TRUE(RelativelyNear(dDV, CentralDifferenceJacobian(jacobian_of_theta, theta, h),
                             all.DV.cwiseAbs().maxCoeff(), tol))
      << "dDV/dtheta at s = " << s.transpose();

  // Only one of the two requested.
  Eigen::MatrixXd dV_only(d, P), dDV_only(d * d, P);
  field.ParameterJacobian(s.data(), dV_only.data(), nullptr, *ws);
  field.ParameterJacobian(s.data(), nullptr, dDV_only.data(), *ws);
  EXPECT_EQ((dV_only - dV).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((dDV_only - dDV).cwiseAbs().maxCoeff(), 0.0);

  // Reverse mode: identical maths, different association: 1e-13 relative.
  std::mt19937_64 rng(99);
  std::normal_distribution<double> normal;
  Eigen::VectorXd v_bar(d), DV_bar(d * d), start(P);
  for (int k = 0; k < d; ++k) v_bar[k] = normal(rng);
  for (int k = 0; k < d * d; ++k) DV_bar[k] = normal(rng);
  for (int k = 0; k < P; ++k) start[k] = normal(rng);
  Eigen::VectorXd grad = start;
  field.AccumulateParameterGradient(s.data(), v_bar.data(), DV_bar.data(), grad.data(), *ws);
  const Eigen::VectorXd expected = start + dV.transpose() * v_bar + dDV.transpose() * DV_bar;
  const double scale = 1.0 + (dV.transpose() * v_bar).cwiseAbs().maxCoeff() +
                       (dDV.transpose() * DV_bar).cwiseAbs().maxCoeff();
  EXPECT_LE((grad - expected).cwiseAbs().maxCoeff(), 1e-13 * scale) << "reverse mode with DV_bar";
  grad = start;
  field.AccumulateParameterGradient(s.data(), v_bar.data(), nullptr, grad.data(), *ws);
  EXPECT_LE((grad - (start + dV.transpose() * v_bar)).cwiseAbs().maxCoeff(), 1e-13 * scale)
      << "reverse mode without DV_bar";
}

// The state adjoint (VectorField::AccumulateAdjoint):
//   s_bar += grad_s [ v_bar^T V(s) + sum_ab DV_bar(a,b) DV(a,b)(s) ]
// against central differences of that scalar in s (h and tol as for DV, the
// same differencing of the same values), against DV^T v_bar + D2V^T DV_bar
// from Evaluate and against the base-class default (both 1e-13 relative:
// identical maths, different association); its theta_bar against
// AccumulateParameterGradient (1e-13 relative). Both accumulate onto
// non-zero starting values; DV_bar = nullptr drops the D2V term.
inline void CheckStateAdjoint(const VectorField& field, const Eigen::VectorXd& s, double h,
                              double tol) {
  const int d = field.Dim();
  const int P = field.NumParameters();
  auto ws = field.NewWorkspace();
  const FieldValues all = EvaluateAll(field, s, *ws);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal;
  Eigen::VectorXd v_bar(d), DV_bar(d * d), s_start(d), theta_start(P);
  for (int k = 0; k < d; ++k) v_bar[k] = normal(rng);
  for (int k = 0; k < d * d; ++k) DV_bar[k] = normal(rng);
  for (int k = 0; k < d; ++k) s_start[k] = normal(rng);
  for (int k = 0; k < P; ++k) theta_start[k] = normal(rng);

  for (const bool with_DV_bar : {true, false}) {
    const double* DV_bar_ptr = with_DV_bar ? DV_bar.data() : nullptr;
    auto scalar_of_s = [&](const Eigen::VectorXd& y) {
      Eigen::VectorXd value(d), jac(d * d);
      field.Evaluate(y.data(), value.data(), jac.data(), nullptr, *ws);
      Eigen::VectorXd out(1);
      out[0] = v_bar.dot(value) + (with_DV_bar ? DV_bar.dot(jac) : 0.0);
      return out;
    };
    // From s_bar = 0 for the comparisons (far IGK points have gradients of
    // ~1e-13 that a start of O(1) would swamp), then from s_start: it must
    // add onto it.
    Eigen::VectorXd s_grad = Eigen::VectorXd::Zero(d), theta_bar = theta_start;
    field.AccumulateAdjoint(s.data(), v_bar.data(), DV_bar_ptr, s_grad.data(), theta_bar.data(),
                            *ws);
    Eigen::VectorXd s_bar = s_start, theta_unused = theta_start;
    field.AccumulateAdjoint(s.data(), v_bar.data(), DV_bar_ptr, s_bar.data(),
                            theta_unused.data(), *ws);
    EXPECT_LE((s_bar - s_start - s_grad).cwiseAbs().maxCoeff(),
              4e-16 * (s_start.cwiseAbs().maxCoeff() + s_grad.cwiseAbs().maxCoeff()))
        << "AccumulateAdjoint adds onto s_bar";
    const double g_scale = std::abs(scalar_of_s(s)[0]);
    EXPECT_TRUE(RelativelyNear(s_grad.transpose(), CentralDifferenceJacobian(scalar_of_s, s, h),
                               g_scale, tol))
        << "s_bar (DV_bar " << (with_DV_bar ? "given" : "null") << ") at s = " << s.transpose();

    Eigen::VectorXd expected = all.DV.transpose() * v_bar;
    if (with_DV_bar) expected += all.D2V.transpose() * DV_bar;
    const double s_scale = 1.0 + (all.DV.transpose() * v_bar).cwiseAbs().maxCoeff() +
                           (all.D2V.transpose() * DV_bar).cwiseAbs().maxCoeff();
    EXPECT_LE((s_grad - expected).cwiseAbs().maxCoeff(), 1e-13 * s_scale)
        << "s_bar vs DV^T v_bar + D2V^T DV_bar";

    Eigen::VectorXd s_bar_default = Eigen::VectorXd::Zero(d), theta_bar_default = theta_start;
    field.VectorField::AccumulateAdjoint(s.data(), v_bar.data(), DV_bar_ptr,
                                         s_bar_default.data(), theta_bar_default.data(), *ws);
    EXPECT_LE((s_grad - s_bar_default).cwiseAbs().maxCoeff(), 1e-13 * s_scale)
        << "override vs VectorField's default";

    Eigen::VectorXd theta_expected = theta_start;
    field.AccumulateParameterGradient(s.data(), v_bar.data(), DV_bar_ptr, theta_expected.data(),
                                      *ws);
    const double t_scale = 1.0 + (theta_expected - theta_start).cwiseAbs().maxCoeff();
    EXPECT_LE((theta_bar - theta_expected).cwiseAbs().maxCoeff(), 1e-13 * t_scale)
        << "theta_bar vs AccumulateParameterGradient";
    EXPECT_LE((theta_bar_default - theta_expected).cwiseAbs().maxCoeff(), 1e-13 * t_scale)
        << "default theta_bar vs AccumulateParameterGradient";

    // The tape: slot 1 recorded at s between records at other states gives
    // AccumulateAdjoint's numbers bit for bit (same operations), and
    // EvaluateForTape gives Evaluate's v and DV.
    auto tape = field.NewTapeWorkspace(3);
    Eigen::VectorXd v_tape(d), s_other = s;
    Eigen::MatrixXd DV_tape(d, d);
    s_other[0] += 0.25;
    field.EvaluateForTape(s_other.data(), v_tape.data(), DV_tape.data(), 0, *tape);
    field.EvaluateForTape(s.data(), v_tape.data(), DV_tape.data(), 1, *tape);
    Eigen::VectorXd v_dv(d);
    Eigen::MatrixXd DV_only(d, d);
    field.Evaluate(s.data(), v_dv.data(), DV_only.data(), nullptr, *ws);
    EXPECT_EQ(v_tape, v_dv);
    EXPECT_EQ(DV_tape, DV_only);
    field.EvaluateForTape(s_other.data(), v_tape.data(), DV_tape.data(), 2, *tape);
    Eigen::VectorXd s_bar_tape = Eigen::VectorXd::Zero(d), theta_bar_tape = theta_start;
    field.AccumulateAdjointFromTape(s.data(), v_bar.data(), DV_bar_ptr, s_bar_tape.data(),
                                    theta_bar_tape.data(), 1, *tape);
    EXPECT_EQ(s_bar_tape, s_grad) << "tape vs AccumulateAdjoint";
    EXPECT_EQ(theta_bar_tape, theta_bar) << "tape vs AccumulateAdjoint";
  }
}

// Random points: `near` inside [-0.5, 0.5]^d and `far` with |s| ~ 3..5.
inline std::vector<Eigen::VectorXd> TestPoints(int d, int near, int far, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(-0.5, 0.5);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> radius(3.0, 5.0);
  std::vector<Eigen::VectorXd> points;
  for (int k = 0; k < near; ++k) {
    Eigen::VectorXd s(d);
    for (int b = 0; b < d; ++b) s[b] = unit(rng);
    points.push_back(s);
  }
  for (int k = 0; k < far; ++k) {
    Eigen::VectorXd s(d);
    for (int b = 0; b < d; ++b) s[b] = normal(rng);
    points.push_back(s * (radius(rng) / s.norm()));
  }
  return points;
}

inline Eigen::VectorXd RandomParameters(int P, double scale, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, scale);
  Eigen::VectorXd theta(P);
  for (int k = 0; k < P; ++k) theta[k] = normal(rng);
  return theta;
}

}  // namespace diffeoflow::testing
