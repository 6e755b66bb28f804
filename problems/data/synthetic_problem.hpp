#pragma once
// An embedded synthetic problem with a known answer (shape name "synthetic").
//
// Ground truth: a latent linear system zdot = -z (A = I, z* = 0) pulled back
// through an analytic diffeomorphism phi of the plane, phi(x*) = 0:
//   y  = x - x*
//   u  = (y1, y2 + a sin(b y1))            shear S1
//   z  = (u1 + c sin(k u2), u2)            shear S2;     phi = S2 o S1 o shift
// Each shear is a diffeomorphism of R^2 for any a, b, c, k, with closed-form
// inverse
//   u = (z1 - c sin(k z2), z2),  y = (u1, u2 - a sin(b u1)),  x = y + x*.
// Jacobian (det J = 1):
//   J = [[1 + (c k cos(k u2)) (a b cos(b y1)),  c k cos(k u2)],
//        [a b cos(b y1),                        1           ]]
// The true system is the natural gradient system of docs/design.md §1.3 with d = phi:
//   f(x) = -J(x)^-1 phi(x),    x(t) = phi^-1( exp(-t) phi(x0) ).
//
// Demonstrations: kNumDemos demos of kNumPoints samples, t_j = j kDt from 0,
// starting at phi^-1(r (cos th_i, sin th_i)). Velocities are ANALYTIC,
// xdot_j = f(x_j) (not forward differences; the last one is f(x_last),
// about 5e-5 in size, not zero). The demos end near, not at, the goal
// (|x_last - x*| ~ r exp(-9.95) ~ 2e-5). All points lie in [-0.5, 0.5]^2;
// the Normalisation is the identity (min = -0.5, max = 0.5).
//
// Storage: points are 2-vectors; J is a 2 x 2 Eigen matrix.
#include <Eigen/Core>

#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

struct SyntheticProblem {
  static constexpr int kNumDemos = 7;
  static constexpr int kNumPoints = 200;
  static constexpr double kDt = 0.05;
  // Warp parameters a, b, c, k and start radius r (latent units).
  static constexpr double kA = 0.15, kB = 6.0, kC = 0.1, kK = 5.0;
  static constexpr double kRadius = 0.4;
  static constexpr double kFirstAngleDeg = 95.0, kAngleStepDeg = 18.0;

  static Eigen::Vector2d Goal();                                    // x* = (0.1, -0.1)
  static Eigen::Vector2d Warp(const Eigen::Vector2d& x);            // z = phi(x)
  static Eigen::Vector2d WarpInverse(const Eigen::Vector2d& z);     // x = phi^-1(z)
  static Eigen::Matrix2d WarpJacobian(const Eigen::Vector2d& x);    // J = dphi/dx
  // f(x) = -J(x)^-1 phi(x).
  static Eigen::Vector2d GroundTruthVelocity(const Eigen::Vector2d& x);
  // x(t) = phi^-1(exp(-t) phi(x0)), the exact flow of f.
  static Eigen::Vector2d GroundTruthRollout(const Eigen::Vector2d& x0, double t);
  // The demonstrations described above.
  static DemonstrationSet Demonstrations();
};

// Free-function spellings used by tests and experiments.
inline Eigen::Vector2d SyntheticGroundTruthVelocity(const Eigen::Vector2d& x) {
  return SyntheticProblem::GroundTruthVelocity(x);
}
inline DemonstrationSet SyntheticDemonstrations() { return SyntheticProblem::Demonstrations(); }

}  // namespace diffeoflow
