#include "algorithms/common/stage_trace.hpp"

#include <algorithm>

namespace sta {

void StageTrace::start(std::string_view name) {
  finish();
  records_.push_back(StageRecord{std::string(name), 0.0, {}});
  running_ = true;
  t0_ = Clock::now();
}

void StageTrace::finish(std::string_view why) {
  if (!running_) return;
  records_.back().ms = std::chrono::duration<double, std::milli>(Clock::now() - t0_).count();
  records_.back().stop = std::string(why);
  running_ = false;
}

double StageTrace::ms(std::initializer_list<std::string_view> names) const {
  double sum = 0.0;
  for (const auto& r : records_)
    if (std::find(names.begin(), names.end(), r.name) != names.end()) sum += r.ms;
  return sum;
}

}  // namespace sta
