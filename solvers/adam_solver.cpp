#include "solvers/adam_solver.hpp"

#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>

#include "integrators/base/errors.hpp"

namespace diffeoflow {

bool AdamOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (!(learning_rate > 0) || !std::isfinite(learning_rate))
    return fail("learning_rate must be positive and finite");
  if (!(beta1 >= 0 && beta1 < 1)) return fail("beta1 must be in [0, 1)");
  if (!(beta2 >= 0 && beta2 < 1)) return fail("beta2 must be in [0, 1)");
  if (!(epsilon > 0)) return fail("epsilon must be positive");
  if (epochs < 0) return fail("epochs must be >= 0");
  if (batch_blocks < 0) return fail("batch_blocks must be >= 0 (0 = full batch)");
  if (!(divergence_factor > 1)) return fail("divergence_factor must be > 1");
  if (!(gradient_tolerance >= 0)) return fail("gradient_tolerance must be >= 0");
  if (log_every < 1) return fail("log_every must be >= 1");
  return true;
}

void FisherYatesShuffle(std::mt19937_64& rng, std::vector<int>* order) {
  for (std::size_t i = order->size(); i-- > 1;) {
    const std::uint64_t bound = static_cast<std::uint64_t>(i) + 1;
    // 2^64 mod bound, computed in 64-bit unsigned arithmetic.
    const std::uint64_t threshold = (0 - bound) % bound;
    std::uint64_t r = rng();
    while (r < threshold) r = rng();
    const std::size_t j = static_cast<std::size_t>(r % bound);
    std::swap((*order)[i], (*order)[j]);
  }
}

namespace {

// Every caller passes a literal format whose conversions match its arguments.
template <typename... Args>
std::string Format(const char* format, Args... args) {
  char buffer[320];
  std::snprintf(buffer, sizeof(buffer), format, args...);
  return buffer;
}

}  // namespace

SolverSummary SolveAdam(const FitProblem& problem, const AdamOptions& options,
                        Eigen::VectorXd* theta) {
  std::string error;
  if (!options.IsValid(&error)) throw InputError("adam options: " + error);
  const int P = problem.NumParameters();
  if (theta == nullptr || theta->size() != P) {
    throw InputError("adam: theta must have " + std::to_string(P) + " entries");
  }
  const Stopwatch stopwatch;
  const double nan = std::numeric_limits<double>::quiet_NaN();

  SolverSummary summary;
  summary.solver = "adam";
  summary.num_parameters = P;
  summary.num_residuals = problem.NumResiduals();

  const int num_blocks = problem.NumBlocks();
  const bool full_batch = options.batch_blocks == 0 || options.batch_blocks >= num_blocks;
  std::vector<int> order(num_blocks);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(options.seed);
  const std::vector<int> all_blocks;  // empty = every block
  std::vector<int> batch;
  batch.reserve(full_batch ? 0 : options.batch_blocks);

  Eigen::VectorXd& x = *theta;
  Eigen::VectorXd m = Eigen::VectorXd::Zero(P);
  Eigen::VectorXd v = Eigen::VectorXd::Zero(P);
  Eigen::VectorXd gradient(P);
  Eigen::VectorXd best = x;
  Eigen::VectorXd epoch_start = x;
  double beta1_power = 1.0, beta2_power = 1.0;

  auto finish = [&](TerminationType type, std::string message, int epochs_done, double cost) {
    summary.final_cost = cost;
    return summary.Finish(type, std::move(message), epochs_done, stopwatch.Seconds());
  };

  double best_cost = nan;
  int best_epoch = 0;
  for (int epoch = 0;; ++epoch) {
    // Check the iterate reached after `epoch` epochs.
    double cost = nan;
    bool ok;
    if (full_batch) {
      ok = problem.CostAndGradient(all_blocks, x.data(), &cost, gradient.data()) &&
           std::isfinite(cost) && gradient.allFinite();
    } else {
      ok = problem.Cost(x.data(), &cost) && std::isfinite(cost);
    }
    const bool is_last = epoch == options.epochs;
    if (epoch == 0) {
      summary.initial_cost = cost;
      if (!ok) {
        return finish(TerminationType::kNumericalFailure,
                      Format("initial cost or gradient not finite (epoch %d, cost %g)", 0, cost),
                      0, cost);
      }
    }
    if (!ok) {
      x = best;
      return finish(TerminationType::kNumericalFailure,
                    Format("cost or gradient not finite after epoch %d (cost %g); theta reset "
                           "to the best iterate (epoch %d, cost %g)",
                           epoch, cost, best_epoch, best_cost),
                    epoch, best_cost);
    }
    if (cost > options.divergence_factor * summary.initial_cost) {
      x = best;
      return finish(TerminationType::kDiverged,
                    Format("diverged after epoch %d: cost %g > %g x initial cost %g; theta "
                           "reset to the best iterate (epoch %d, cost %g)",
                           epoch, cost, options.divergence_factor, summary.initial_cost,
                           best_epoch, best_cost),
                    epoch, best_cost);
    }
    if (!(cost >= best_cost)) {  // also the first check, when best_cost is NaN
      best = x;
      best_cost = cost;
      best_epoch = epoch;
    }
    const bool converged = full_batch && options.gradient_tolerance > 0 &&
                           gradient.lpNorm<Eigen::Infinity>() <= options.gradient_tolerance;
    if (epoch % options.log_every == 0 || is_last || converged) {
      summary.log.push_back({epoch, cost, full_batch ? gradient.norm() : nan,
                             epoch == 0 ? 0.0 : (x - epoch_start).norm(),
                             stopwatch.Seconds()});
      if (options.on_iteration && !options.on_iteration(summary.log.back())) {
        return finish(TerminationType::kUserFailure,
                      Format("stopped by the caller at epoch %d (cost %.6e)", epoch, cost), epoch,
                      cost);
      }
    }
    if (converged) {
      return finish(TerminationType::kConverged,
                    Format("gradient tolerance reached at epoch %d (cost %.6e)", epoch, cost),
                    epoch, cost);
    }
    if (is_last) {
      return finish(TerminationType::kMaxIterations,
                    Format("epoch budget used (%d epochs, cost %.6e)", epoch, cost), epoch, cost);
    }

    epoch_start = x;
    auto step = [&] {
      beta1_power *= options.beta1;
      beta2_power *= options.beta2;
      m = options.beta1 * m + (1.0 - options.beta1) * gradient;
      v = options.beta2 * v + (1.0 - options.beta2) * gradient.cwiseAbs2();
      const double step_size = options.learning_rate / (1.0 - beta1_power);
      const double v_scale = 1.0 / (1.0 - beta2_power);
      x.array() -= step_size * m.array() / ((v.array() * v_scale).sqrt() + options.epsilon);
    };
    if (full_batch) {
      step();
      continue;
    }
    FisherYatesShuffle(rng, &order);
    for (int begin = 0; begin < num_blocks; begin += options.batch_blocks) {
      const int end = std::min(num_blocks, begin + options.batch_blocks);
      batch.assign(order.begin() + begin, order.begin() + end);
      double batch_cost = nan;
      if (!problem.CostAndGradient(batch, x.data(), &batch_cost, gradient.data()) ||
          !std::isfinite(batch_cost) || !gradient.allFinite()) {
        x = best;
        return finish(TerminationType::kNumericalFailure,
                      Format("minibatch cost or gradient not finite in epoch %d (batch cost %g); "
                             "theta reset to the best iterate (epoch %d, cost %g)",
                             epoch + 1, batch_cost, best_epoch, best_cost),
                      epoch, best_cost);
      }
      step();
    }
  }
}

}  // namespace diffeoflow
