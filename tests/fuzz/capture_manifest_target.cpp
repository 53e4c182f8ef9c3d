// capture.json as the localizers and sta archive verify read it.
#include "protocol/capture/capture_format.hpp"
#include "tests/fuzz/targets.hpp"

#include <string>

namespace sta::fuzz {

void capture_manifest(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const CaptureManifest m = parse_capture_manifest(text, "capture.json");
    // What was accepted writes back and reads back (the archive rewrites manifests).
    (void)parse_capture_manifest(capture_manifest_to_json(m).dump(), "capture.json (rewritten)");
  } catch (const CaptureError& e) {
    expect_clear_message(e.what(), "capture.json");
  }
}

}  // namespace sta::fuzz
