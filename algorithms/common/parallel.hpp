// Index-parallel loop on std::threads, for the renderer, the sensor model and the offline tools.
// Work items are independent, so results never depend on the thread count or on scheduling
// (callers seed every random stream per item, not per thread). Unlike cv::parallel_for_, the
// thread count is the caller's, per call: the daemon caps its renders (render_threads) and a
// dataset runs one single-threaded render per worker.
//
// An exception thrown by fn reaches the caller: the first one is rethrown on the calling thread
// once every worker has stopped. After a failure no new item starts; items already running
// finish. A thread that cannot be started (std::system_error) leaves its share to the others.
#pragma once

#include <algorithm>
#include <atomic>
#include <exception>
#include <system_error>
#include <thread>
#include <vector>

namespace sta {

// Calls fn(i) once for every i in [0, n), on up to `threads` threads (the caller is one of them).
template <class F>
void parallel_for(int n, int threads, F&& fn) {
  if (n <= 0) return;
  threads = std::clamp(threads, 1, n);
  if (threads == 1) {
    for (int i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr first_error;  // written once, by the worker that set `failed`; read after the joins
  auto work = [&]() noexcept {
    try {
      for (int i = next.fetch_add(1); i < n && !failed.load(); i = next.fetch_add(1)) fn(i);
    } catch (...) {
      if (!failed.exchange(true)) first_error = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(threads - 1));
  try {
    for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  } catch (const std::system_error&) {
    // No more threads to be had: the ones running and the caller share the items.
  }
  work();
  for (auto& th : pool) th.join();
  if (first_error) std::rethrow_exception(first_error);
}

}  // namespace sta
