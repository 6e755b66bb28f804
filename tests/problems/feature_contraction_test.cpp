// ContractFeatures against the summation order its header documents: four
// partial sums per output, lane k taking the features i = k mod 4 in order,
// combined as (s0 + s1) + (s2 + s3), then scaled. Without DIFFEOFLOW_FMA the
// kernel must match this reference bit for bit, for d = 1, 2, 3 (the
// unrolled kernels) and any m, including m < 4 and m not a multiple of 4;
// with FMA only to rounding. d > 3 takes the plain loop (one sum in order),
// checked the same way.
#include "problems/fields/feature_contraction.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "tests/support/random_values.hpp"

namespace diffeoflow {
namespace {

using testing::RandomValues;

// The documented order, written out.
void Reference(int d, int m, const std::vector<double>& theta, const std::vector<double>& p,
               const std::vector<double>& q, const std::vector<double>& X, double scale_v,
               double scale_dv, std::vector<double>* v, std::vector<double>* DV) {
  const int lanes = d <= 3 ? 4 : 1;
  auto combine = [lanes](const std::vector<double>& s) {
    return lanes == 4 ? (s[0] + s[1]) + (s[2] + s[3]) : s[0];
  };
  for (int a = 0; a < d; ++a) {
    std::vector<double> sum(lanes, 0.0);
    for (int i = 0; i < m; ++i) sum[i % lanes] += theta[d * i + a] * p[i];
    (*v)[a] = scale_v * combine(sum);
    for (int b = 0; b < d; ++b) {
      std::vector<double> sum_dv(lanes, 0.0);
      for (int i = 0; i < m; ++i) sum_dv[i % lanes] += theta[d * i + a] * (q[i] * X[i + m * b]);
      (*DV)[a + d * b] = scale_dv * combine(sum_dv);
    }
  }
}

// m, the number of terms summed, bounds the FMA rounding difference; without
// FMA the order is the documented one and the bits agree.
void ExpectSame(double actual, double expected, [[maybe_unused]] int m, const char* what) {
#if defined(DIFFEOFLOW_FMA)
  EXPECT_NEAR(actual, expected, 1e-14 * m) << what;
#else
  EXPECT_EQ(actual, expected) << what;
#endif
}

TEST(FeatureContractionTest, FollowsTheDocumentedSummationOrderForEveryDimensionAndCount) {
  for (int d : {1, 2, 3, 4, 5}) {
    for (int m : {1, 3, 4, 7, 64, 301}) {
      SCOPED_TRACE("d = " + std::to_string(d) + ", m = " + std::to_string(m));
      const auto theta = RandomValues(static_cast<size_t>(d) * m, 1);
      const auto p = RandomValues(m, 2), q = RandomValues(m, 3);
      const auto X = RandomValues(static_cast<size_t>(m) * d, 4);
      const double scale_v = 0.7, scale_dv = -1.3;
      std::vector<double> v(d), DV(d * d), v_ref(d), DV_ref(d * d);
      ContractFeatures(d, m, theta.data(), p.data(), q.data(), X.data(), scale_v, scale_dv, v.data(),
                       DV.data());
      Reference(d, m, theta, p, q, X, scale_v, scale_dv, &v_ref, &DV_ref);
      for (int a = 0; a < d; ++a) ExpectSame(v[a], v_ref[a], m, "v");
      for (int k = 0; k < d * d; ++k) ExpectSame(DV[k], DV_ref[k], m, "DV");
    }
  }
}

TEST(FeatureContractionTest, WithoutDVOnlyVIsWritten) {
  const int d = 2, m = 9;
  const auto theta = RandomValues(d * m, 5), p = RandomValues(m, 6), q = RandomValues(m, 7), X = RandomValues(m * d, 8);
  std::vector<double> v(d), v_with(d), DV(d * d);
  ContractFeatures(d, m, theta.data(), p.data(), q.data(), X.data(), 1.0, 1.0, v.data(), nullptr);
  ContractFeatures(d, m, theta.data(), p.data(), q.data(), X.data(), 1.0, 1.0, v_with.data(), DV.data());
  EXPECT_EQ(v, v_with);
}

}  // namespace
}  // namespace diffeoflow
