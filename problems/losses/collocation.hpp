#pragma once
// Off-data regularisation: terms at collocation points s_k (k = 1..n) that
// cover the enlarged box, where there are no demonstrations, so that the
// fitted map stays a diffeomorphism there (docs/design.md §2.4, and §5 for
// the certificate).
//
// Box: the data box [-0.5, 0.5]^d (LASA positions are normalised to it)
// scaled by box_scale about its centre, the box the certificate checks.
// Points: "grid", points_per_dim^d equally spaced points including the
// corners, coordinate 0 varying fastest; or "random", points_per_dim^d
// points drawn uniformly from the box with a seeded std::mt19937_64.
//
// With N data points and the scale c = N / n (so that a weight of 1 weighs
// the whole box as much as the whole data set, whatever the density):
//
//   smoothness  C_s = dv_weight c / 2 sum_k |DV(s_k)|_F^2
//                   + v_weight  c / 2 sum_k |V(s_k)|^2
//   barrier     C_b = barrier_weight c / 2 sum_k max(0, det_floor - det J(s_k))^2
//
// J = dd/dx of the flow. C_s pulls V towards a constant (DV) or zero (V)
// off the data, so that h Lip(Psi) < 1 there; C_b acts only where det J
// approaches det_floor and pushes it back up (C^1 in theta; its residual
// sqrt(barrier_weight c) max(0, det_floor - det J) has the Jacobian
// -sqrt(barrier_weight c) sum_ab cof(J)_ab dJ_ab/dtheta where active).
//
// For a linear field V = W^T phi (RFF, IGK), C_s is quadratic in W:
//   C_s = 1/2 sum_c W_c^T Q W_c,
//   Q   = dv_weight c sum_k Dphi(s_k) Dphi(s_k)^T + v_weight c sum_k phi(s_k) phi(s_k)^T
// (W_c: column c of W, m entries; Q: m x m), so it joins the ridge normal
// equations and LM's Tikhonov block without running the flow.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "integrators/base/enum_names.hpp"
#include "problems/fields/linear_field.hpp"

namespace diffeoflow {

enum class CollocationLayout { kGrid, kRandom };
template <>
struct EnumNames<CollocationLayout> {
  static constexpr std::string_view kWhat = "collocation layout";
  static constexpr std::array<std::pair<CollocationLayout, std::string_view>, 2> kValues = {
      {{CollocationLayout::kGrid, "grid"}, {CollocationLayout::kRandom, "random"}}};
};

struct CollocationOptions {
  CollocationLayout layout = CollocationLayout::kGrid;
  int points_per_dim = 15;      // n = points_per_dim^d
  double box_scale = 3.0;       // the enlarged box, as in the certificate
  std::uint64_t seed = 1;       // random layout
  double dv_weight = 0.0;       // smoothness on DV
  double v_weight = 0.0;        // smoothness on V
  double barrier_weight = 0.0;  // det J barrier
  double det_floor = 0.1;       // the barrier's det J threshold (> 0)

  bool HasSmoothness() const { return dv_weight > 0.0 || v_weight > 0.0; }
  bool HasBarrier() const { return barrier_weight > 0.0; }
  bool IsActive() const { return HasSmoothness() || HasBarrier(); }
  // Throws InputError naming the offending member.
  void Validate() const;
};

// The n collocation points of dimension d (d x n).
Eigen::MatrixXd CollocationPoints(int d, const CollocationOptions& options);

// Q of the header (m x m) for the points (d x n), with the per-point scale c.
Eigen::MatrixXd SmoothnessGram(const LinearField& field, const Eigen::MatrixXd& points,
                               const CollocationOptions& options, double c);

// The smoothness rows of the ridge solver's QuadraticPenalty form: G (rows x
// m) with |G W|_F^2 = sum_k |DV(s_k)|_F^2 (dv) or sum_k |V(s_k)|^2 (v).
Eigen::MatrixXd FeatureDerivativeRows(const LinearField& field, const Eigen::MatrixXd& points);
Eigen::MatrixXd FeatureValueRows(const LinearField& field, const Eigen::MatrixXd& points);

// det J and its cofactors cof(J)_ab = d det J / dJ_ab for one column-major
// d x d matrix J (any d; exact also when J is singular).
double DeterminantAndCofactors(const double* J, int d, double* cofactors);

}  // namespace diffeoflow
