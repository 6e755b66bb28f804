#pragma once
// One term of a least-squares fit problem, C_term(theta) = 1/2 sum_b |r_b(theta)|^2 over the
// term's own blocks, composed with others into one FitProblem by TermSumProblem the way
// residual blocks are composed into a ceres::Problem: the problem numbers the blocks of all
// its terms one after the other and asks each block of the term that owns it.
//
// theta = [field parameters (P_field), latent parameters (L of A)]: a term sees the field and
// the latent dynamics already set to theta (TermInput), or theta alone when it needs no model
// (NeedsModel() false, e.g. a quadratic in theta_field).
//
// Storage: EvaluateBlock writes BlockSize(b) residuals and, when asked, resizes and fills the
// Jacobian dr_b/dtheta COLUMN-major, BlockSize(b) x P (the problem converts it to the
// row-major layout of FitProblem and checks that it is finite).
//
// Gradients. The gradient of any block is J_b^T r_b from EvaluateBlock; a term may offer a
// cheaper reverse mode instead, asked through the As... accessors below (null: none):
//   PointCotangentGradient  dC/dtheta through the flow's reverse sweep: the term's points x_i
//                           go through ONE Flow::FusedAdjoint call together with the other
//                           such terms' points, each term forming the cotangents
//                           (z_bar_i, J_bar_i) = dC/d(z_i, J_i) from that sweep's z_i, J_i;
//   FieldGradient           dC/dtheta_field from the field alone
//                           (VectorField::AccumulateParameterGradient), no flow;
//   ThetaGradient           dC/dtheta in closed form from theta.
// The capabilities add to the cost and gradient in an order fixed by TermSumProblem, so that
// the result is the same bits on every call and for any thread count.
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

// What a block is evaluated at. field and latent are set to theta (null when the term does not
// NeedsModel()); num_parameters is P, the width of the Jacobian.
struct TermInput {
  const double* theta = nullptr;
  int num_parameters = 0;
  const VectorField* field = nullptr;
  const LatentDynamics* latent = nullptr;
};

// Consecutive points [begin, begin + count) of a term's point set.
struct PointRange {
  int begin;
  int count;
};

// A term's points (d x n) in blocks of per_block consecutive points, in order (the last block
// may be shorter): what every term over a point set shares.
class PointBlocks {
 public:
  PointBlocks(Eigen::MatrixXd points, int per_block);
  int NumBlocks() const { return static_cast<int>(ranges_.size()); }
  const PointRange& Range(int block) const { return ranges_[block]; }
  int Count(int block) const { return ranges_[block].count; }
  // The block's points, d x Count(block).
  Eigen::Ref<const Eigen::MatrixXd> Points(int block) const {
    return points_.middleCols(ranges_[block].begin, ranges_[block].count);
  }
  const Eigen::MatrixXd& All() const { return points_; }

 private:
  Eigen::MatrixXd points_;
  std::vector<PointRange> ranges_;
};

// "name[global_block]": block names carry the index of the block in the whole problem, which
// is what a solver's log refers to.
std::string IndexedBlockName(const std::string& name, int global_block);

class PointCotangentGradient;
class FieldGradient;
class ThetaGradient;

class ResidualTerm {
 public:
  virtual ~ResidualTerm() = default;

  virtual int NumBlocks() const = 0;
  virtual int BlockSize(int block) const = 0;
  // global_block: the block's index in the problem (see IndexedBlockName).
  virtual std::string BlockName(int block, int global_block) const = 0;
  // False when EvaluateBlock reads input.theta alone, so the problem need not clone the field.
  virtual bool NeedsModel() const { return true; }
  // Throws NumericalError on a folded map or a failed flow (the problem reports false then);
  // thread-safe, as FitProblem::EvaluateBlock.
  virtual void EvaluateBlock(int block, const TermInput& input, double* residuals,
                             Eigen::MatrixXd* jacobian) const = 0;

  virtual const PointCotangentGradient* AsPointCotangentGradient() const { return nullptr; }
  virtual const FieldGradient* AsFieldGradient() const { return nullptr; }
  virtual const ThetaGradient* AsThetaGradient() const { return nullptr; }
};

// A term's share of one fused reverse sweep, made for the blocks chosen in one
// CostAndGradient call (its state lives here, not in the const term).
class PointSweep {
 public:
  virtual ~PointSweep() = default;
  // Point i of this share (the chosen blocks' points in the order chosen) from the flow's z_i
  // and J_i (d x d, column-major): writes z_bar_i, J_bar_i and, when the point adds to C, its
  // cost (*cost is zero before the call). Called concurrently on the flow's threads (thread in
  // [0, num_threads)); writes per-point or per-thread state only. False aborts the sweep.
  virtual bool Cotangent(int thread, int i, const double* z, const double* J, double* z_bar,
                         double* J_bar, double* cost) = 0;
  // After the sweep, once the flow's theta_bar is in gradient (P entries): the part of the
  // gradient that does not go through the points' cotangents.
  virtual void Finish(const TermInput& input, double* gradient) = 0;
};

class PointCotangentGradient {
 public:
  virtual ~PointCotangentGradient() = default;
  // The term's points by block: what the flow runs the sweep on.
  virtual const PointBlocks& BlockPoints() const = 0;
  // blocks: this term's blocks in the order chosen, possibly none (a block listed twice counts
  // twice); the sweep's points are theirs in that order. Made before the flow runs, so it may
  // evaluate what every cotangent needs (z* for the velocity term). May throw NumericalError.
  virtual std::unique_ptr<PointSweep> NewSweep(const std::vector<int>& blocks,
                                               const TermInput& input, int num_threads) const = 0;
};

class FieldGradient {
 public:
  virtual ~FieldGradient() = default;
  // Adds the blocks' cost to *cost and dC/dtheta_field to theta_bar (P_field entries), blocks in
  // the order given.
  virtual void AddCostAndFieldGradient(const std::vector<int>& blocks, const VectorField& field,
                                       double* cost, double* theta_bar) const = 0;
};

class ThetaGradient {
 public:
  virtual ~ThetaGradient() = default;
  // Adds the block's cost to *cost and its gradient to gradient (P entries).
  virtual void AddCostAndGradient(int block, const double* theta, double* cost,
                                  double* gradient) const = 0;
};

// What the data terms R1 and R2 share: N stacked demonstration points and
// their velocities, the goal, the flow, and blocks of points_per_block
// consecutive points ("<name>[k]", d residuals a point).
class DemonstrationPointTerm : public ResidualTerm {
 public:
  int NumBlocks() const override { return x_.NumBlocks(); }
  int BlockSize(int block) const override;
  std::string BlockName(int block, int global_block) const override;

 protected:
  // x, x_dot: d x N stacked positions and velocities. flow must outlive the term.
  DemonstrationPointTerm(std::string name, Eigen::MatrixXd x, Eigen::MatrixXd x_dot,
                         Eigen::VectorXd goal, const Flow& flow, int points_per_block);

  std::string name_;
  PointBlocks x_;          // d x N
  Eigen::MatrixXd x_dot_;  // d x N
  Eigen::VectorXd goal_;
  const Flow& flow_;
};

}  // namespace diffeoflow
