#include "problems/losses/velocity_term.hpp"

#include <Eigen/LU>
#include <stdexcept>
#include <utility>

#include "problems/model/natural_gradient_system.hpp"

namespace diffeoflow {

void VelocityTerm::EvaluateBlock(int block, const TermInput& input, double* residuals,
                                 Eigen::MatrixXd* jacobian) const {
  const PointRange& range = x_.Range(block);
  const int d = input.field->Dim();
  const NaturalGradientSystem system(*input.field, flow_, goal_, *input.latent);
  Eigen::MatrixXd f;
  system.VelocityAndSensitivities(x_.Points(block), &f, jacobian);
  Eigen::Map<Eigen::MatrixXd>(residuals, d, range.count) =
      x_dot_.middleCols(range.begin, range.count) - f;
  if (jacobian) *jacobian = -*jacobian;
}

class VelocityTerm::Sweep final : public PointSweep {
 public:
  Sweep(const VelocityTerm& term, const std::vector<int>& blocks, const TermInput& input,
        int num_threads)
      : term_(term), A_(input.latent->A()), d_(input.field->Dim()), z_star_(d_) {
    n_ = 0;
    for (int block : blocks) n_ += term.x_.Count(block);
    x_dot_.resize(d_, n_);
    int column = 0;
    for (int block : blocks) {
      const PointRange& range = term.x_.Range(block);
      x_dot_.middleCols(column, range.count) = term.x_dot_.middleCols(range.begin, range.count);
      column += range.count;
    }
    term.flow_.NewPointEvaluator(*input.field)->Evaluate(term.goal_.data(), z_star_.data(),
                                                         nullptr);
    scratch_.assign(num_threads, Scratch(d_));
    e_bar_all_ = Eigen::MatrixXd::Zero(d_, n_);
    u_bar_all_.resize(d_, n_);
    e_all_.resize(d_, n_);
  }

  bool Cotangent(int thread, int i, const double* z, const double* J_data, double* z_bar,
                 double* J_bar, double* cost) override {
    const int d = d_;
    Scratch& s = scratch_[thread];
    Eigen::Map<Eigen::VectorXd> zb(z_bar, d);
    Eigen::Map<Eigen::MatrixXd> Jb(J_bar, d, d);
    s.J = Eigen::Map<const Eigen::MatrixXd>(J_data, d, d);
    s.lu.compute(s.J);
    if (IsSingularJacobian(s.J, s.lu.determinant())) return false;
    s.e = Eigen::Map<const Eigen::VectorXd>(z, d) - z_star_;
    s.u.noalias() = A_ * s.e;
    s.g = s.lu.solve(s.u);
    s.r = x_dot_.col(i) + s.g;  // xdot - f with f = -g
    *cost = 0.5 * s.r.squaredNorm();
    s.u_bar = s.lu.transpose().solve(s.r);
    Jb.noalias() = -s.u_bar * s.g.transpose();
    zb.noalias() = A_.transpose() * s.u_bar;  // z_bar_i = e_bar_i
    e_bar_all_.col(i) = zb;
    u_bar_all_.col(i) = s.u_bar;
    e_all_.col(i) = s.e;
    return true;
  }

  void Finish(const TermInput& input, double* gradient) override {
    const int P_field = input.field->NumParameters();
    Eigen::Map<Eigen::VectorXd> grad(gradient, input.num_parameters);
    Eigen::VectorXd z_star_bar = Eigen::VectorXd::Zero(d_);
    Eigen::MatrixXd A_bar = Eigen::MatrixXd::Zero(d_, d_);
    for (int i = 0; i < n_; ++i) {
      z_star_bar -= e_bar_all_.col(i);
      A_bar.noalias() += u_bar_all_.col(i) * e_all_.col(i).transpose();
    }
    if (n_ > 0) {
      // The goal's adjoint: z* enters every e_i; its J does not enter C.
      Eigen::VectorXd theta_bar_goal;
      term_.flow_.Adjoint(*input.field, term_.goal_, z_star_bar, Eigen::MatrixXd(),
                          &theta_bar_goal);
      grad.head(P_field) += theta_bar_goal;
    }
    const LatentDynamics& latent = *input.latent;
    for (int k = 0; k < latent.NumParameters(); ++k) {
      grad[P_field + k] += (A_bar.array() * latent.DerivativeOfA(k).array()).sum();
    }
  }

 private:
  // Per-thread, so that no point allocates.
  struct Scratch {
    explicit Scratch(int d) : J(d, d), lu(d), e(d), u(d), g(d), r(d), u_bar(d) {}
    Eigen::MatrixXd J;
    Eigen::PartialPivLU<Eigen::MatrixXd> lu;
    Eigen::VectorXd e, u, g, r, u_bar;
  };

  const VelocityTerm& term_;
  const Eigen::MatrixXd& A_;
  int d_;
  int n_;                   // the chosen blocks' points
  Eigen::MatrixXd x_dot_;   // d x n, their velocities
  Eigen::VectorXd z_star_;
  std::vector<Scratch> scratch_;
  Eigen::MatrixXd e_bar_all_, u_bar_all_, e_all_;  // d x n, per point
};

std::unique_ptr<PointSweep> VelocityTerm::NewSweep(const std::vector<int>& blocks,
                                                   const TermInput& input,
                                                   int num_threads) const {
  if (input.latent->has_rate()) {
    throw std::invalid_argument("VelocityTerm: the adjoint gradient does not cover the latent rate");
  }
  return std::make_unique<Sweep>(*this, blocks, input, num_threads);
}

}  // namespace diffeoflow
