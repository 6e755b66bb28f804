#pragma once
// Branch-free sine and cosine of a double array, written so that GCC
// auto-vectorises it (SSE2 by default; AVX2 and AVX-512 clones are picked at
// load time on CPUs that have them, with bit-identical results because no
// FMA is formed; integrators/base/simd_clones.hpp has the opt-in FMA build).
//
// Method (Cephes sin.c / cos.c, S. L. Moshier, restructured without branches):
//   q  = round(u * 2/pi)                       (magic-number rounding, 2^52 + 2^51)
//   x  = ((u - q P1) - q P2) - q P3            (Cody-Waite, P1 + P2 + P3 = pi/2,
//                                               P1, P2 short so q P1, q P2 are exact)
//   z  = x^2,  x in [-pi/4, pi/4]
//   sx = x + x z S(z)                           (S: Cephes sincof, degree 5 in z)
//   cx = 1 - z/2 + z^2 C(z)                     (C: Cephes coscof, degree 5 in z)
//   r  = q - 4 round(q/4) in {-2,-1,0,1,2}     (the quadrant q mod 4)
//   c1 = 1 - |r| = cos(r pi/2),   c2 = r |r| (2 - |r|) = sin(r pi/2)
//   sin u = c1 sx + c2 cx,   cos u = c1 cx - c2 sx
// c1, c2 are exactly 0 or +-1, so the blend adds no rounding.
//
// Range and accuracy: for |u| <= kFastSinCosMaxArgument (1e4) the error is
// about 1 ulp against glibc's std::sin/std::cos: tests/problems/
// fast_sincos_test.cpp holds it to |error| <= 4e-16 and 2 ulp on 10^6
// random arguments in each of |u| < 1, 10, 100, 1e4, and at multiples of
// pi/4 up to |u| ~ 314. The reduction stays accurate to
// |u| ~ 2^29 (q P1 exact); beyond that results degrade and beyond 2^51 they
// are meaningless. NaN and +-inf give NaN. No errno, no exceptions.
// Never compile fast_sincos.cpp with -ffast-math (it would fold the rounding
// trick); the source refuses to build under __FAST_MATH__.
//
// The results depend only on IEEE double arithmetic (no libm call), so they
// are the same on every platform (in the default build; not with
// DIFFEOFLOW_FMA, see integrators/base/simd_clones.hpp). The RFF feature draw
// uses it for the Box-Muller angle (see rff_field.hpp).

#include <cmath>

namespace diffeoflow {

inline constexpr double kFastSinCosMaxArgument = 1e4;

// sin_u[i] = sin(u[i]), cos_u[i] = cos(u[i]) for 0 <= i < n. The three arrays
// must not overlap; neither output may be null.
void FastSinCos(const double* u, double* sin_u, double* cos_u, int n);

// Scalar version (same polynomial and same result bit for bit).
void FastSinCos(double u, double* sin_u, double* cos_u);

// The kernel itself, for loops that fuse it with other work (RffField's
// V + DV pass). A translation unit that inlines it must include
// integrators/base/simd_clones.hpp first and use its DIFFEOFLOW_SIMD_CLONES, or
// its results can differ from FastSinCos by an ulp.
namespace fast_sincos_detail {


// pi/2 split Cody-Waite style: Cephes' DP1..DP3 for pi/4, times 2 (exact).
// P1 and P2 have short mantissas so that q * P1 and q * P2 are exact for
// |q| < 2^29.
constexpr double kP1 = 2.0 * 7.85398125648498535156E-1;
constexpr double kP2 = 2.0 * 3.77489470793079817668E-8;
constexpr double kP3 = 2.0 * 2.69515142907905952645E-15;
constexpr double kTwoOverPi = 0.63661977236758134308;
// Adding and subtracting 1.5 * 2^52 rounds to the nearest integer (ties to
// even) for |t| < 2^51 under the default rounding mode: the vectorisable
// stand-in for nearbyint, which SSE2 lacks.
constexpr double kRoundMagic = 6755399441055744.0;

// Cephes sincof / coscof: minimax on [-pi/4, pi/4], highest degree first.
constexpr double kS0 = 1.58962301576546568060E-10;
constexpr double kS1 = -2.50507477628578072866E-8;
constexpr double kS2 = 2.75573136213857245213E-6;
constexpr double kS3 = -1.98412698295895385996E-4;
constexpr double kS4 = 8.33333333332211858878E-3;
constexpr double kS5 = -1.66666666666666307295E-1;
constexpr double kC0 = -1.13585365213876817300E-11;
constexpr double kC1 = 2.08757008419747316778E-9;
constexpr double kC2 = -2.75573141792967388112E-7;
constexpr double kC3 = 2.48015872888517045348E-5;
constexpr double kC4 = -1.38888888888730564116E-3;
constexpr double kC5 = 4.16666666666665929218E-2;

// Straight-line code only, so that loops over it vectorise and the scalar
// entry point gives the identical result.
inline __attribute__((always_inline)) void SinCosKernel(double u, double& sin_u, double& cos_u) {
  const double q = (u * kTwoOverPi + kRoundMagic) - kRoundMagic;
  const double x = ((u - q * kP1) - q * kP2) - q * kP3;
  const double z = x * x;
  const double ps = ((((kS0 * z + kS1) * z + kS2) * z + kS3) * z + kS4) * z + kS5;
  const double pc = ((((kC0 * z + kC1) * z + kC2) * z + kC3) * z + kC4) * z + kC5;
  const double sx = x + x * (z * ps);
  const double cx = (1.0 - 0.5 * z) + (z * z) * pc;
  // Quadrant as a small signed integer held in a double: r = q mod 4 in
  // {-2..2}; c1 = cos(r pi/2) and c2 = sin(r pi/2) are then exact
  // polynomials in r (no branches, and no 64-bit integer lanes, which SSE2
  // handles poorly).
  const double r = q - 4.0 * ((q * 0.25 + kRoundMagic) - kRoundMagic);
  const double abs_r = std::fabs(r);
  const double c1 = 1.0 - abs_r;
  const double c2 = r * (abs_r * (2.0 - abs_r));
  sin_u = c1 * sx + c2 * cx;
  cos_u = c1 * cx - c2 * sx;
}

}  // namespace fast_sincos_detail

}  // namespace diffeoflow
