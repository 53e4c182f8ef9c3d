// Waiting in tests: on a condition, with a deadline generous enough for a loaded machine.
// A test never sleeps a fixed time and then asserts; it waits until the condition holds and
// fails only when the deadline passes. The deadline bounds a broken build, not a slow one, so
// it is far above what the condition needs on an idle machine.
#pragma once

#include <chrono>
#include <thread>

namespace sta::test {

// Default deadline: a CTest case may take 120 s; conditions that need milliseconds idle can
// take seconds on 2 busy cores.
inline constexpr std::chrono::milliseconds kGenerous{30000};

// Seconds from t0 to now on the steady clock (the figures the fault tests print).
inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Polls `pred` until it holds (true) or `deadline` has passed (false, after one last look).
template <class Pred>
bool wait_until(Pred&& pred, std::chrono::milliseconds deadline = kGenerous,
                std::chrono::milliseconds poll = std::chrono::milliseconds(5)) {
  const auto end = std::chrono::steady_clock::now() + deadline;
  while (!pred()) {
    if (std::chrono::steady_clock::now() > end) return pred();
    std::this_thread::sleep_for(poll);
  }
  return true;
}

// For the few checks of an absence ("nothing more happens"): holds the test for `window` and
// says so at the call site. A slow machine can only make such a check miss a regression,
// never fail a correct build, so a fixed window is right here and nowhere else.
inline void observe_for(std::chrono::milliseconds window) { std::this_thread::sleep_for(window); }

}  // namespace sta::test
