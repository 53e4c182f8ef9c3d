// The server's YAML configuration (config/server/*.yaml), as sta-egsed loads it at start.
#include "protocol/icd/yaml_reader.hpp"
#include "server/daemon/config.hpp"
#include "tests/fuzz/scratch_file.hpp"
#include "tests/fuzz/targets.hpp"

namespace sta::fuzz {

void daemon_config(const uint8_t* data, size_t size) {
  const auto file = write_scratch("config.yaml", data, size);
  try {
    (void)daemon::load_daemon_config(file);
  } catch (const ConfigError& e) {
    expect_clear_message(e.what(), "config.yaml");
  }
}

}  // namespace sta::fuzz
