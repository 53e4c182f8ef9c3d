// Run-time choice of the instruction set for the per-pixel loops. The build targets plain
// x86-64 (SSE2) so that one binary runs on every bench PC; a hot loop is compiled a second
// time for AVX2 (STA_TARGET_AVX2 on a wrapper that inlines the shared loop body), the merge,
// the tonemap rows and the 8-bit remap also for AVX-512 (STA_TARGET_AVX512), and the wrapper is picked once per call by
// `best_isa()` / `avx2_available()`. No FMA in these targets (and -ffp-contract=off where
// AVX-512 code is built, since AVX-512F has FMA): without contraction every path does the
// same IEEE operations in the same order, so they give bit-identical results (tested).
#pragma once

#include <cstdlib>

namespace sta::simd {

#if defined(__x86_64__) && defined(__GNUC__)
#define STA_SIMD_X86 1
#define STA_TARGET_AVX2 __attribute__((target("avx2")))
#define STA_TARGET_AVX512 __attribute__((target("avx2,avx512f,avx512bw,avx512vl,avx512dq")))
#else
#define STA_SIMD_X86 0
#define STA_TARGET_AVX2
#define STA_TARGET_AVX512
#endif
// Forces the shared loop body into each ISA wrapper (GCC inlines a default-ISA function into
// an AVX2 one, never the reverse).
#define STA_SIMD_INLINE inline __attribute__((always_inline))

// The instruction-set levels of the dispatched loops, in order. AVX-512 (F + BW + VL + DQ)
// is taken only by the loops written for it (merge, tonemap rows, 8-bit remap); the others
// stop at AVX2.
enum class Isa { kBaseline = 0, kAvx2 = 1, kAvx512 = 2 };

// The best level this CPU has, read once (cpuid does not change while the process runs).
// Environment caps, as OPENCV_CPU_DISABLE does for OpenCV, so that the tests run every path
// on one machine: STA_SIMD_DISABLE_AVX2 (to anything) takes the baseline, and
// STA_SIMD_DISABLE_AVX512 the AVX2 path, on a CPU that has more.
inline Isa best_isa() {
#if STA_SIMD_X86
  static const Isa level = [] {
    if (!__builtin_cpu_supports("avx2") || std::getenv("STA_SIMD_DISABLE_AVX2") != nullptr) return Isa::kBaseline;
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl") &&
        __builtin_cpu_supports("avx512dq") && std::getenv("STA_SIMD_DISABLE_AVX512") == nullptr)
      return Isa::kAvx512;
    return Isa::kAvx2;
  }();
  return level;
#else
  return Isa::kBaseline;
#endif
}
// The level a loop takes when its caller allows at most `cap` (an option; tests compare paths).
inline Isa isa_up_to(Isa cap) { return static_cast<int>(cap) < static_cast<int>(best_isa()) ? cap : best_isa(); }

inline bool avx2_available() { return best_isa() >= Isa::kAvx2; }

inline const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::kAvx512: return "avx512";
    case Isa::kAvx2: return "avx2";
    default: return "sse2 (x86-64 baseline)";
  }
}
// The code path the dispatched loops take on this CPU, as benchmarks print it.
inline const char* dispatched_isa() {
  return best_isa() == Isa::kAvx512 ? "avx512 (merge, tonemap, remap; other loops avx2)" : isa_name(best_isa());
}

}  // namespace sta::simd
