// The record every localizer keeps of its chain of stages (detect, model, assign, pose, ...):
// each stage's name, its wall time and, for the stage that ended the chain, why. Shared by
// the targets so that diagnostics and per-stage timings read the same for all of them.
#pragma once

#include <chrono>
#include <string>
#include <string_view>
#include <vector>

namespace sta {

// What a stage hands on besides its product: empty `stop` lets the chain go on; otherwise
// one sentence saying why it ends here (it becomes the localization's error).
struct StageVerdict {
  std::string stop;
  [[nodiscard]] bool ok() const { return stop.empty(); }
};

struct StageRecord {
  std::string name;
  double ms = 0.0;
  std::string stop;  // non-empty: the chain ended in this stage, for this reason
};

class StageTrace {
 public:
  // Closes the running stage (if any) and opens `name`.
  void start(std::string_view name);
  // Closes the running stage; a non-empty `why` marks it as the one that ended the chain.
  void finish(std::string_view why = {});
  [[nodiscard]] const std::vector<StageRecord>& records() const { return records_; }
  // Total time of the stages with these names (0 for those that did not run).
  [[nodiscard]] double ms(std::initializer_list<std::string_view> names) const;

 private:
  using Clock = std::chrono::steady_clock;
  std::vector<StageRecord> records_;
  Clock::time_point t0_{};
  bool running_ = false;
};

}  // namespace sta
