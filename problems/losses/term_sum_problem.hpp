#pragma once
// A FitProblem that is a sum of residual terms (problems/losses/residual_term.hpp) over
// theta = [field parameters, latent parameters (L of A)]:
//
//   C(theta) = sum_t C_t(theta),   C_t = 1/2 sum_{b in t} |r_b(theta)|^2,
//
// with the blocks of the terms numbered in the order the terms were added. EvaluateBlock sets
// a clone of the field and a copy of the latent dynamics to theta and asks the owning term.
//
// CostAndGradient, in reverse mode (on, and the flow has one: Flow::HasAdjoint), composes the
// terms' capabilities over the chosen blocks in this order, which fixes the rounding:
//   1. in the order chosen, each block with a ThetaGradient, or else without any capability
//      (J_b^T r_b of its Jacobian); the blocks of the other two capabilities wait;
//   2. the FieldGradient terms, in term order, on their chosen blocks, into one theta_bar
//      added to the gradient;
//   3. ONE Flow::FusedAdjoint over the points of every PointCotangentGradient term (term
//      order; within a term its chosen blocks in the order chosen); the per-point costs are
//      summed in point order, then the flow's theta_bar is added, then each term's
//      PointSweep::Finish in term order.
// Steps 2 and 3 are skipped (and no field is cloned) when no block of theirs was chosen. Each
// point term makes its sweep whenever step 3 runs, even with none of its blocks chosen, so
// that what it evaluates before the sweep (the velocity term's z*) can fail the call the same
// way whichever points were chosen. The result is the same bits for any thread count of the
// flow (costs and cotangent parts are summed in point order, see ExplicitRkFlow).
// Out of reverse mode, FitProblem's J^T r over all blocks.
#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "integrators/flow.hpp"
#include "integrators/vector_field.hpp"
#include "problems/losses/fit_problem.hpp"
#include "problems/losses/residual_term.hpp"
#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

class TermSumProblem : public FitProblem {
 public:
  // Keeps a clone of field (its parameters and latent's are the starting point, see
  // InitialParameters) and a reference to flow, which must outlive it and runs the reverse
  // sweep. reverse_mode: whether CostAndGradient uses the terms' reverse capabilities (when
  // the flow has a reverse mode) or J^T r throughout, whose rounding differs.
  TermSumProblem(const VectorField& field, const LatentDynamics& latent, const Flow& flow,
                 bool reverse_mode);

  // Appends term's blocks after those of the terms added before.
  void AddTerm(std::unique_ptr<ResidualTerm> term);

  int NumParameters() const override;
  int NumBlocks() const override;
  int BlockSize(int block) const override;
  std::string BlockName(int block) const override;
  bool EvaluateBlock(int block, const double* theta, double* residuals,
                     double* jacobian_row_major) const override;
  // Returns false (never throws for numerical trouble) on a failed block, a singular J, a failed
  // flow or a non-finite result.
  bool CostAndGradient(const std::vector<int>& blocks, const double* theta, double* cost,
                       double* gradient) const override;

  // theta of the field and latent dynamics given to the constructor.
  Eigen::VectorXd InitialParameters() const;
  int NumFieldParameters() const { return field_->NumParameters(); }

 protected:
  const VectorField& field() const { return *field_; }

 private:
  struct BlockRef {
    int term;
    int block;  // the term's own block index
  };

  // The field (a clone) and the latent dynamics set to theta.
  struct ModelAtTheta {
    std::unique_ptr<VectorField> field;
    LatentDynamics latent;
  };
  ModelAtTheta SetTo(const double* theta) const;

  // The reverse-mode gradient of the header; chosen holds block indices.
  bool ReverseCostAndGradient(const std::vector<int>& chosen, const double* theta, double* cost,
                              double* gradient) const;

  std::unique_ptr<VectorField> field_;
  LatentDynamics latent_;
  const Flow& flow_;
  bool reverse_mode_;
  std::vector<std::unique_ptr<ResidualTerm>> terms_;
  std::vector<BlockRef> blocks_;
};

}  // namespace diffeoflow
