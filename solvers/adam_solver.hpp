#pragma once
// Adam (Kingma & Ba 2015, Algorithm 1) on any FitProblem, with exact
// gradients from FitProblem::CostAndGradient:
//
//   g_k     = grad C_B(theta_{k-1})       (C_B: cost of the step's blocks B)
//   m_k     = beta1 m_{k-1} + (1 - beta1) g_k
//   v_k     = beta2 v_{k-1} + (1 - beta2) g_k .* g_k
//   theta_k = theta_{k-1} - lr (m_k / (1 - beta1^k)) ./ (sqrt(v_k / (1 - beta2^k)) + eps)
//
// Full batch (batch_blocks = 0): one step per epoch on all blocks, the
// seed's setting (5000 full-batch epochs). Minibatch (batch_blocks = B > 0):
// each epoch permutes the block indices 0..NumBlocks()-1 and takes steps on
// consecutive runs of B blocks (the last run may be shorter). The gradient
// is the plain sum over the chosen blocks (no averaging; Adam is invariant to
// a constant gradient scale up to eps).
//
// Shuffle (reproducible on every standard library): std::mt19937_64 seeded
// with `seed` (its output sequence is fixed by the C++ standard), one
// generator for the whole run; Fisher-Yates from the back,
//   for i = n-1 .. 1:  j = uniform integer in [0, i];  swap(order[i], order[j])
// with j drawn by rejection (Lemire): draw r until r >= 2^64 mod (i+1), then
// j = r mod (i+1). (std::uniform_int_distribution and std::shuffle are
// implementation-defined, hence not used.)
//
// Checks, at the start of every epoch and after the last one, on the full
// cost C(theta) (full batch: free, it comes with the gradient; minibatch: one
// extra Jacobian-free FitProblem::Cost per epoch):
//   - C not finite, or the problem's evaluation fails -> kNumericalFailure
//   - C > divergence_factor * C(theta_0)                -> kDiverged
// In both cases theta is reset to the best iterate checked (the lowest full
// cost, the earliest on ties) and the message names the epoch and the cost of
// both. A non-finite minibatch cost/gradient inside an epoch is a
// kNumericalFailure too. A diverged run whose best iterate improved on
// theta_0 is usable (SolverSummary::IsSolutionUsable): Adam can climb away
// from a good iterate before the cost explodes, and the best one is what a
// checkpointing training loop would keep.
// Convergence (optional, full batch only): |grad C|_inf <= gradient_tolerance.
#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "problems/losses/fit_problem.hpp"
#include "solvers/solver_summary.hpp"

namespace diffeoflow {

struct AdamOptions {
  // 1e-3: the default of Kingma & Ba and of PyTorch/Keras (the seed used
  // PyTorch's Adam). Scale-dependent: tune per problem.
  double learning_rate = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-8;
  int epochs = 5000;               // the seed's budget
  int batch_blocks = 0;            // 0: full batch; else blocks per step
  std::uint64_t seed = 0;          // shuffle seed (minibatch only)
  double divergence_factor = 1e6;  // kDiverged when C > factor * C(theta_0)
  double gradient_tolerance = 0.0; // 0: disabled; full batch only
  int log_every = 1;               // log every k epochs (and the last)
  IterationObserver on_iteration;  // empty: none

  bool IsValid(std::string* error) const;
};

// Minimises problem's cost from *theta; *theta holds the result (or the best
// iterate on kDiverged / kNumericalFailure). Throws InputError for
// invalid options or a theta of the wrong size.
SolverSummary SolveAdam(const FitProblem& problem, const AdamOptions& options,
                        Eigen::VectorXd* theta);

// The shuffle described above, exposed for tests: permutes *order in place.
void FisherYatesShuffle(std::mt19937_64& rng, std::vector<int>* order);

}  // namespace diffeoflow
