// Where a benchmark figure was measured: the CPU model, the instruction sets it has, the
// code path our dispatched loops took on it and what OpenCV's build dispatches to. The same
// binary runs at very different speeds on different x86-64 CPUs (SSE2 baseline build,
// AVX2 loops picked at run time), so a figure without these lines says little.
#pragma once

#include "algorithms/common/cpu_dispatch.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>

#include <fstream>
#include <string>
#include <thread>

namespace sta::bench {

struct CpuInfo {
  std::string model = "unknown";  // /proc/cpuinfo "model name"
  std::string isa;                // the instruction sets of interest this CPU has
  std::string dispatched;         // the path of our run-time dispatched loops
  std::string opencv;             // OpenCV's baseline and dispatched features, as it reports them
  int cores = 0;                  // hardware threads the OS reports
};

inline CpuInfo cpu_info() {
  CpuInfo c;
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) c.model = line.substr(line.find_first_not_of(" \t", colon + 1));
      break;
    }
#if STA_SIMD_X86
  __builtin_cpu_init();
  const auto add = [&](bool present, const char* name) {
    if (!present) return;
    if (!c.isa.empty()) c.isa += ' ';
    c.isa += name;
  };
  add(__builtin_cpu_supports("sse2"), "sse2");
  add(__builtin_cpu_supports("sse4.1"), "sse4.1");
  add(__builtin_cpu_supports("sse4.2"), "sse4.2");
  add(__builtin_cpu_supports("avx"), "avx");
  add(__builtin_cpu_supports("avx2"), "avx2");
  add(__builtin_cpu_supports("fma"), "fma");
  add(__builtin_cpu_supports("avx512f"), "avx512f");
#endif
  if (c.isa.empty()) c.isa = "unknown";
  c.dispatched = simd::dispatched_isa();
  c.opencv = cv::getCPUFeaturesLine();
  c.cores = static_cast<int>(std::thread::hardware_concurrency());
  return c;
}

inline nlohmann::json to_json(const CpuInfo& c) {
  return {{"model", c.model}, {"isa", c.isa}, {"dispatched", c.dispatched}, {"opencv_features", c.opencv},
          {"cores", c.cores}};
}

// Two lines for a text report.
inline std::string describe(const CpuInfo& c) {
  return "cpu: " + c.model + " (" + std::to_string(c.cores) + " hardware threads)\n  instruction sets: " + c.isa +
         "; our loops dispatched: " + c.dispatched + "; OpenCV: " + c.opencv + "\n";
}

}  // namespace sta::bench
