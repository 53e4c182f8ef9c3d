// The fuzz targets of the parsers that take input from outside the server (issue 15): each
// feeds one input to its parser and returns normally when the parser accepted it or rejected
// it with its typed exception and a message naming what is wrong. Anything else (another
// exception type, an empty message, a crash, a sanitizer report) escapes: libFuzzer reports it,
// and the replay test (replay_test.cpp) fails on it in the normal build.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace sta::fuzz {

using Target = void (*)(const uint8_t* data, size_t size);

void capture_manifest(const uint8_t* data, size_t size);  // protocol/capture: capture.json text
void daemon_config(const uint8_t* data, size_t size);     // server/daemon/config: the YAML file
void command_params(const uint8_t* data, size_t size);    // protocol/dds/command_dictionary: kind byte + params_json
void sequence(const uint8_t* data, size_t size);          // server/console/sequence: the YAML file
void can_frames(const uint8_t* data, size_t size);        // drivers/arm/can_protocol: a stream of frames

struct NamedTarget {
  std::string_view name;  // also the corpus folder: tests/fuzz/corpus/<name>
  Target run;
};
inline constexpr NamedTarget kTargets[] = {
    {"capture_manifest", capture_manifest}, {"daemon_config", daemon_config}, {"command_params", command_params},
    {"sequence", sequence},                 {"can_frames", can_frames},
};

// An expected rejection: its message must say something (the parsers prefix file and key).
// Throws std::logic_error otherwise, which the callers let escape.
void expect_clear_message(const char* what, std::string_view must_contain = {});

}  // namespace sta::fuzz
