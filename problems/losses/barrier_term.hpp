#pragma once
// The determinant barrier on points s_k (docs/design.md §2.4): the collocation layout's points
// and any extra ones (e.g. where a fitted map was found below det_floor), with the layout's
// scale c = N / n,
//
//   barrier_weight c/2 sum_k max(0, det_floor - det J(s_k))^2,
//
// one residual sqrt(barrier_weight c) max(0, det_floor - det J(s_k)) per point, in blocks of
// points_per_block points ("barrier[k]"). It is C^1 in theta; where active its Jacobian is
//   -sqrt(barrier_weight c) sum_ab cof(J)_ab dJ_ab/dtheta          (DeterminantAndCofactors)
// from the flow's sensitivities, asked for only when some point of the block is active (the
// barrier is inactive almost everywhere in a good fit).
//
// Gradient by reverse mode (PointCotangentGradient): at each point, z_bar = 0 and
//   J_bar = -barrier_weight c max(0, det_floor - det J) cof(J),
// in the same Flow::FusedAdjoint call as the velocity term's points.
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "integrators/flow.hpp"
#include "problems/losses/collocation.hpp"
#include "problems/losses/residual_term.hpp"

namespace diffeoflow {

class BarrierTerm final : public ResidualTerm, public PointCotangentGradient {
 public:
  // points: d x n_barrier. flow must outlive the term.
  BarrierTerm(Eigen::MatrixXd points, const CollocationOptions& collocation, double c,
              const Flow& flow, int points_per_block);

  int NumBlocks() const override { return points_.NumBlocks(); }
  int BlockSize(int block) const override { return points_.Count(block); }
  std::string BlockName(int block, int global_block) const override;
  void EvaluateBlock(int block, const TermInput& input, double* residuals,
                     Eigen::MatrixXd* jacobian) const override;
  const PointCotangentGradient* AsPointCotangentGradient() const override { return this; }

  const PointBlocks& BlockPoints() const override { return points_; }
  std::unique_ptr<PointSweep> NewSweep(const std::vector<int>& blocks, const TermInput& input,
                                       int num_threads) const override;

 private:
  class Sweep;

  PointBlocks points_;  // d x n_barrier
  double barrier_weight_;
  double det_floor_;
  double c_;
  const Flow& flow_;
};

}  // namespace diffeoflow
