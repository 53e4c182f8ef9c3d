// sta bench-camera: sustained throughput of the Aravis backend against the fake GigE camera
// at its largest size, per GigE packet size, with the CPU both ends spend.
// Measured, not asserted: it prints figures, it checks nothing.
#include "drivers/camera/aravis_camera.hpp"
#include "drivers/camera/aravis_fake_camera_process.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <arv.h>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <csignal>
#include <fstream>
#include <sstream>
#include <thread>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

namespace sta {
namespace {

using Clock = std::chrono::steady_clock;

double self_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

// utime + stime of another process, from /proc/<pid>/stat (fields 14 and 15, clock ticks).
double process_cpu_s(pid_t pid) {
  if (pid <= 0) return 0.0;
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(f, line)) return 0.0;
  std::istringstream rest(line.substr(line.rfind(')') + 2));  // skip "pid (comm) "
  std::string field;
  unsigned long long utime = 0, stime = 0;
  for (int k = 3; k <= 15 && rest >> field; ++k) {
    if (k == 14) utime = std::stoull(field);
    if (k == 15) stime = std::stoull(field);
  }
  return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

struct Run {
  std::string packet_label;
  int packet_size = 0;
  double seconds = 0, fps = 0, mbytes_per_s = 0;
  uint64_t frames = 0, incomplete = 0, missing_packets = 0, resent_packets = 0;
  double cpu_self_pct = 0, cpu_camera_pct = 0;
  std::string error;
};

Run measure(const std::string& address, const std::string& packet, PixelFormat format, int width, int height,
            double fps, int buffers, double seconds, pid_t camera_pid) {
  Run r;
  r.packet_label = packet;
  try {
    AravisCamera cam(address);
    cam.open();
    cam.set_pixel_format(format);
    cam.set_roi({0, 0, width, height});
    cam.set_frame_rate(fps);
    if (packet == "auto")
      r.packet_size = cam.auto_packet_size();
    else
      cam.set_packet_size(std::stoi(packet));
    r.packet_size = cam.packet_size();
    std::atomic<uint64_t> frames{0}, bytes{0};
    const CameraStats before = cam.stats();
    const double self0 = self_cpu_s(), cam0 = process_cpu_s(camera_pid);
    const auto t0 = Clock::now();
    cam.start_streaming(buffers, [&](Frame&& f) {
      ++frames;
      bytes += f.image.total() * f.image.elemSize();
    });
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    // The window ends here: stopping the stream takes time that is not streaming.
    const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
    r.frames = frames;
    const auto window_bytes = bytes.load();
    r.cpu_self_pct = 100.0 * (self_cpu_s() - self0) / wall;
    r.cpu_camera_pct = 100.0 * (process_cpu_s(camera_pid) - cam0) / wall;
    const CameraStats after = cam.stats();
    cam.stop_streaming();
    r.seconds = wall;
    r.fps = static_cast<double>(r.frames) / wall;
    r.mbytes_per_s = static_cast<double>(window_bytes) / wall / 1e6;
    r.incomplete = after.frames_dropped - before.frames_dropped;
    r.missing_packets = after.missing_packets - before.missing_packets;
    r.resent_packets = after.resent_packets - before.resent_packets;
    cam.close();
  } catch (const std::exception& e) {
    r.error = e.what();
  }
  return r;
}

// The 1-minute load average: on a shared 2-core machine other jobs take CPU from both ends.
std::string load_average() {
  std::ifstream f("/proc/loadavg");
  std::string one;
  f >> one;
  return one.empty() ? "unknown" : one;
}

}  // namespace

int bench_camera_tool_main(int argc, char** argv) {
  CLI::App app{"Aravis streaming throughput against the fake GigE camera (or a given camera)"};
  std::string address = "127.0.0.1";
  bool use_existing = false;
  double seconds = 5.0, fps = 1000.0;
  int width = 2048, height = 2048, buffers = 16;
  std::string format_name = "mono16";
  std::vector<std::string> packets = {"1500", "8192", "auto", "65000"};
  bool json = false;
  app.add_option("--address", address, "camera address or id");
  app.add_flag("--existing", use_existing, "benchmark a camera already at --address instead of starting the fake one");
  app.add_option("--seconds", seconds, "streaming time per packet size")->check(CLI::PositiveNumber);
  app.add_option("--fps", fps, "AcquisitionFrameRate to ask for (the fake camera skips frames it cannot send)")
      ->check(CLI::PositiveNumber);
  app.add_option("--width", width, "ROI width")->check(CLI::PositiveNumber);
  app.add_option("--height", height, "ROI height")->check(CLI::PositiveNumber);
  app.add_option("--format", format_name, "mono8 or mono16")->check(CLI::IsMember({"mono8", "mono16"}));
  app.add_option("--buffers", buffers, "stream buffer pool size")->check(CLI::Range(2, 256));
  app.add_option("--packet-sizes", packets, "GigE packet sizes in bytes, or auto (arv_camera_gv_auto_packet_size)");
  app.add_flag("--json", json, "print JSON instead of a table");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  for (const auto& p : packets)
    if (p != "auto" && (p.empty() || p.find_first_not_of("0123456789") != std::string::npos)) {
      fmt::print(stderr, "bench-camera: --packet-sizes: '{}' is neither a number of bytes nor auto\n", p);
      return 2;
    }
  const PixelFormat format = format_name == "mono8" ? PixelFormat::mono8 : PixelFormat::mono16;

  std::unique_ptr<AravisFakeCameraProcess> fake;
  try {
    if (!use_existing) fake = std::make_unique<AravisFakeCameraProcess>(address, std::chrono::seconds(10));
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench-camera: {}\n", e.what());
    return 1;
  }
  const pid_t camera_pid = fake ? fake->pid() : -1;
  const std::string load = load_average();
  std::vector<Run> runs;
  for (const auto& p : packets) runs.push_back(measure(address, p, format, width, height, fps, buffers, seconds, camera_pid));

  unsigned cores = std::thread::hardware_concurrency();
  if (json) {
    nlohmann::json out;
    out["camera"] = fake ? "arv-fake-gv-camera-0.8 -i " + address : address;
    out["width"] = width;
    out["height"] = height;
    out["format"] = to_string(format);
    out["requested_fps"] = fps;
    out["buffers"] = buffers;
    out["cores"] = cores;
    out["load_average_1min"] = load;
    for (const auto& r : runs) {
      nlohmann::json j{{"packet", r.packet_label}, {"packet_size", r.packet_size}, {"seconds", r.seconds},
                       {"frames", r.frames}, {"fps", r.fps}, {"mbytes_per_s", r.mbytes_per_s},
                       {"incomplete_frames", r.incomplete}, {"missing_packets", r.missing_packets},
                       {"resent_packets", r.resent_packets}, {"cpu_self_pct", r.cpu_self_pct},
                       {"cpu_camera_pct", r.cpu_camera_pct}};
      if (!r.error.empty()) j["error"] = r.error;
      out["runs"].push_back(j);
    }
    fmt::print("{}\n", out.dump(2));
  } else {
    fmt::print("bench-camera: {} {}x{} {}, asked {} fps, {} buffers, {:.1f} s per packet size, {} cores, load {}\n",
               fake ? "arv-fake-gv-camera-0.8 on " + address : address, width, height, to_string(format), fps,
               buffers, seconds, cores, load);
    fmt::print("CPU % is of one core (200 % = both cores); 'camera' is the fake camera process.\n\n");
    fmt::print("{:>8} {:>7} {:>8} {:>8} {:>7} {:>11} {:>9} {:>8} {:>9} {:>10}\n", "packet", "bytes", "fps", "MB/s",
               "frames", "incomplete", "missing", "resent", "CPU self", "CPU camera");
    for (const auto& r : runs) {
      if (!r.error.empty()) {
        fmt::print("{:>8} failed: {}\n", r.packet_label, r.error);
        continue;
      }
      fmt::print("{:>8} {:>7} {:>8.2f} {:>8.1f} {:>7} {:>11} {:>9} {:>8} {:>8.0f}% {:>9.0f}%\n", r.packet_label,
                 r.packet_size, r.fps, r.mbytes_per_s, r.frames, r.incomplete, r.missing_packets, r.resent_packets,
                 r.cpu_self_pct, r.cpu_camera_pct);
    }
  }
  for (const auto& r : runs)
    if (!r.error.empty()) return 1;
  return 0;
}

}  // namespace sta
