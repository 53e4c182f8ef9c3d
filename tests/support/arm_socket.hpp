// Connecting to an arm simulator process (`sta arm-sim --socket PATH`) that may still be
// starting: retried until it listens, within the generous deadline.
#pragma once

#include "drivers/arm/can_transport.hpp"
#include "tests/support/wait.hpp"

#include <memory>
#include <string>

namespace sta::test {

inline std::unique_ptr<can::SeqPacketTransport> connect_when_ready(const std::string& path,
                                                                   std::chrono::milliseconds deadline = kGenerous) {
  std::unique_ptr<can::SeqPacketTransport> t;
  wait_until(
      [&] {
        try {
          t = can::SeqPacketTransport::connect(path);
        } catch (const can::TransportError&) {
        }
        return t != nullptr;
      },
      deadline, std::chrono::milliseconds(20));
  return t ? std::move(t) : can::SeqPacketTransport::connect(path);  // the last try throws the reason
}

}  // namespace sta::test
