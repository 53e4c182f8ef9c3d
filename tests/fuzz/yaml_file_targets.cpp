// The YAML files the server and the console load: the server's configuration
// (config/server/*.yaml, as sta-egsed loads it at start) and an acceptance sequence
// (sequences/*.yaml, as sta-console run and check load it).
#include "protocol/icd/yaml_reader.hpp"
#include "server/console/sequence.hpp"
#include "server/daemon/config.hpp"
#include "tests/fuzz/scratch_file.hpp"
#include "tests/fuzz/targets.hpp"

namespace sta::fuzz {

namespace {

// Writes the input as `name` in the scratch folder and loads it: a ConfigError must name the file.
template <class Load>
void load_yaml_file(const char* name, const uint8_t* data, size_t size, Load load) {
  const auto file = write_scratch(name, data, size);
  try {
    (void)load(file);
  } catch (const ConfigError& e) {
    expect_clear_message(e.what(), name);
  }
}

}  // namespace

void daemon_config(const uint8_t* data, size_t size) { load_yaml_file("config.yaml", data, size, daemon::load_daemon_config); }
void sequence(const uint8_t* data, size_t size) { load_yaml_file("sequence.yaml", data, size, console::load_sequence); }

}  // namespace sta::fuzz
