// `sta bench-daemon` (also `sta-bench daemon`): the daemon's speed, measured from a console.
//  (a) command-to-result latency of a localization at the close viewpoint with the simulated
//      camera, split into DDS (command and result transit), queue, acquisition, archive,
//      preprocessing, localization and the rest of the server's work;
//  (b) Status heartbeat jitter at the console: deviation of the heartbeats' inter-arrival
//      times from the configured period, idle and while the server localizes;
//  (c) Image topic throughput of 2448x2048 Mono16 samples between two processes on the
//      loopback configuration, against ddsperf in the same run, same configuration and size.
// The server runs as a separate process (sta egsed) on a copy of the simulation config.
// --role R --pki DIR --dds-config SECURE.xml measures (a) and (b) with DDS Security on: the
// server holds the PKI's `server` identity (dds.security: required), the console R's, and
// commands in R's partition (docs/protocol.md, "Security"); (c) is skipped.
#include "protocol/dds/messages.hpp"
#include "protocol/dds/roles.hpp"
#include "server/bench/bench_clock.hpp"
#include "server/console/client.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <dds/ddsc/dds_statistics.h>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <numeric>
#include <optional>
#include <regex>
#include <sstream>
#include <thread>

namespace sta {

namespace {

using bench::load_average;

using json = nlohmann::json;
namespace fs = std::filesystem;
using namespace std::chrono_literals;

// A child `sta TOOL ARGS...` with stdout/stderr to files; SIGTERM, then SIGKILL, on destruction.
class Child {
 public:
  Child(const std::vector<std::string>& args, const fs::path& out, const fs::path& err, const std::string& env = "") {
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(o, 1);
      dup2(e, 2);
      std::vector<std::string> copy = args;
      std::vector<char*> argv;
      for (auto& a : copy) argv.push_back(a.data());
      argv.push_back(nullptr);
      if (!env.empty()) putenv(const_cast<char*>(env.c_str()));
      execvp(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Child() { stop(); }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  bool running() {
    if (done_) return false;
    int st = 0;
    if (waitpid(pid_, &st, WNOHANG) == pid_) {
      done_ = true;
      status_ = st;
    }
    return !done_;
  }
  // Exit status, or -1 if it had to be killed.
  int wait(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (running() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(10ms);
    if (running()) {
      kill(pid_, SIGKILL);
      waitpid(pid_, &status_, 0);
      done_ = true;
      return -1;
    }
    return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1;
  }
  void stop() {
    if (!running()) return;
    kill(pid_, SIGTERM);
    wait(10s);
  }

 private:
  pid_t pid_ = -1;
  bool done_ = false;
  int status_ = 0;
};

std::string slurp(const fs::path& f) {
  std::ifstream in(f);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string self_exe() { return fs::read_symlink("/proc/self/exe").string(); }

struct Stats {
  double mean = 0, p50 = 0, p95 = 0, max = 0;
  size_t n = 0;
};
Stats stats(std::vector<double> v) {
  Stats s;
  s.n = v.size();
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  s.mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  auto q = [&](double p) { return v[std::min(v.size() - 1, static_cast<size_t>(std::ceil(p * static_cast<double>(v.size())) - 1))]; };
  s.p50 = q(0.5);
  s.p95 = q(0.95);
  s.max = v.back();
  return s;
}
json to_json(const Stats& s) { return {{"n", s.n}, {"mean", s.mean}, {"p50", s.p50}, {"p95", s.p95}, {"max", s.max}}; }

// The shipped simulation config with absolute paths, this run's archive, domain and heartbeat.
// secure_dds: empty, or the Cyclone file with DDS Security the server must run on.
fs::path write_server_config(const fs::path& shipped, const fs::path& dir, int domain, double heartbeat_s, double sim_scale,
                             const std::string& secure_dds = "") {
  std::string y = slurp(shipped);
  if (y.empty()) throw std::runtime_error("cannot read the server configuration '" + shipped.string() + "'");
  const std::string base = fs::absolute(shipped).parent_path().string() + "/";
  y = std::regex_replace(y, std::regex(R"((:\s*)\.\./)"), "$1" + base + "../");
  y = std::regex_replace(y, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + (dir / "archive").string());
  y = std::regex_replace(y, std::regex(R"((\n\s+domain:)[^\n]*)"), "$1 " + std::to_string(domain));
  y = std::regex_replace(y, std::regex(R"(heartbeat_s:[^\n]*)"), fmt::format("heartbeat_s: {}", heartbeat_s));
  y = std::regex_replace(y, std::regex(R"(sim_scale:[^\n#]*)"), fmt::format("sim_scale: {} ", sim_scale));
  if (!secure_dds.empty()) {
    const std::string before = y;
    y = std::regex_replace(y, std::regex(R"((\ndds:\n(?:  [^\n]*\n)*?)  config:[^\n]*)"),
                           "$1  config: " + fs::absolute(secure_dds).string() + "\n  security: required",
                           std::regex_constants::format_first_only);
    if (y == before) throw std::runtime_error("'" + shipped.string() + "' has no dds.config to put the secure one in");
  }
  const fs::path out = dir / "egsed.yaml";
  std::ofstream(out) << y;
  return out;
}

// ---- (b) heartbeat jitter: a reader thread stamping every Status arrival ---------------------

class HeartbeatProbe {
 public:
  HeartbeatProbe(const dds::Participant& p) : reader_(p), thread_([this] { loop(); }) {}
  ~HeartbeatProbe() {
    stop_ = true;
    thread_.join();
  }
  // Marks the arrivals that follow as taken while the server was busy (or idle).
  void set_phase(bool busy) { busy_ = busy; }
  // Inter-arrival deviations |dt - period| in ms of consecutive heartbeats (seq-adjacent among
  // the periodic publications), per phase.
  std::pair<std::vector<double>, std::vector<double>> deviations_ms(double period_s) {
    std::lock_guard lock(mutex_);
    std::vector<double> idle, busy;
    for (size_t i = 1; i < arrivals_.size(); ++i) {
      const auto& a = arrivals_[i - 1];
      const auto& b = arrivals_[i];
      if (a.busy != b.busy) continue;
      const double dev = std::abs(std::chrono::duration<double>(b.t - a.t).count() - period_s) * 1e3;
      (b.busy ? busy : idle).push_back(dev);
    }
    return {idle, busy};
  }
  size_t non_periodic() {
    std::lock_guard lock(mutex_);
    return non_periodic_;
  }

 private:
  struct Arrival {
    std::chrono::steady_clock::time_point t;
    bool busy;
  };
  void loop() {
    while (!stop_) {
      for (const auto& s : reader_.wait_take(100ms, 16)) {
        const auto now = std::chrono::steady_clock::now();
        std::lock_guard lock(mutex_);
        if (s.periodic) arrivals_.push_back({now, busy_.load()});
        else ++non_periodic_;
      }
    }
  }
  dds::Reader<dds::Status> reader_;
  std::atomic<bool> stop_{false}, busy_{false};
  std::mutex mutex_;
  std::vector<Arrival> arrivals_;
  size_t non_periodic_ = 0;
  std::thread thread_;
};

// ---- (c) Image throughput ---------------------------------------------------------------

// Window over which both receivers count: after `warmup_s` from the first sample, `window_s` long.
struct Throughput {
  double samples_per_s = 0, mbyte_per_s = 0;
  long samples = 0, lost = 0;
  double window_s = 0;
  std::string load_average;  // at the start of this run
  json diagnostics = json::object();
};

// Cyclone's statistics of one entity (dds_statistics.h) by name; 0 when the key is absent.
class EntityStats {
 public:
  explicit EntityStats(dds_entity_t e) : s_(dds_create_statistics(e)) {}
  ~EntityStats() { dds_delete_statistics(s_); }
  EntityStats(const EntityStats&) = delete;
  EntityStats& operator=(const EntityStats&) = delete;
  double get(const char* name) {
    if (s_ == nullptr || dds_refresh_statistics(s_) != DDS_RETCODE_OK) return 0;
    const auto* kv = dds_lookup_statistic(s_, name);
    if (kv == nullptr) return 0;
    return kv->kind == DDS_STAT_KIND_UINT32 ? kv->u.u32 : static_cast<double>(kv->u.u64);
  }

 private:
  dds_statistics* s_;
};

// The receiving side, run as `sta bench-daemon --image-sink`: a console's Image reader
// (typed take, converted to the C++ message as a display would get it).
// keep_all: the reader history ddsperf uses (every sample reaches the application, the
// writer is paced by the slowest take); otherwise the product's keep-last-2 display reader.
int image_sink(uint32_t domain, const std::string& dds_config, double warmup_s, double window_s, bool keep_all) {
  dds::Participant p(domain, dds_config);
  dds::Reader<dds::Image> reader(p, keep_all ? dds::TopicTraits<dds::Image>::writer_qos() : dds::TopicTraits<dds::Image>::qos());
  EntityStats rd_stats(reader.handle());
  std::optional<std::chrono::steady_clock::time_point> first;
  std::chrono::steady_clock::time_point t0, t_last;
  long counted = 0, lost = 0;
  uint64_t last_id = 0;
  double bytes = 0;
  std::vector<double> take_ms;  // per sample, in the window
  dds::Image img;  // kept between takes: each frame is copied into the same buffer, as a display would
  const auto give_up = std::chrono::steady_clock::now() + 60s;
  for (;;) {
    const auto t_take = std::chrono::steady_clock::now();
    const bool got = reader.take_one(img);
    const auto now = std::chrono::steady_clock::now();
    if (!got) {
      if (!first && now > give_up) break;
      reader.wait(200ms);
      continue;
    }
    if (!first) {
      first = now;
      t0 = now + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(warmup_s));
    }
    if (now < t0) {
      last_id = img.frame_id;
      continue;
    }
    take_ms.push_back(std::chrono::duration<double, std::milli>(now - t_take).count());
    if (counted > 0 && img.frame_id > last_id + 1) lost += static_cast<long>(img.frame_id - last_id - 1);
    ++counted;
    bytes += static_cast<double>(img.data.size());
    last_id = img.frame_id;
    t_last = now;
    if (now > t0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(window_s)))
      break;
  }
  fmt::print("{}\n", json({{"counted", counted}, {"lost", lost}, {"bytes", bytes},
                           {"span_s", counted > 1 ? std::chrono::duration<double>(t_last - t0).count() : 0.0},
                           {"take_ms_per_sample", to_json(stats(take_ms))},
                           {"discarded_bytes", rd_stats.get("discarded_bytes")}})
                         .dump());
  return counted > 1 ? 0 : 1;
}

Throughput sta_image_throughput(const std::string& dds_config, uint32_t domain, int width, int height, double warmup_s,
                                double window_s, bool keep_all, const fs::path& dir) {
  Throughput t;
  t.load_average = load_average();
  const std::string tag = keep_all ? "keep-all" : "display";
  std::vector<std::string> args = {self_exe(), "bench-daemon", "--image-sink", "--domain", std::to_string(domain),
                                   "--dds-config", dds_config, "--warmup-s", std::to_string(warmup_s),
                                   "--window-s", std::to_string(window_s)};
  if (keep_all) args.emplace_back("--sink-keep-all");
  Child sink(args, dir / ("sink-" + tag + ".out"), dir / ("sink-" + tag + ".err"));
  dds::Participant p(domain, dds_config);
  dds::Writer<dds::Image> writer(p);
  EntityStats wr_stats(writer.handle());
  if (!writer.wait_for_readers(1, 30s)) throw std::runtime_error("image sink did not match within 30 s");
  dds::Image img;
  img.server_id = "bench";
  img.command_id = "bench";
  img.encoding = "mono16";
  img.width = static_cast<uint32_t>(width);
  img.height = static_cast<uint32_t>(height);
  img.data.resize(static_cast<size_t>(width) * static_cast<size_t>(height) * 2);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<uint8_t>(i * 31 + (i >> 12));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(warmup_s + window_s + 30.0);
  uint64_t id = 0;
  long timeouts = 0;
  while (sink.running() && std::chrono::steady_clock::now() < deadline) {
    img.frame_id = ++id;
    img.stamp_ns = dds::now_ns();
    try {
      writer.write(img);
    } catch (const dds::DdsError& e) {
      if (e.code() != DDS_RETCODE_TIMEOUT) throw;  // a reader that falls behind: try again
      ++timeouts;
    }
  }
  sink.wait(10s);
  const json r = json::parse(slurp(dir / ("sink-" + tag + ".out")), nullptr, false);
  if (r.is_discarded()) throw std::runtime_error("image sink gave no result: " + slurp(dir / ("sink-" + tag + ".err")));
  t.samples = r["counted"].get<long>();
  t.lost = r["lost"].get<long>();
  t.window_s = r["span_s"].get<double>();
  if (t.samples > 1 && t.window_s > 0) {
    t.samples_per_s = static_cast<double>(t.samples - 1) / t.window_s;
    t.mbyte_per_s = t.samples_per_s * static_cast<double>(img.data.size()) / 1e6;
  }
  t.diagnostics = {{"written", id},
                   {"write_timeouts", timeouts},
                   {"rexmit_mbyte", wr_stats.get("rexmit_bytes") / 1e6},
                   {"throttle_count", wr_stats.get("throttle_count")},
                   {"time_throttle_s", wr_stats.get("time_throttle") / 1e9},
                   {"time_rexmit_s", wr_stats.get("time_rexmit") / 1e9},
                   {"reader_discarded_mbyte", r["discarded_bytes"].get<double>() / 1e6},
                   {"take_ms_per_sample", r["take_ms_per_sample"]}};
  return t;
}

// ddsperf pub/sub as two processes, same configuration and payload size; the subscriber's
// per-second totals over the same window.
Throughput ddsperf_throughput(const std::string& ddsperf, const std::string& dds_config, uint32_t domain, size_t size,
                              double warmup_s, double window_s, const fs::path& dir) {
  Throughput t;
  t.load_average = load_average();
  const std::string env = "CYCLONEDDS_URI=file://" + fs::absolute(dds_config).string();
  const int duration = static_cast<int>(std::ceil(warmup_s + window_s)) + 4;
  Child sub({ddsperf, "-i", std::to_string(domain), "-D", std::to_string(duration + 2), "sub", "waitset"},
            dir / "ddsperf-sub.out", dir / "ddsperf-sub.err", env);
  std::this_thread::sleep_for(300ms);
  Child pub({ddsperf, "-X", "-i", std::to_string(domain), "-D", std::to_string(duration), "pub", "size", std::to_string(size)},
            dir / "ddsperf-pub.out", dir / "ddsperf-pub.err", env);
  pub.wait(std::chrono::seconds(duration + 20));
  sub.wait(std::chrono::seconds(10));
  // Lines: "[pid] T  size S total N lost L delta D lost l rate ..."
  std::istringstream in(slurp(dir / "ddsperf-sub.out"));
  std::string line;
  const std::regex re(R"(\]\s+([0-9.]+)\s+size\s+(\d+)\s+total\s+(\d+)\s+lost\s+(\d+))");
  std::vector<std::tuple<double, long, long>> rows;  // time, total, lost
  while (std::getline(in, line)) {
    std::smatch m;
    if (std::regex_search(line, m, re)) rows.emplace_back(std::stod(m[1]), std::stol(m[3]), std::stol(m[4]));
  }
  const auto first = std::find_if(rows.begin(), rows.end(), [](const auto& r) { return std::get<1>(r) > 0; });
  if (first == rows.end()) throw std::runtime_error("ddsperf sub received nothing: " + slurp(dir / "ddsperf-sub.err"));
  const double t_first = std::get<0>(*first);
  // Open the window at the first report at least warmup_s after the first sample.
  auto a = std::find_if(first, rows.end(), [&](const auto& r) { return std::get<0>(r) >= t_first + warmup_s - 0.05; });
  if (a == rows.end()) throw std::runtime_error("ddsperf ran too briefly");
  auto b = a;
  for (auto it = a; it != rows.end() && std::get<0>(*it) <= std::get<0>(*a) + window_s + 0.05; ++it) b = it;
  t.window_s = std::get<0>(*b) - std::get<0>(*a);
  t.samples = std::get<1>(*b) - std::get<1>(*a);
  t.lost = std::get<2>(*b) - std::get<2>(*a);
  if (t.window_s > 0) {
    t.samples_per_s = static_cast<double>(t.samples) / t.window_s;
    t.mbyte_per_s = t.samples_per_s * static_cast<double>(size) / 1e6;
  }
  // -X: the publisher's cumulative writer statistics, the same keys as ours
  // ("discarded N rexmit N Trexmit N Tthrottle N Nthrottle N"); the last line is the total.
  std::istringstream pin(slurp(dir / "ddsperf-pub.out"));
  const std::regex rx(R"(rexmit\s+(\d+)\s+Trexmit\s+(\d+)\s+Tthrottle\s+(\d+)\s+Nthrottle\s+(\d+))");
  while (std::getline(pin, line)) {
    std::smatch m;
    if (std::regex_search(line, m, rx))
      t.diagnostics = {{"rexmit_mbyte", std::stod(m[1]) / 1e6}, {"time_rexmit_s", std::stod(m[2]) / 1e9},
                       {"time_throttle_s", std::stod(m[3]) / 1e9}, {"throttle_count", std::stod(m[4])}};
  }
  return t;
}

json throughput_json(const Throughput& t) {
  return {{"samples_per_s", t.samples_per_s}, {"mbyte_per_s", t.mbyte_per_s}, {"samples", t.samples},
          {"lost", t.lost},   {"window_s", t.window_s},         {"load_average", t.load_average},
          {"diagnostics", t.diagnostics}};
}

double median(const std::vector<double>& sorted) {
  const size_t n = sorted.size();
  return n == 0 ? 0.0 : n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
}

// The three throughput variants of (c), in the order of the first repetition.
const std::vector<std::string> kImageVariants = {"ddsperf", "sta_keep_all", "sta_display"};
const std::map<std::string, std::string> kImageLabels = {
    {"ddsperf", "ddsperf KS keep-all"},
    {"sta_keep_all", "sta_Image keep-all reader"},
    {"sta_display", "sta_Image keep-last-2 display reader"}};

}  // namespace

int bench_daemon_tool_main(int argc, char** argv) {
  CLI::App app{"sta-egsed speed from a console: localization latency split, heartbeat jitter, Image throughput vs ddsperf"};
  std::string config = STA_DEFAULT_SERVER_CONFIG, dds_config = STA_DEFAULT_DDS_CONFIG, ddsperf = "ddsperf", role_text, pki;
  int domain = 97, repeats = 5, width = 2448, height = 2048, image_reps = 3;
  double heartbeat_s = 0.2, idle_s = 6.0, warmup_s = 2.0, window_s = 8.0, sim_scale = 1.0;
  bool as_json = false, image_sink_mode = false, sink_keep_all = false, skip_latency = false, skip_images = false;
  app.add_option("--config", config, "server configuration to copy (simulated camera and arm)")->capture_default_str();
  app.add_option("--dds-config", dds_config, "Cyclone configuration (also given to ddsperf)")->capture_default_str();
  app.add_option("--domain", domain, "first of the four DDS domain ids used")->capture_default_str();
  app.add_option("--repeats", repeats, "localizations at the close viewpoint")->capture_default_str()->check(CLI::Range(1, 100));
  app.add_option("--heartbeat-s", heartbeat_s, "server heartbeat period for the jitter figure")->capture_default_str();
  app.add_option("--idle-s", idle_s, "seconds of idle heartbeats measured")->capture_default_str();
  app.add_option("--sim-scale", sim_scale, "simulated sensor scale (1 = 2448x2048)")->capture_default_str();
  app.add_option("--image-size", width, "Image sample width (height follows --image-height)")->capture_default_str();
  app.add_option("--image-height", height, "Image sample height")->capture_default_str();
  app.add_option("--warmup-s", warmup_s, "Image throughput: seconds before counting")->capture_default_str();
  app.add_option("--window-s", window_s, "Image throughput: seconds counted")->capture_default_str();
  app.add_option("--image-reps", image_reps, "Image throughput: interleaved repetitions of each variant")
      ->capture_default_str()
      ->check(CLI::Range(1, 50));
  app.add_option("--ddsperf", ddsperf, "ddsperf executable")->capture_default_str();
  app.add_flag("--skip-latency", skip_latency, "only the Image throughput");
  app.add_flag("--skip-images", skip_images, "only latency and jitter");
  app.add_flag("--json", as_json, "one JSON object on stdout");
  app.add_option("--role", role_text,
                 "operator | sequencer: (a) and (b) with DDS Security on, the console holding this role's identity "
                 "(needs --pki and a secure --dds-config; skips (c))");
  app.add_option("--pki", pki, "with --role: the folder scripts/dds-security.sh made (STA_DDS_SECURITY_DIR)");
  app.add_flag("--image-sink", image_sink_mode)->group("");  // the receiving process of (c)
  app.add_flag("--sink-keep-all", sink_keep_all)->group("");
  CLI11_PARSE(app, argc, argv);

  if (image_sink_mode) return image_sink(static_cast<uint32_t>(domain), dds_config, warmup_s, window_s, sink_keep_all);

  std::optional<dds::Role> role;
  if (!role_text.empty() || !pki.empty()) {
    const auto usage = [](const std::string& why) {
      fmt::print(stderr, "sta bench-daemon: {}\n", why);
      return 2;
    };
    role = dds::parse_role(role_text);
    if (!role || *role == dds::Role::development)
      return usage("--role: expected operator or sequencer, got '" + role_text + "'");
    if (*role == dds::Role::observer) return usage("--role observer: an observer may not command, so it has no command latency");
    if (pki.empty() || !fs::exists(fs::path(pki) / "ca" / "ca.pem") || !fs::exists(fs::path(pki) / role_text / "cert.pem") ||
        !fs::exists(fs::path(pki) / "server" / "cert.pem"))
      return usage("--pki: expected the folder scripts/dds-security.sh made (ca/, server/, " + role_text + "/), got '" + pki + "'");
    if (!dds::config_enables_security(slurp(dds_config)))
      return usage("--role: --dds-config '" + dds_config + "' has no DDS Security (use config/dds/loopback-secure.xml)");
    skip_images = true;  // ddsperf has no identity of its own here
    // Cyclone reads the identity from the environment when a process opens the domain: the
    // server child is forked with `server`, this process's console then opens it as the role.
    setenv("STA_DDS_SECURITY_DIR", fs::absolute(pki).c_str(), 1);
  }

  char tmpl[] = "/tmp/sta-bench-daemon-XXXXXX";
  if (mkdtemp(tmpl) == nullptr) {
    fmt::print(stderr, "sta-bench-daemon: cannot create a scratch folder\n");
    return 1;
  }
  const fs::path dir = tmpl;
  json out = {{"load_average_start", load_average()}, {"scratch", dir.string()}};
  try {
    if (!skip_latency) {
      const auto server_cfg = write_server_config(config, dir, domain, heartbeat_s, sim_scale, role ? dds_config : "");
      if (role) setenv("STA_DDS_IDENTITY", "server", 1);
      Child server({self_exe(), "egsed", "--config", server_cfg.string()}, dir / "egsed.out", dir / "egsed.err");
      if (role) setenv("STA_DDS_IDENTITY", role_text.c_str(), 1);
      console::Client client(static_cast<uint32_t>(domain), dds_config, "", role);
      out["dds_security"] = role ? "on: the console holds the " + role_text + " identity" : "off";
      HeartbeatProbe probe(client.participant());
      if (!client.wait_for_server(90s)) throw std::runtime_error("no server within 90 s: " + slurp(dir / "egsed.err"));
      auto run = [&](const std::string& kind, const json& params, std::chrono::seconds timeout) {
        const auto id = client.send(kind, params);
        auto o = client.await(id, timeout);
        if (o.exit_code() != console::kSucceeded)
          throw std::runtime_error(kind + " did not succeed: " + o.to_json().dump() + "\nserver log: " + dir.string() + "/egsed.err");
        return o;
      };
      run("ping", json::object(), 30s);
      std::this_thread::sleep_for(std::chrono::duration<double>(idle_s));
      // The approach places the arm at the close viewpoint from the intermediate estimate;
      // the localizations that follow start from the newest estimate.
      probe.set_phase(true);
      run("approach", {{"target", "bit_carousel"}}, 900s);
      // The split. On the critical path: acquisition (of which the camera's own grab time:
      // exposure, readout, transfer, the simulated camera's render), the wait for the archive
      // write after the computation (the write itself runs beside preprocessing and
      // localization, overlay and result write), preprocessing, localization, overlay,
      // result_write (result.json, overlay PNG), commit (rename, index), the rest of the
      // server's work and DDS. excl_camera is the total less the camera's own time.
      std::map<std::string, std::vector<double>> parts;
      const std::vector<std::string> keys = {"acquisition", "camera", "archive", "archive_wait", "preprocessing", "tables",
                                             "localization", "overlay", "result_write", "commit"};
      for (int i = 0; i < repeats; ++i) {
        const auto o = run("localize", {{"target", "bit_carousel"}}, 600s);
        const json r = json::parse(o.result->result_json);
        const auto& tm = r["timing_ms"];
        const auto part = [&](const std::string& k) { return tm.value(k, 0.0); };
        const double server_ms = static_cast<double>(o.result->finished_ns - o.result->started_ns) / 1e6;
        const double cmd_ms = static_cast<double>(o.ack->stamp_ns - client.sent_ns(o.command_id)) / 1e6;
        const double res_ms = static_cast<double>(o.result_received_ns - o.result->finished_ns) / 1e6;
        const double total = static_cast<double>(o.result_received_ns - client.sent_ns(o.command_id)) / 1e6;
        parts["total"].push_back(total);
        parts["excl_camera"].push_back(total - part("camera"));
        parts["dds_command"].push_back(cmd_ms);
        parts["dds_result"].push_back(res_ms);
        parts["dds"].push_back(cmd_ms + res_ms);
        parts["queue"].push_back(static_cast<double>(o.result->started_ns - o.ack->stamp_ns) / 1e6);
        for (const auto& k : keys) parts[k].push_back(part(k));
        parts["acquisition_other"].push_back(part("acquisition") - part("camera"));
        // A server without archive_wait wrote the archive before localizing, on the path.
        const double archive_on_path = tm.contains("archive_wait") ? part("archive_wait") : part("archive");
        parts["server_other"].push_back(server_ms - part("acquisition") - archive_on_path - part("preprocessing") -
                                        part("localization") - part("overlay") - part("result_write") - part("commit"));
        if (r["result"].value("status", "") != "ok")
          throw std::runtime_error("localization at the close viewpoint: status " + r["result"].value("status", "?"));
      }
      probe.set_phase(false);
      const auto [idle_dev, busy_dev] = probe.deviations_ms(heartbeat_s);
      out["latency_ms"] = json::object();
      for (const auto& [k, v] : parts) out["latency_ms"][k] = to_json(stats(v));
      out["heartbeat"] = {{"period_ms", heartbeat_s * 1e3},
                          {"idle_deviation_ms", to_json(stats(idle_dev))},
                          {"busy_deviation_ms", to_json(stats(busy_dev))},
                          {"on_change_samples", probe.non_periodic()}};
      out["sim_scale"] = sim_scale;
      client.send("shutdown", json::object());
      server.wait(20s);
    }
    if (!skip_images) {
      const size_t size = static_cast<size_t>(width) * static_cast<size_t>(height) * 2;
      // Interleaved repetitions, the order rotated each time, so that load from other work on
      // the host falls on all three alike; each variant keeps its own domain.
      std::map<std::string, std::vector<Throughput>> runs;
      json run_list = json::array();
      for (int rep = 0; rep < image_reps; ++rep)
        for (size_t k = 0; k < kImageVariants.size(); ++k) {
          const size_t v = (static_cast<size_t>(rep) + k) % kImageVariants.size();
          const std::string name = kImageVariants[v];
          const auto d = static_cast<uint32_t>(domain + 1) + static_cast<uint32_t>(v);
          const fs::path run_dir = dir / fmt::format("image-{}-{}", rep, name);
          fs::create_directories(run_dir);
          const Throughput t = name == "ddsperf" ? ddsperf_throughput(ddsperf, dds_config, d, size, warmup_s, window_s, run_dir)
                                                 : sta_image_throughput(dds_config, d, width, height, warmup_s, window_s,
                                                                        name == "sta_keep_all", run_dir);
          runs[name].push_back(t);
          json j = throughput_json(t);
          j["variant"] = name;
          j["rep"] = rep;
          run_list.push_back(j);
          if (!as_json)
            fmt::print(stderr, "image rep {} {:<13} {:7.2f} samples/s (load {})\n", rep, name, t.samples_per_s, t.load_average);
        }
      json summary;
      for (const auto& [name, ts] : runs) {
        std::vector<double> r;
        for (const auto& t : ts) r.push_back(t.samples_per_s);
        std::sort(r.begin(), r.end());
        summary[name] = {{"median", median(r)}, {"min", r.front()}, {"max", r.back()}, {"n", r.size()}};
      }
      const double ref = summary["ddsperf"]["median"].get<double>();
      // Ratios within one repetition (runs next to each other in time): their spread says how
      // much of the comparison is load.
      auto paired = [&](const std::string& name) {
        std::vector<double> r;
        for (size_t i = 0; i < runs[name].size(); ++i)
          if (runs["ddsperf"][i].samples_per_s > 0) r.push_back(runs[name][i].samples_per_s / runs["ddsperf"][i].samples_per_s);
        std::sort(r.begin(), r.end());
        return r.empty() ? json{{"min", 0.0}, {"max", 0.0}} : json{{"min", r.front()}, {"max", r.back()}};
      };
      out["image"] = {{"width", width},
                      {"height", height},
                      {"bytes", size},
                      {"reps", image_reps},
                      {"runs", run_list},
                      {"samples_per_s", summary},
                      {"ratio_keep_all_reader", ref > 0 ? summary["sta_keep_all"]["median"].get<double>() / ref : 0.0},
                      {"ratio_display", ref > 0 ? summary["sta_display"]["median"].get<double>() / ref : 0.0},
                      {"ratio_keep_all_reader_per_rep", paired("sta_keep_all")},
                      {"ratio_display_per_rep", paired("sta_display")}};
    }
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-bench-daemon: {}\n", e.what());
    return 1;
  }
  out["load_average_end"] = load_average();
  if (as_json) {
    fmt::print("{}\n", out.dump());
    return 0;
  }
  fmt::print("sta bench-daemon (load average {} -> {}; DDS Security {})\n", out["load_average_start"].get<std::string>(),
             out["load_average_end"].get<std::string>(), out.value("dds_security", "off"));
  if (out.contains("latency_ms")) {
    fmt::print("\n(a) localize at the close viewpoint, simulated camera x{}: command to result [ms], {} runs\n",
               out["sim_scale"].get<double>(), repeats);
    fmt::print("{:<34} {:>10} {:>10} {:>10} {:>10}\n", "part", "mean", "p50", "p95", "max");
    // Indented parts are within the part above them; (beside) runs beside the critical path.
    const std::vector<std::pair<const char*, const char*>> rows = {
        {"total", "total"},
        {"excl_camera", "total less the camera's own time"},
        {"dds", "dds"},
        {"dds_command", "  dds_command"},
        {"dds_result", "  dds_result"},
        {"queue", "queue"},
        {"acquisition", "acquisition"},
        {"camera", "  camera (grab)"},
        {"acquisition_other", "  acquisition_other"},
        {"archive", "archive write (beside)"},
        {"archive_wait", "archive_wait"},
        {"preprocessing", "preprocessing"},
        {"tables", "  tables built"},
        {"localization", "localization"},
        {"overlay", "overlay"},
        {"result_write", "result_write (result, overlay PNG)"},
        {"commit", "commit (rename, index)"},
        {"server_other", "server_other"}};
    for (const auto& [k, label] : rows) {
      const auto& s = out["latency_ms"][k];
      fmt::print("{:<34} {:>10.2f} {:>10.2f} {:>10.2f} {:>10.2f}\n", label, s["mean"].get<double>(), s["p50"].get<double>(),
                 s["p95"].get<double>(), s["max"].get<double>());
    }
    const auto& h = out["heartbeat"];
    fmt::print("\n(b) Status heartbeat at the console, period {:.0f} ms: |inter-arrival - period| [ms]\n",
               h["period_ms"].get<double>());
    fmt::print("{:<22} {:>6} {:>10} {:>10} {:>10}\n", "phase", "n", "mean", "p95", "max");
    for (const char* k : {"idle_deviation_ms", "busy_deviation_ms"}) {
      const auto& s = h[k];
      fmt::print("{:<22} {:>6} {:>10.2f} {:>10.2f} {:>10.2f}\n", k, s["n"].get<size_t>(), s["mean"].get<double>(),
                 s["p95"].get<double>(), s["max"].get<double>());
    }
  }
  if (out.contains("image")) {
    const auto& im = out["image"];
    fmt::print("\n(c) Image {}x{} mono16 ({} B), two processes, {}\n"
               "    {} interleaved repetitions (order rotated), {} s counted after {} s warm-up each\n",
               width, height, im["bytes"].get<size_t>(), dds_config, im["reps"].get<int>(), window_s, warmup_s);
    fmt::print("{:<5} {:<38} {:>10} {:>8} {:>6} {:>8}  {}\n", "rep", "", "samples/s", "samples", "lost", "window s",
               "load average at start");
    for (const auto& r : im["runs"])
      fmt::print("{:<5} {:<38} {:>10.2f} {:>8} {:>6} {:>8.2f}  {}\n", r["rep"].get<int>(),
                 kImageLabels.at(r["variant"].get<std::string>()), r["samples_per_s"].get<double>(),
                 r["samples"].get<long>(), r["lost"].get<long>(), r["window_s"].get<double>(),
                 r["load_average"].get<std::string>());
    fmt::print("\n{:<40} {:>10} {:>10} {:>10}\n", "samples/s", "median", "min", "max");
    for (const auto& name : kImageVariants) {
      const auto& m = im["samples_per_s"][name];
      fmt::print("{:<40} {:>10.2f} {:>10.2f} {:>10.2f}\n", kImageLabels.at(name), m["median"].get<double>(),
                 m["min"].get<double>(), m["max"].get<double>());
    }
    const auto pct = [&](const char* k, const char* m) { return im[k][m].get<double>() * 100; };
    fmt::print("ratio of medians, sta_Image keep-all reader (ddsperf's QoS) / ddsperf: {:.0f} % (per repetition {:.0f}-{:.0f} %)\n"
               "ratio of medians, sta_Image display reader (product QoS) / ddsperf:    {:.0f} % (per repetition {:.0f}-{:.0f} %)\n"
               "(the keep-last-2 display reader skips to the newest frame: its 'lost' are frames it skipped)\n",
               im["ratio_keep_all_reader"].get<double>() * 100, pct("ratio_keep_all_reader_per_rep", "min"),
               pct("ratio_keep_all_reader_per_rep", "max"), im["ratio_display"].get<double>() * 100,
               pct("ratio_display_per_rep", "min"), pct("ratio_display_per_rep", "max"));
  }
  return 0;
}

}  // namespace sta
