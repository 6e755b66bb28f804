// First: the SIMD clones and whether they fuse multiply-adds
// (integrators/base/simd_clones.hpp).
#include "integrators/base/simd_clones.hpp"

#include "problems/fields/feature_contraction.hpp"

namespace diffeoflow {
namespace {

constexpr int kLanes = 4;

template <int D>
inline __attribute__((always_inline)) void ContractFixed(int m, const double* __restrict theta, const double* __restrict p,
                   const double* __restrict q, const double* __restrict X, double scale_v,
                   double scale_dv, double* v, double* DV) {
  // Partial sums by lane, so that the inner loops over k are independent
  // and vectorise without reassociating any sum.
  double acc_v[D][kLanes] = {};
  double acc_dv[D][D][kLanes] = {};
  int i = 0;
  for (; i + kLanes <= m; i += kLanes) {
    double g[D][kLanes];
    for (int b = 0; b < D; ++b)
      for (int k = 0; k < kLanes; ++k) g[b][k] = q[i + k] * X[i + k + m * b];
    for (int a = 0; a < D; ++a) {
      double w[kLanes];
      for (int k = 0; k < kLanes; ++k) w[k] = theta[D * (i + k) + a];
      for (int k = 0; k < kLanes; ++k) acc_v[a][k] += w[k] * p[i + k];
      for (int b = 0; b < D; ++b)
        for (int k = 0; k < kLanes; ++k) acc_dv[a][b][k] += w[k] * g[b][k];
    }
  }
  for (int k = 0; i < m; ++i, ++k) {
    for (int a = 0; a < D; ++a) {
      const double w = theta[D * i + a];
      acc_v[a][k] += w * p[i];
      for (int b = 0; b < D; ++b) acc_dv[a][b][k] += w * (q[i] * X[i + m * b]);
    }
  }
  for (int a = 0; a < D; ++a) {
    v[a] = scale_v * ((acc_v[a][0] + acc_v[a][1]) + (acc_v[a][2] + acc_v[a][3]));
    if (DV) {
      for (int b = 0; b < D; ++b) {
        const double* t = acc_dv[a][b];
        DV[a + D * b] = scale_dv * ((t[0] + t[1]) + (t[2] + t[3]));
      }
    }
  }
}

inline __attribute__((always_inline)) void ContractGeneric(int d, int m, const double* theta, const double* p, const double* q,
                     const double* X, double scale_v, double scale_dv, double* v, double* DV) {
  for (int a = 0; a < d; ++a) {
    double sum = 0.0;
    for (int i = 0; i < m; ++i) sum += theta[d * i + a] * p[i];
    v[a] = scale_v * sum;
  }
  if (!DV) return;
  for (int b = 0; b < d; ++b) {
    for (int a = 0; a < d; ++a) {
      double sum = 0.0;
      for (int i = 0; i < m; ++i) sum += theta[d * i + a] * (q[i] * X[i + m * b]);
      DV[a + d * b] = scale_dv * sum;
    }
  }
}

}  // namespace

// The AVX2 and AVX-512 clones widen the lane loops; without FMA all clones
// round identically (the lane structure fixes the summation order).
DIFFEOFLOW_SIMD_CLONES
void ContractFeatures(int d, int m, const double* theta, const double* p, const double* q,
                      const double* X, double scale_v, double scale_dv, double* v, double* DV) {
  switch (d) {
    case 1: return ContractFixed<1>(m, theta, p, q, X, scale_v, scale_dv, v, DV);
    case 2: return ContractFixed<2>(m, theta, p, q, X, scale_v, scale_dv, v, DV);
    case 3: return ContractFixed<3>(m, theta, p, q, X, scale_v, scale_dv, v, DV);
    default: return ContractGeneric(d, m, theta, p, q, X, scale_v, scale_dv, v, DV);
  }
}

}  // namespace diffeoflow
