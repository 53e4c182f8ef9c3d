// Device frame ids that wrap (GigE Vision block ids are 16 bits: 65535 -> 0 or -> 1)
// unwrapped to a 64-bit counter, with the number of frames skipped in between.
#pragma once

#include <cstdint>

namespace sta {

class FrameIdUnwrapper {
 public:
  explicit FrameIdUnwrapper(int bits = 16) : modulus_(bits >= 64 ? 0 : (uint64_t{1} << bits)) {}

  struct Result {
    uint64_t id = 0;       // monotonic 64-bit id
    uint64_t skipped = 0;  // frames missing since the previous id (0 when consecutive)
    bool repeated = false;  // same or older id than before (a duplicate or out-of-order buffer)
  };

  Result next(uint64_t raw) {
    if (!started_) {
      started_ = true;
      last_raw_ = raw;
      id_ = raw;
      return {id_, 0, false};
    }
    uint64_t delta = modulus_ == 0 ? raw - last_raw_ : (raw - last_raw_) & (modulus_ - 1);
    // GigE Vision never sends block id 0: a wrap 65535 -> 1 is a step of one.
    if (modulus_ != 0 && raw < last_raw_ && raw != 0 && last_raw_ != 0 && saw_zero_ == false) --delta;
    if (raw == 0) saw_zero_ = true;
    if (delta == 0 || (modulus_ != 0 && delta > modulus_ / 2)) return {id_, 0, true};
    last_raw_ = raw;
    id_ += delta;
    return {id_, delta - 1, false};
  }

  void reset() { *this = FrameIdUnwrapper(modulus_ == 0 ? 64 : bits_of(modulus_)); }

 private:
  static int bits_of(uint64_t m) {
    int b = 0;
    while (m > 1) {
      m >>= 1;
      ++b;
    }
    return b;
  }
  uint64_t modulus_;
  bool started_ = false;
  bool saw_zero_ = false;  // the device does use id 0, so a wrap is an ordinary step
  uint64_t last_raw_ = 0;
  uint64_t id_ = 0;
};

}  // namespace sta
