#pragma once
// Branch-free exponential of a double array, written so that GCC
// auto-vectorises it (SSE2 by default; AVX2 and AVX-512 clones are picked at
// load time on CPUs that have them, with bit-identical results because no
// FMA is formed; integrators/base/simd_clones.hpp has the opt-in FMA build).
//
// Method (Cephes exp.c, S. L. Moshier, restructured without branches):
//   n  = round(x log2(e))                       (magic-number rounding, 2^52 + 2^51)
//   r  = (x - n C1) - n C2                      (Cody-Waite, C1 + C2 = ln 2,
//                                                C1 short so n C1 is exact)
//   z  = r^2,  |r| <= ln(2)/2
//   exp(r) = 1 + 2 r P(z) / (Q(z) - r P(z))     (Cephes Pade form: P degree 2,
//                                                Q degree 3 in z)
//   n1 = round(n/2),  n2 = n - n1               (both in [-538, 512])
//   exp(x) = (exp(r) 2^n1) 2^n2  on [-746, 710];  0 below, +inf above
// 2^n1 and 2^n2 are normal doubles built from their exponent bits, read off
// the magic-number sum with 64-bit integer adds and shifts (no double ->
// integer conversion, which SSE2 and AVX2 lack for 64-bit lanes). The first
// product is exact; the second rounds once, so gradual underflow gives the
// correctly rounded subnormal of exp(r) 2^n, and n = 1024 (x up to
// ln(DBL_MAX) = 709.78) still works.
//
// Range and accuracy: every double x. Measured against glibc's std::exp
// (correctly rounded in practice) on 10^6 random arguments in each of
// [-1, 1], [-50, 0], [-700, 0], [-708.39, -700], [0, 709.78], [709, 709.78]:
// max relative error 3.14e-16 (1.41 eps), at most 2 ulp apart
// (tests/problems/fast_exp_test.cpp). Subnormal results (-745.13 < x <
// -708.39) are within 1 ulp (2^-1074) of std::exp. Special values:
// exp(+-0) = 1 exactly; x < -745.14 (including -inf) gives +0 exactly;
// x > 709.79 (including +inf) gives +inf; NaN gives NaN.
// No errno, no exceptions. Never compile fast_exp.cpp with -ffast-math (it
// would fold the rounding trick); the source refuses to build under
// __FAST_MATH__.
//
// The results depend only on IEEE double arithmetic (no libm call), so they
// are the same on every platform (in the default build; not with
// DIFFEOFLOW_FMA, see integrators/base/simd_clones.hpp). IgkField uses it for
// its kernels k_i = exp(-l |s - c_i|^2) (see igk_field.hpp).

#include <bit>
#include <cstdint>
#include <limits>

namespace diffeoflow {

// y[i] = exp(x[i]) for 0 <= i < n. y may equal x (in place); otherwise the
// arrays must not overlap. Neither may be null when n > 0.
void FastExp(const double* x, double* y, int n);

// Scalar version (same polynomial and same result bit for bit).
double FastExp(double x);

// The kernel itself, for loops that fuse it with other work. A translation
// unit that inlines it must include integrators/base/simd_clones.hpp first and
// use its DIFFEOFLOW_SIMD_CLONES, or its results can differ from FastExp by
// an ulp.
namespace fast_exp_detail {

// Valid argument range of the reduction: on [-746, 710], n lies in
// [-1076, 1024], so n1 and n2 stay in the normal exponent range. Below -746
// the result is +0 (exp(-745.14) is already half the smallest subnormal),
// above 710 it is +inf (exp(709.79) overflows).
constexpr double kMinArgument = -746.0;
constexpr double kMaxArgument = 710.0;
constexpr std::uint64_t kSignBit = std::uint64_t{1} << 63;
constexpr std::uint64_t kMinMagnitudeBits = std::bit_cast<std::uint64_t>(-kMinArgument);
constexpr std::uint64_t kMaxArgumentBits = std::bit_cast<std::uint64_t>(kMaxArgument);
constexpr std::uint64_t kInfinityBits =
    std::bit_cast<std::uint64_t>(std::numeric_limits<double>::infinity());
constexpr double kLog2E = 1.4426950408889634073599;
// ln 2 split Cody-Waite style (Cephes C1, C2): C1 has 16 significant bits,
// so n * C1 is exact for |n| < 2^37.
constexpr double kC1 = 6.93145751953125E-1;
constexpr double kC2 = 1.42860682030941723212E-6;
// Adding and subtracting 1.5 * 2^52 rounds to the nearest integer (ties to
// even) for |t| < 2^51 under the default rounding mode: the vectorisable
// stand-in for nearbyint, which SSE2 lacks. The sum's low mantissa bits are
// then the integer in two's complement.
constexpr double kRoundMagic = 6755399441055744.0;
constexpr std::uint64_t kExponentBias = 1023;

// Cephes exp.c P and Q: Pade approximant on [-ln(2)/2, ln(2)/2], highest
// degree first.
constexpr double kP0 = 1.26177193074810590878E-4;
constexpr double kP1 = 3.02994407707441961300E-2;
constexpr double kP2 = 9.99999999999999999910E-1;
constexpr double kQ0 = 3.00198505138664455042E-6;
constexpr double kQ1 = 2.52448340349684104192E-3;
constexpr double kQ2 = 2.27265548208155028766E-1;
constexpr double kQ3 = 2.00000000000000000009E0;

// 2^k for an integer k in [-1022, 1023], given t = k + kRoundMagic (exact):
// the low 12 bits of t's representation are k mod 2^12, so adding the bias
// and shifting them into the exponent field gives 2^k.
inline __attribute__((always_inline)) double PowerOfTwo(double t) {
  return std::bit_cast<double>((std::bit_cast<std::uint64_t>(t) + kExponentBias) << 52);
}

// Straight-line code only, so that loops over it vectorise and the scalar
// entry point gives the identical result. Out-of-range arguments are not
// clamped, nor the result chosen by ?: (GCC turns either into a branch: it
// threads a constant copy of the kernel through a clamp, or sinks the
// kernel below a select, and the conditional floating-point code then
// blocks if-conversion and vectorisation). The kernel runs on every x
// (garbage out of range, but unsigned integer arithmetic, so no undefined
// behaviour) and integer masks on the bits of x overwrite the result.
inline __attribute__((always_inline)) double ExpKernel(double x) {
  const double t = x * kLog2E + kRoundMagic;
  const double n = t - kRoundMagic;
  const double r = (x - n * kC1) - n * kC2;
  const double z = r * r;
  const double px = r * ((kP0 * z + kP1) * z + kP2);
  const double qx = ((kQ0 * z + kQ1) * z + kQ2) * z + kQ3;
  const double exp_r = 1.0 + 2.0 * (px / (qx - px));
  // n = n1 + n2 with both halves in [-538, 512]: 2^n alone would leave the
  // exponent range for subnormal results and for n = 1024.
  const double t1 = n * 0.5 + kRoundMagic;
  const double n2 = n - (t1 - kRoundMagic);
  const double y = (exp_r * PowerOfTwo(t1)) * PowerOfTwo(n2 + kRoundMagic);
  // The range tests as integer arithmetic on the bits of x (a difference's
  // sign bit, as SSE2 has no 64-bit compares): x < -746 iff x is negative
  // and |x| > 746, x > 710 iff x is positive and |x| > 710, excluding NaN
  // (|x| > inf), which keeps y = NaN.
  const std::uint64_t bits = std::bit_cast<std::uint64_t>(x);
  const std::uint64_t negative = bits >> 63;
  const std::uint64_t abs_bits = bits & ~kSignBit;
  const std::uint64_t not_nan = 1 ^ ((kInfinityBits - abs_bits) >> 63);
  const std::uint64_t underflow = negative & not_nan & ((kMinMagnitudeBits - abs_bits) >> 63);
  const std::uint64_t overflow = (1 ^ negative) & not_nan & ((kMaxArgumentBits - abs_bits) >> 63);
  const std::uint64_t keep = (underflow | overflow) - 1;
  return std::bit_cast<double>((std::bit_cast<std::uint64_t>(y) & keep) |
                               (kInfinityBits & (0 - overflow)));
}

}  // namespace fast_exp_detail

}  // namespace diffeoflow
