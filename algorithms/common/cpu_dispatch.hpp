// Run-time choice of the instruction set for the per-pixel loops. The build targets plain
// x86-64 (SSE2) so that one binary runs on every bench PC; a hot loop is compiled a second
// time for AVX2 (STA_TARGET_AVX2 on a wrapper that inlines the shared loop body) and the
// wrapper is picked once per call by `avx2_available()`. No FMA in the AVX2 target: without
// contraction both paths do the same IEEE operations in the same order, so they give
// bit-identical results (the tests run whichever path the CPU takes).
#pragma once

#include <cstdlib>

namespace sta::simd {

#if defined(__x86_64__) && defined(__GNUC__)
#define STA_SIMD_X86 1
#define STA_TARGET_AVX2 __attribute__((target("avx2")))
#else
#define STA_SIMD_X86 0
#define STA_TARGET_AVX2
#endif
// Forces the shared loop body into each ISA wrapper (GCC inlines a default-ISA function into
// an AVX2 one, never the reverse).
#define STA_SIMD_INLINE inline __attribute__((always_inline))

// The CPU's answer does not change while the process runs; cpuid is read once. Setting the
// environment variable STA_SIMD_DISABLE_AVX2 (to anything) takes the baseline path on an AVX2
// CPU too, as OPENCV_CPU_DISABLE does for OpenCV: the tests run both paths that way.
inline bool avx2_available() {
#if STA_SIMD_X86
  static const bool yes = __builtin_cpu_supports("avx2") && std::getenv("STA_SIMD_DISABLE_AVX2") == nullptr;
  return yes;
#else
  return false;
#endif
}

// The code path the dispatched loops take on this CPU, as benchmarks print it.
inline const char* dispatched_isa() { return avx2_available() ? "avx2" : "sse2 (x86-64 baseline)"; }

}  // namespace sta::simd
