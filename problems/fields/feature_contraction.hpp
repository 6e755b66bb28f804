#pragma once
// The contraction shared by the fast V + DV paths of the linear fields
// (RffField, IgkField):
//   v_a      = scale_v  * sum_i W_ia p_i
//   DV_ab    = scale_dv * sum_i W_ia q_i X_ib
// with W read from the parameter vector of LinearField (theta[d*i + a] =
// W(i, a)), p, q of length m and X m x d column-major (X[i + m*b]).
// RFF: p = cos u, q = sin u, X = alpha. IGK: p = q = k, X = s - c.
//
// One pass over the features with four partial sums per output (lane k
// takes i = k mod 4), summed in a fixed order at the end: the result does not
// depend on the vector width the compiler picks. d = 1, 2, 3 have unrolled
// kernels; other d take a generic loop.
namespace diffeoflow {

void ContractFeatures(int d, int m, const double* theta, const double* p, const double* q,
                      const double* X, double scale_v, double scale_dv, double* v, double* DV);

}  // namespace diffeoflow
