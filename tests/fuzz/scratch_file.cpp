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
  // A new file for every input, not the old one truncated: ext4 writes a file that was
  // truncated to 0 and rewritten back to the disk when it is closed (auto_da_alloc), so each
  // input cost a disk write, and on a busy disk the YAML targets ran at 64-79 inputs/s. A new
  // file, removed by the next input, stays in the page cache; the loaders read it as before.
  std::error_code ignored;
  fs::remove(p, ignored);
  std::ofstream out(p, std::ios::binary);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  if (!out.flush()) throw std::runtime_error("cannot write the scratch file " + p.string());
  return p;
}

}  // namespace sta::fuzz
