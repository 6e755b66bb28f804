#include "problems/losses/barrier_term.hpp"

#include <cmath>
#include <utility>

namespace diffeoflow {

BarrierTerm::BarrierTerm(Eigen::MatrixXd points, const CollocationOptions& collocation, double c,
                         const Flow& flow, int points_per_block)
    : points_(std::move(points), points_per_block),
      barrier_weight_(collocation.barrier_weight),
      det_floor_(collocation.det_floor),
      c_(c),
      flow_(flow) {}

std::string BarrierTerm::BlockName(int, int global_block) const {
  return IndexedBlockName("barrier", global_block);
}

void BarrierTerm::EvaluateBlock(int block, const TermInput& input, double* residuals,
                                Eigen::MatrixXd* jacobian) const {
  const PointRange& range = points_.Range(block);
  const VectorField& field = *input.field;
  const int d = field.Dim();
  const int P = input.num_parameters;
  const int P_field = field.NumParameters();
  const double scale = std::sqrt(barrier_weight_ * c_);
  const double floor = det_floor_;
  const auto points = points_.Points(block);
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

class BarrierTerm::Sweep final : public PointSweep {
 public:
  Sweep(const BarrierTerm& term, int d, int num_threads)
      : d_(d),
        weight_(term.barrier_weight_ * term.c_),
        floor_(term.det_floor_),
        cofactors_(num_threads, Eigen::MatrixXd(d, d)) {}

  bool Cotangent(int thread, int, const double*, const double* J, double* z_bar, double* J_bar,
                 double* cost) override {
    const int d = d_;
    Eigen::MatrixXd& cofactors = cofactors_[thread];
    // Only det J enters C.
    Eigen::Map<Eigen::VectorXd>(z_bar, d).setZero();
    Eigen::Map<Eigen::MatrixXd> Jb(J_bar, d, d);
    const double gap = floor_ - DeterminantAndCofactors(J, d, cofactors.data());
    if (gap > 0.0) {
      *cost = 0.5 * weight_ * gap * gap;
      Jb = (-weight_ * gap) * cofactors;
    } else {
      Jb.setZero();
    }
    return true;
  }

  void Finish(const TermInput&, double*) override {}

 private:
  int d_;
  double weight_;  // barrier_weight c
  double floor_;
  std::vector<Eigen::MatrixXd> cofactors_;  // per thread
};

std::unique_ptr<PointSweep> BarrierTerm::NewSweep(const std::vector<int>&,
                                                  const TermInput& input,
                                                  int num_threads) const {
  return std::make_unique<Sweep>(*this, input.field->Dim(), num_threads);
}

}  // namespace diffeoflow
