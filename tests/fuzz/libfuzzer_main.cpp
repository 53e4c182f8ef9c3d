// libFuzzer's entry point for one target, chosen at compile time (STA_FUZZ_TARGET).
#include "tests/fuzz/targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  sta::fuzz::STA_FUZZ_TARGET(data, size);
  return 0;
}
