// Natural log of a positive normal float as plain arithmetic on its bits (Cephes' logf:
// mantissa in [sqrt(1/2), sqrt(2)), a degree-9 polynomial, ln 2 of the exponent in two
// parts), within about 1 ulp of std::log. Inlined into a loop it vectorises (no call, no
// table), which std::log and cv::log's table-driven kernel do not; on these images cv::log
// alone cost about as much as the rest of the pass around it.
#pragma once

#include "algorithms/common/cpu_dispatch.hpp"

#include <bit>
#include <cstdint>

namespace sta::simd {

// The constants of log_positive, the one home of this log: the vector kernels that compute it
// in their own ISA (algorithms/preprocess/merge_kernel.inc) read them from here, so the paths
// cannot drift apart (they must give the same bits).
// Cephes' polynomial P, highest degree first: ln(1 + m) = m - m^2 / 2 + m^3 P(m) - ...
inline constexpr float kLogPoly[] = {7.0376836292e-2f,  -1.1514610310e-1f, 1.1676998740e-1f,
                                     -1.2420140846e-1f, 1.4249322787e-1f,  -1.6668057665e-1f,
                                     2.0000714765e-1f,  -2.4999993993e-1f, 3.3333331174e-1f};
inline constexpr int kLogPolyTerms = sizeof(kLogPoly) / sizeof(kLogPoly[0]);
// A shorter P for the preprocessing's log radiance image (algorithms/preprocess/log_base.hpp,
// merge_kernel.inc): 5 terms fitted near-minimax (Lawson) on the same interval. In float, with
// the operation order below, its largest error against the exact ln over 1..1e11 was
// 1.35e-6 (Cephes' P: 0.98e-6, the float rounding floor there); four multiplies and four adds
// fewer per value. The tonemap's 8-bit levels are about 1/40 of a natural-log unit.
inline constexpr float kLogPolyShort[] = {1.1708124727e-01f, -1.8496905267e-01f, 2.0493789017e-01f,
                                          -2.4936868250e-01f, 3.3317431808e-01f};
inline constexpr float kLogSqrtHalf = 0.70710678118654752f;  // mantissas below it use 2m, e - 1
inline constexpr float kLogLn2Low = -2.12194440e-4f;         // ln 2 = kLogLn2High + kLogLn2Low
inline constexpr float kLogLn2High = 0.693359375f;           // exact in 9 bits: e * it is exact

// v must be positive, finite and normal (callers clamp to a positive floor first). Poly is P
// (kLogPoly or kLogPolyShort).
template <const auto& Poly>
STA_SIMD_INLINE float log_positive_with(float v) {
  constexpr int terms = sizeof(Poly) / sizeof(Poly[0]);
  const uint32_t bits = std::bit_cast<uint32_t>(v);
  int e = static_cast<int>(bits >> 23) - 126;  // v = m 2^e, m in [0.5, 1)
  float m = std::bit_cast<float>((bits & 0x007FFFFFu) | 0x3F000000u);
  const int small = m < kLogSqrtHalf;  // m < sqrt(1/2): use 2m and e - 1
  e -= small;
  m = m + static_cast<float>(small) * m - 1.0f;
  const float z = m * m;
  float y = Poly[0];
#pragma GCC unroll 16
  for (int k = 1; k < terms; ++k) y = y * m + Poly[k];
  y = y * m * z;
  const float fe = static_cast<float>(e);
  y += kLogLn2Low * fe;
  y += -0.5f * z;
  return (m + y) + kLogLn2High * fe;
}
STA_SIMD_INLINE float log_positive(float v) { return log_positive_with<kLogPoly>(v); }

}  // namespace sta::simd
