#include "server/daemon/event_log.hpp"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/stdout_sinks.h>

#include <mutex>

namespace sta::daemon {

namespace {

class EventSink final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  EventSink(const dds::Participant& p, std::string server_id) : writer_(p), server_id_(std::move(server_id)) {}

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    dds::Event e;
    e.server_id = server_id_;
    e.severity = static_cast<int32_t>(msg.level);
    e.source = std::string(msg.logger_name.data(), msg.logger_name.size());
    e.text = std::string(msg.payload.data(), msg.payload.size());
    e.seq = ++seq_;
    e.stamp_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(msg.time.time_since_epoch()).count();
    writer_.write(e);
  }
  void flush_() override {}

 private:
  dds::Writer<dds::Event> writer_;
  std::string server_id_;
  uint64_t seq_ = 0;
};

}  // namespace

std::shared_ptr<spdlog::logger> make_event_logger(const dds::Participant& participant, const std::string& server_id) {
  auto err = std::make_shared<spdlog::sinks::stderr_sink_mt>();
  // key=value lines: grep- and parser-friendly, one record per line.
  err->set_formatter(std::make_unique<spdlog::pattern_formatter>("%Y-%m-%dT%H:%M:%S.%fZ level=%l src=%n msg=\"%v\"",
                                                                  spdlog::pattern_time_type::utc));
  auto events = std::make_shared<EventSink>(participant, server_id);
  auto logger = std::make_shared<spdlog::logger>("egsed", spdlog::sinks_init_list{err, events});
  logger->set_level(spdlog::level::info);
  logger->flush_on(spdlog::level::info);
  return logger;
}

}  // namespace sta::daemon
