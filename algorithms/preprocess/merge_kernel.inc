// The merge's per-pixel arithmetic (hdr_merge.cpp, merge_chunk_n) written once over a small
// set of vector operations `O` (O::W lanes), included by hdr_merge.cpp once per instruction
// set inside `#pragma GCC target` regions (AVX2, AVX-512), each with its own O. It does the
// same IEEE operations in the same order as merge_chunk_n and log_positive, so every path
// gives the same bits (HdrMerge.EveryInstructionSetGivesTheSameBits). One call per row:
// frames in, radiance, flags, log radiance and the band's column sums out, every per-frame
// term in registers; radiance and log leave by streaming stores (the caller checks their
// alignment).
// Not a header: no include guard, included only by hdr_merge.cpp.

// simd::log_positive_with<kLogPolyShort> (fast_log.hpp, where its constants live; the log
// image's short polynomial, as log_floor_span) on O's vectors: the same IEEE operations in
// the same order.
template <class O>
STA_SIMD_INLINE typename O::F log_positive_kernel(typename O::F v) {
  using F = typename O::F;
  const typename O::I bits = O::bits(v);
  typename O::I e = O::sub_i(O::shift_right_23(bits), O::set1_i(126));
  F m = O::from_bits(O::or_i(O::and_i(bits, O::set1_i(0x007FFFFF)), O::set1_i(0x3F000000)));
  const typename O::M small = O::lt(m, O::set1(simd::kLogSqrtHalf));
  e = O::decrement_where(small, e);
  // m + small * m - 1: m + 0 * m is m and m + 1 * m is m + m, exactly.
  m = O::sub(O::select(small, O::add(m, m), m), O::set1(1.0f));
  const F z = O::mul(m, m);
  constexpr const auto& poly = simd::kLogPolyShort;
  constexpr int terms = sizeof(poly) / sizeof(poly[0]);
  F y = O::set1(poly[0]);
#pragma GCC unroll 16
  for (int k = 1; k < terms; ++k) y = O::add(O::mul(y, m), O::set1(poly[k]));
  y = O::mul(O::mul(y, m), z);
  const F fe = O::to_float(e);
  y = O::add(y, O::mul(O::set1(simd::kLogLn2Low), fe));
  y = O::add(y, O::mul(O::set1(-0.5f), z));
  return O::add(O::add(m, y), O::mul(O::set1(simd::kLogLn2High), fe));
}

// The log of a piece's radiance (rad holds pixels [x0, x1)) out to lg, and into the band's
// column sums: copied on the band's first row, added on the others (First chosen outside the
// loop: GCC tested the flag in every step).
template <class O, bool First>
STA_SIMD_INLINE void log_piece_kernel(const float* rad, int x0, int x1, typename O::F floor, float* lg, float* colsum) {
  for (int x = x0; x < x1; x += O::W) {
    const typename O::F l = log_positive_kernel<O>(O::max(O::load(rad + (x - x0)), floor));  // r > floor ? r : floor
    O::stream(lg + x, l);
    if constexpr (First)
      O::store(colsum + x, l);
    else
      O::store(colsum + x, O::add(O::load(colsum + x), l));
  }
}

// Pixels [0, len - len % O::W) of one row; returns the counts, the caller does the rest.
// group_sums, add_group and weighted_sums (hdr_merge.cpp) on O's vectors: the same
// operations in the same order.
template <class O, int G>
STA_SIMD_INLINE void group_sums_kernel(const typename O::F* e, const typename O::M* used, const typename O::F* s,
                                       const float* t, typename O::F& n, typename O::F& d, typename O::F& prod) {
  using F = typename O::F;
  F pi[G];
  if constexpr (G == 1) {
    pi[0] = O::set1(1.0f);
    prod = e[0];
  } else if constexpr (G == 2) {
    pi[0] = e[1];
    pi[1] = e[0];
    prod = O::mul(e[0], e[1]);
  } else if constexpr (G == 3) {
    const F p01 = O::mul(e[0], e[1]);
    pi[0] = O::mul(e[1], e[2]);
    pi[1] = O::mul(e[0], e[2]);
    pi[2] = p01;
    prod = O::mul(p01, e[2]);
  } else {
    const F p01 = O::mul(e[0], e[1]), p23 = O::mul(e[2], e[3]);
    pi[0] = O::mul(e[1], p23);
    pi[1] = O::mul(e[0], p23);
    pi[2] = O::mul(p01, e[3]);
    pi[3] = O::mul(p01, e[2]);
    prod = O::mul(p01, p23);
  }
  F m = O::zero_unless(used[0], pi[0]);
  n = O::mul(m, s[0]);
  d = O::mul(m, O::set1(t[0]));
#pragma GCC unroll 4
  for (int k = 1; k < G; ++k) {
    m = O::zero_unless(used[k], pi[k]);
    n = O::add(n, O::mul(m, s[k]));
    d = O::add(d, O::mul(m, O::set1(t[k])));
  }
}
template <class O, int N, int K = 0>
STA_SIMD_INLINE void weighted_sums_kernel(const MergeKernelConst<N>& kc, typename O::F rhat, const typename O::M* used,
                                          const typename O::F* s, typename O::F& num, typename O::F& den) {
  using F = typename O::F;
  constexpr int G = N - K < kGroup ? N - K : kGroup;
  F e[G], n, d, prod;
#pragma GCC unroll 4
  for (int j = 0; j < G; ++j) e[j] = O::add(rhat, O::set1(kc.c[K + j]));
  group_sums_kernel<O, G>(e, used + K, s + K, kc.t + K, n, d, prod);
  if constexpr (N <= kGroup) {
    num = n;
    den = d;
  } else {
    const F inv = O::div(O::set1(1.0f), prod);
    num = K == 0 ? O::mul(n, inv) : O::add(num, O::mul(n, inv));
    den = K == 0 ? O::mul(d, inv) : O::add(den, O::mul(d, inv));
  }
  if constexpr (K + G < N) weighted_sums_kernel<O, N, K + G>(kc, rhat, used, s, num, den);
}

template <class O, int N>
STA_SIMD_INLINE RowCounts merge_row_kernel(const MergeKernelConst<N>& kc, const uint16_t* const* dn, const float* inv_resp,
                                           int len, float* out, uint8_t* fl, float* lg, bool band_first, float* colsum) {
  using F = typename O::F;
  using M = typename O::M;
  constexpr int W = O::W;
  const F zero = O::set1(0.0f);
  const F e_per_s = O::set1(kc.e_per_s_per_dn), sat_lb = O::set1(kc.sat_lower_bound), dark_limit = O::set1(kc.dark_limit);
  const F floor = O::set1(kc.floor), tiny = O::set1(1e-30f);
  const int end = len - len % W;
  // Two loops per 256-pixel piece: the merge, then the log of the piece's radiance (back from
  // L1). One fused loop made each step one long chain of dependent operations (selects, the
  // divisions, the sums, the division, the log) and the out-of-order window held too few
  // steps to hide it: on AVX2 it ran slower than the chunk loops with fewer instructions.
  // The frames' row pointers in locals: read through `dn`, GCC reloaded them every step (the
  // stores to out, fl and rad might have changed them).
  const uint16_t* row[N];
  for (int k = 0; k < N; ++k) row[k] = dn[k];
  alignas(64) float rad[256];
  for (int x0 = 0; x0 < end; x0 += 256) {
    const int x1 = std::min(end, x0 + 256);
    for (int x = x0; x < x1; x += W) {
      F s[N];
      M used[N];
      // Which frames are used, and R^ from the longest used one (merge_chunk_n), with fewer
      // operations and the same values: frame k - 1's prediction (s or "never") is below the
      // limit exactly when it was used and its s is below; R^ = s e_per_us of the longest
      // used frame is formed once from that frame's s and e_per_us (0 * 0 where none).
      const F v0 = O::load_u16(row[0] + x);
      s[0] = O::sub(v0, O::set1(kc.off[0]));
      used[0] = O::lt(v0, O::set1(kc.sat[0]));
      F best = O::zero_unless(used[0], s[0]);
      F best_e = O::zero_unless(used[0], O::set1(kc.e_per_us[0]));
#pragma GCC unroll 8
      for (int k = 1; k < N; ++k) {
        const F v = O::load_u16(row[k] + x);
        s[k] = O::sub(v, O::set1(kc.off[k]));
        const M u = O::both(used[k - 1], O::both(O::lt(s[k - 1], O::set1(kc.pred[k])), O::lt(v, O::set1(kc.sat[k]))));
        used[k] = u;
        best = O::select(u, s[k], best);
        best_e = O::select(u, O::set1(kc.e_per_us[k]), best_e);
      }
      F rhat = O::mul(best, best_e);
      // The weighted mean's sums with the shared estimate R^ (weighted_sums).
      rhat = O::max(zero, rhat);  // std::max(rhat, 0): maxps returns its second operand unless the first is larger
      F num, den;
      weighted_sums_kernel<O, N>(kc, rhat, used, s, num, den);
      // radiance_of, the flat field, the flags (merge_chunk_n).
      const F q = O::max(zero, O::div(num, O::max(tiny, den)));
      const F r = O::mul(O::select(O::gt(den, zero), O::mul(q, e_per_s), sat_lb), O::load(inv_resp + x));
      O::stream(out + x, r);
      O::store(rad + (x - x0), r);
      const M is_sat = O::le(den, zero);
      const M dark = O::and_not(is_sat, O::lt(best, dark_limit));
      O::store_flags(fl + x, is_sat, dark);
    }
    // The log radiance (log_floor_span) and the band's column sums (column_sum_span).
    if (band_first)
      log_piece_kernel<O, true>(rad, x0, x1, floor, lg, colsum);
    else
      log_piece_kernel<O, false>(rad, x0, x1, floor, lg, colsum);
  }
  // The counts from the row's flag bytes (still in L1): counting in the loop kept two more
  // vector accumulators there, which AVX2's 16 registers could not hold (spilled each step).
  RowCounts rc;
  O::count_flags(fl, end, rc.saturated, rc.dark);
  return rc;
}

// One row for a bracket of 1 to 8 frames (mc.n): the kernel compiled for that count.
// Returns the pixels done (a multiple of O::W) and adds the counts to `total`.
inline int merge_row(const MergeConst& mc, float floor, const uint16_t* const* dn, const float* inv_resp, int w, float* out,
                     uint8_t* fl, float* lg, bool band_first, float* colsum, RowCounts& total) {
  RowCounts rc;
  switch (mc.n) {
#define STA_MERGE_ROW(n)                                                                                 \
  case n:                                                                                                \
    rc = merge_row_kernel<Ops, n>(kernel_const<n>(mc, floor), dn, inv_resp, w, out, fl, lg, band_first, colsum); \
    break;
    STA_MERGE_ROW(1) STA_MERGE_ROW(2) STA_MERGE_ROW(3) STA_MERGE_ROW(4)
    STA_MERGE_ROW(5) STA_MERGE_ROW(6) STA_MERGE_ROW(7) STA_MERGE_ROW(8)
#undef STA_MERGE_ROW
    default: return 0;
  }
  total.saturated += rc.saturated;
  total.dark += rc.dark;
  return w - w % Ops::W;
}
