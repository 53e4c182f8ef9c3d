#include "server/daemon/command_records.hpp"

#include <stdexcept>

namespace sta::daemon {

CommandRecords::CommandRecords(size_t window) : window_(window) {
  if (window_ == 0) throw std::invalid_argument("CommandRecords: the window must hold at least one record");
}

const CommandRecord* CommandRecords::find(const std::string& command_id) const {
  const auto it = records_.find(command_id);
  return it == records_.end() ? nullptr : &it->second;
}

void CommandRecords::add(const dds::CommandAck& ack) {
  auto [it, inserted] = records_.try_emplace(ack.command_id);
  it->second.ack = ack;
  if (inserted) order_.push_back(ack.command_id);
  forget_oldest();
}

void CommandRecords::set_result(const dds::CommandResult& result) {
  auto [it, inserted] = records_.try_emplace(result.command_id);
  it->second.result = result;
  if (inserted) order_.push_back(result.command_id);
  forget_oldest();
}

void CommandRecords::forget_oldest() {
  // In-flight records go to the back and are looked at again later; there are at most
  // queue_depth + 1 of them, so one pass over the order finds every finished one.
  for (size_t passed = 0; records_.size() > window_ && passed < order_.size();) {
    std::string id = std::move(order_.front());
    order_.pop_front();
    const auto it = records_.find(id);
    if (it == records_.end()) continue;
    if (it->second.finished()) {
      records_.erase(it);
    } else {
      order_.push_back(std::move(id));
      ++passed;
    }
  }
}

}  // namespace sta::daemon
