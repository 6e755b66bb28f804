#include "problems/losses/term_sum_problem.hpp"

#include <cassert>
#include <cmath>
#include <numeric>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

TermSumProblem::TermSumProblem(const VectorField& field, const LatentDynamics& latent,
                               const Flow& flow, bool reverse_mode)
    : field_(field.Clone()), latent_(latent), flow_(flow), reverse_mode_(reverse_mode) {}

void TermSumProblem::AddTerm(std::unique_ptr<ResidualTerm> term) {
  const int t = static_cast<int>(terms_.size());
  for (int block = 0; block < term->NumBlocks(); ++block) blocks_.push_back({t, block});
  terms_.push_back(std::move(term));
}

int TermSumProblem::NumParameters() const {
  return field_->NumParameters() + latent_.NumParameters();
}

int TermSumProblem::NumBlocks() const { return static_cast<int>(blocks_.size()); }

int TermSumProblem::BlockSize(int block) const {
  const BlockRef& ref = blocks_[block];
  return terms_[ref.term]->BlockSize(ref.block);
}

std::string TermSumProblem::BlockName(int block) const {
  const BlockRef& ref = blocks_[block];
  return terms_[ref.term]->BlockName(ref.block, block);
}

Eigen::VectorXd TermSumProblem::InitialParameters() const {
  Eigen::VectorXd theta(NumParameters());
  theta << field_->Parameters(), latent_.Parameters();
  return theta;
}

TermSumProblem::ModelAtTheta TermSumProblem::SetTo(const double* theta) const {
  const int P_field = field_->NumParameters();
  ModelAtTheta model{field_->Clone(), latent_};
  model.field->SetParameters(Eigen::Map<const Eigen::VectorXd>(theta, P_field));
  model.latent.SetParameters(
      Eigen::Map<const Eigen::VectorXd>(theta + P_field, model.latent.NumParameters()));
  return model;
}

bool TermSumProblem::EvaluateBlock(int block, const double* theta, double* residuals,
                                   double* jacobian_row_major) const {
  const int P = NumParameters();
  const int rows = BlockSize(block);
  Eigen::MatrixXd jacobian;
  Eigen::MatrixXd* wanted = jacobian_row_major ? &jacobian : nullptr;
  const BlockRef& ref = blocks_[block];
  const ResidualTerm& term = *terms_[ref.term];
  try {
    if (!term.NeedsModel()) {
      term.EvaluateBlock(ref.block, TermInput{theta, P, nullptr, nullptr}, residuals, wanted);
    } else {
      const ModelAtTheta model = SetTo(theta);
      term.EvaluateBlock(ref.block, TermInput{theta, P, model.field.get(), &model.latent},
                         residuals, wanted);
    }
  } catch (const NumericalError&) {
    // A folded map or a failed integration: the solver rejects this theta.
    return false;
  }
  if (!Eigen::Map<const Eigen::VectorXd>(residuals, rows).allFinite()) return false;
  if (jacobian_row_major) {
    if (!jacobian.allFinite()) return false;
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        jacobian_row_major, rows, P) = jacobian;
  }
  return true;
}

bool TermSumProblem::CostAndGradient(const std::vector<int>& blocks, const double* theta,
                                     double* cost, double* gradient) const {
  if (!reverse_mode_ || !flow_.HasAdjoint()) {
    return FitProblem::CostAndGradient(blocks, theta, cost, gradient);
  }
  if (blocks.empty()) {
    std::vector<int> all(NumBlocks());
    std::iota(all.begin(), all.end(), 0);
    return ReverseCostAndGradient(all, theta, cost, gradient);
  }
  return ReverseCostAndGradient(blocks, theta, cost, gradient);
}

bool TermSumProblem::ReverseCostAndGradient(const std::vector<int>& chosen, const double* theta,
                                            double* cost, double* gradient) const {
  const int d = field_->Dim();
  const int P = NumParameters();
  const int P_field = field_->NumParameters();
  const int num_terms = static_cast<int>(terms_.size());
  Eigen::Map<Eigen::VectorXd> grad(gradient, P);
  grad.setZero();
  *cost = 0.0;

  // A block listed twice counts twice, as in the default J^T r sum.
  std::vector<std::vector<int>> term_blocks(num_terms);  // the waiting blocks, per term
  int num_points = 0;
  bool field_gradient = false;
  for (int b : chosen) {
    assert(b >= 0 && b < NumBlocks());
    const BlockRef& ref = blocks_[b];
    const ResidualTerm& term = *terms_[ref.term];
    if (const PointCotangentGradient* points = term.AsPointCotangentGradient()) {
      term_blocks[ref.term].push_back(ref.block);
      num_points += points->BlockPoints().Count(ref.block);
    } else if (term.AsFieldGradient() != nullptr) {
      term_blocks[ref.term].push_back(ref.block);
      field_gradient = true;
    } else if (const ThetaGradient* direct = term.AsThetaGradient()) {
      direct->AddCostAndGradient(ref.block, theta, cost, gradient);
    } else {
      const int rows = BlockSize(b);
      Eigen::VectorXd r(rows);
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> jacobian(rows, P);
      if (!EvaluateBlock(b, theta, r.data(), jacobian.data())) return false;
      *cost += 0.5 * r.squaredNorm();
      grad.noalias() += jacobian.transpose() * r;
    }
  }
  if (num_points == 0 && !field_gradient) return std::isfinite(*cost) && grad.allFinite();

  const ModelAtTheta model = SetTo(theta);
  const VectorField* field = model.field.get();
  const TermInput input{theta, P, field, &model.latent};

  if (field_gradient) {
    Eigen::VectorXd theta_bar = Eigen::VectorXd::Zero(P_field);
    for (int t = 0; t < num_terms; ++t) {
      const FieldGradient* direct = terms_[t]->AsFieldGradient();
      if (direct != nullptr && !term_blocks[t].empty()) {
        direct->AddCostAndFieldGradient(term_blocks[t], *field, cost, theta_bar.data());
      }
    }
    grad.head(P_field) += theta_bar;
  }
  if (num_points == 0) return std::isfinite(*cost) && grad.allFinite();

  Eigen::MatrixXd points(d, num_points);
  std::vector<int> sweep_terms;   // the point terms, in term order
  std::vector<int> offsets = {0};  // sweep_terms[s] owns columns [offsets[s], offsets[s + 1])
  for (int t = 0; t < num_terms; ++t) {
    const PointCotangentGradient* point_term = terms_[t]->AsPointCotangentGradient();
    if (point_term == nullptr) continue;
    const PointBlocks& blocks = point_term->BlockPoints();
    int column = offsets.back();
    for (int block : term_blocks[t]) {
      const int count = blocks.Count(block);
      points.middleCols(column, count) = blocks.Points(block);
      column += count;
    }
    sweep_terms.push_back(t);
    offsets.push_back(column);
  }

  try {
    std::vector<std::unique_ptr<PointSweep>> sweeps;
    for (int t : sweep_terms) {
      sweeps.push_back(terms_[t]->AsPointCotangentGradient()->NewSweep(term_blocks[t], input,
                                                                       flow_.NumThreads()));
    }
    // Per-point costs, summed afterwards in point order (bit-identical for any thread count).
    Eigen::VectorXd point_cost = Eigen::VectorXd::Zero(num_points);
    auto cotangent = [&](int thread, int i, const double* z, const double* J, double* z_bar,
                         double* J_bar) {
      int s = 0;
      while (i >= offsets[s + 1]) ++s;
      return sweeps[s]->Cotangent(thread, i - offsets[s], z, J, z_bar, J_bar, &point_cost[i]);
    };
    Eigen::VectorXd theta_bar;
    if (!flow_.FusedAdjoint(*field, points, /*jacobian=*/true, cotangent, &theta_bar)) {
      return false;  // e.g. a singular J at some data point
    }
    double point_cost_sum = 0.0;
    for (int i = 0; i < num_points; ++i) point_cost_sum += point_cost[i];
    *cost += point_cost_sum;
    grad.head(P_field) += theta_bar;
    for (const std::unique_ptr<PointSweep>& sweep : sweeps) sweep->Finish(input, gradient);
  } catch (const NumericalError&) {
    // A failed integration: the solver rejects this theta.
    return false;
  }
  return std::isfinite(*cost) && grad.allFinite();
}

}  // namespace diffeoflow
