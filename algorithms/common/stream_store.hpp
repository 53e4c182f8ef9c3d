// Copies of finished output rows with non-temporal (streaming) stores. A normal store to a
// line that is not cached first reads the line from memory (read for ownership); an image
// written once and not read back soon, larger than the caches, costs twice its size in
// memory traffic that way. _mm_stream_ps is SSE (x86-64 baseline), so both ISA paths use it;
// values are copied unchanged. Call stream_fence() before another thread reads the stores.
#pragma once

#include <cstddef>
#include <cstdint>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace sta::simd {

inline void stream_copy(const float* src, float* dst, int n) {
#if defined(__x86_64__)
  int x = 0;
  for (; x < n && (reinterpret_cast<uintptr_t>(dst + x) & 15u) != 0; ++x) dst[x] = src[x];
  for (; x + 4 <= n; x += 4) _mm_stream_ps(dst + x, _mm_loadu_ps(src + x));
  for (; x < n; ++x) dst[x] = src[x];
#else
  for (int x = 0; x < n; ++x) dst[x] = src[x];
#endif
}

#if defined(__x86_64__) && defined(__GNUC__)
// The same copy 8 floats per store, for callers compiled for AVX2 (cpu_dispatch.hpp).
__attribute__((target("avx2"))) inline void stream_copy_avx2(const float* src, float* dst, int n) {
  int x = 0;
  for (; x < n && (reinterpret_cast<uintptr_t>(dst + x) & 31u) != 0; ++x) dst[x] = src[x];
  for (; x + 8 <= n; x += 8) _mm256_stream_ps(dst + x, _mm256_loadu_ps(src + x));
  for (; x < n; ++x) dst[x] = src[x];
}
#else
inline void stream_copy_avx2(const float* src, float* dst, int n) { stream_copy(src, dst, n); }
#endif

inline void stream_fence() {
#if defined(__x86_64__)
  _mm_sfence();
#endif
}

}  // namespace sta::simd
