// Structured logging: one line per record on stderr (time, level, source, message) and the
// same record on the DDS Event topic, so that consoles see the server's log.
#pragma once

#include "protocol/dds/messages.hpp"

#include <spdlog/logger.h>

#include <memory>
#include <string>

namespace sta::daemon {

std::shared_ptr<spdlog::logger> make_event_logger(const dds::Participant& participant, const std::string& server_id);

}  // namespace sta::daemon
