// Row-parallel loop on std::threads. Work items are independent, so results never depend on
// the thread count or on scheduling (every random stream is seeded per row, not per thread).
#pragma once

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace sta::render {

template <class F>
void parallel_for(int n, int threads, F&& fn) {
  threads = std::clamp(threads, 1, std::max(1, n));
  if (threads == 1) {
    for (int i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(threads));
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      for (int i = next.fetch_add(1); i < n; i = next.fetch_add(1)) fn(i);
    });
  for (auto& th : pool) th.join();
}

}  // namespace sta::render
