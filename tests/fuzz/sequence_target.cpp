// An acceptance sequence (sequences/*.yaml), as sta-console run and check load it.
#include "protocol/icd/yaml_reader.hpp"
#include "server/console/sequence.hpp"
#include "tests/fuzz/scratch_file.hpp"
#include "tests/fuzz/targets.hpp"

namespace sta::fuzz {

void sequence(const uint8_t* data, size_t size) {
  const auto file = write_scratch("sequence.yaml", data, size);
  try {
    (void)console::load_sequence(file);
  } catch (const ConfigError& e) {
    expect_clear_message(e.what(), "sequence.yaml");
  }
}

}  // namespace sta::fuzz
