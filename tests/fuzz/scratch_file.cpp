#include "tests/fuzz/scratch_file.hpp"

#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <stdexcept>

namespace sta::fuzz {

namespace fs = std::filesystem;

const fs::path& scratch_dir() {
  static const fs::path dir = [] {
    const fs::path d = fs::temp_directory_path() / ("sta-fuzz-" + std::to_string(::getpid()));
    fs::create_directories(d);
    std::error_code ec;
    fs::create_directory_symlink(STA_FUZZ_ICD_DIR, d / "icd", ec);
    std::ofstream(d / "dds.xml") << "<CycloneDDS/>\n";
    // Removed at exit: the fuzzer runs millions of inputs, the folder holds the last one.
    std::atexit([] {
      std::error_code ignored;
      fs::remove_all(scratch_dir(), ignored);
    });
    return d;
  }();
  return dir;
}

fs::path write_scratch(const std::string& name, const uint8_t* data, size_t size) {
  const fs::path p = scratch_dir() / name;
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  if (!out.flush()) throw std::runtime_error("cannot write the scratch file " + p.string());
  return p;
}

}  // namespace sta::fuzz
