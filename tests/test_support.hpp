// Small helpers shared by the test binaries.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "protocol/icd/icd_loader.hpp"

#include <filesystem>

namespace sta::test {

// The project's shipped ICD copy, loaded once per binary.
inline const Icd& icd() {
  static const Icd loaded = load_icd(STA_TEST_ICD_DIR);
  return loaded;
}

// A fresh, empty folder under the build tree for one test.
inline std::filesystem::path scratch_dir(const std::string& name) {
  const auto dir = std::filesystem::path(STA_BINARY_DIR) / "test-scratch" / name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace sta::test
