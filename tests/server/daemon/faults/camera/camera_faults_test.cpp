// Camera faults against the real daemon: `sta arm-sim`, `sta sim-gige` and `sta egsed` as
// processes (tests/server/daemon/aravis/aravis_bench.hpp), egsed's camera opened at
// 127.0.0.2 where a lossy GigE Vision relay (gige_relay.hpp) stands in for the camera and
// forwards to sim-gige on 127.0.0.1. Each fault: the command fails with a typed camera error
// or is retaken, the camera comes back, and the archive holds only whole captures. Each test
// prints its figure (one "camera fault:" line).
#include "protocol/capture/capture_format.hpp"
#include "tests/server/daemon/aravis/aravis_bench.hpp"
#include "tests/server/daemon/faults/camera/gige_relay.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <future>
#include <regex>
#include <set>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

// A frame is 2448 x 2048 Mono16 (10 MB) in 7354 GVSP packets (the fake camera's 1400 bytes).
constexpr uint64_t kPacketsPerFrame = 7354;

AravisBenchOptions bench_options(const std::string& name, uint32_t domain, double frame_timeout_s) {
  AravisBenchOptions o;
  o.name = name;
  o.domain = domain;
  o.camera_address = "127.0.0.2";
  // A grab that sees no whole frame gives up after frame_timeout_s (60 s on the bench).
  o.config_edits = {{"frame_timeout_s: [0-9.]+", "frame_timeout_s: " + std::to_string(frame_timeout_s)}};
  return o;
}

std::string relay_figures(const GigeRelayStats& s) {
  char buf[480];
  std::snprintf(buf, sizeof buf,
                "relay: %llu stream packets, %llu dropped, %llu reordered, %llu resend requests for %llu packets, %llu "
                "re-sent, %llu unavailable (%llu never reached the relay)",
                static_cast<unsigned long long>(s.stream_packets), static_cast<unsigned long long>(s.dropped),
                static_cast<unsigned long long>(s.reordered), static_cast<unsigned long long>(s.resend_requests),
                static_cast<unsigned long long>(s.resend_packets_asked), static_cast<unsigned long long>(s.resent),
                static_cast<unsigned long long>(s.resend_unavailable), static_cast<unsigned long long>(s.upstream_lost));
  return buf;
}

// The archive holds exactly `expected` (folder names), each whole (read_capture accepts it)
// and indexed, and nothing half-written (no .tmp- folder).
void expect_archive_holds(const fs::path& archive, const std::set<std::string>& expected) {
  std::set<std::string> folders, indexed;
  if (fs::exists(archive))
    for (const auto& e : fs::directory_iterator(archive))
      if (e.is_directory()) folders.insert(e.path().filename().string());
  std::ifstream index(archive / "index.jsonl");
  for (std::string line; std::getline(index, line);)
    if (!line.empty()) indexed.insert(json::parse(line)["capture"].get<std::string>());
  EXPECT_EQ(folders, expected) << "capture folders (a .tmp- one is a half capture)";
  EXPECT_EQ(indexed, expected);
  for (const auto& name : expected) {
    const Capture c = read_capture(archive / name);
    ASSERT_EQ(c.manifest.views.size(), 1u) << name;
    EXPECT_GE(c.manifest.views[0].frames.size(), 2u) << name << ": an HDR bracket";
  }
}

std::string folder_of(const json& run) { return fs::path(run["result"].value("capture", "")).filename().string(); }

ConsoleRun acquire_hdr(const AravisBench& bench, int timeout_s) {
  return bench.console({"send", "acquire_hdr", "--target", "bit_carousel", "--timeout", std::to_string(timeout_s)},
                       std::chrono::seconds(timeout_s + 60));
}

// The egsed log line of a reconnection: "camera ... reconnected in N ms (S s after it was lost)".
std::optional<std::pair<double, double>> reconnect_figures(const std::string& log) {
  std::smatch m;
  if (!std::regex_search(log, m, std::regex("reconnected in ([0-9.]+) ms \\(([0-9.]+) s after it was lost\\)")))
    return std::nullopt;
  return std::pair{std::stod(m[1]), std::stod(m[2])};
}

// sim-gige killed (SIGKILL) while a bracket streams: the command fails `disconnected` (after
// one retake on a re-opened camera, which finds nothing), nothing is archived; sim-gige
// restarted: the idle server reconnects by itself and the next bracket is archived whole.
TEST(CameraFaults, CameraKilledMidBracketFailsDisconnectedArchivesNothingAndReconnects) {
  const auto t_test = std::chrono::steady_clock::now();
  GigeRelay relay({});
  relay.start();
  AravisBench bench(bench_options("camfault-kill", 182, 20));
  bench.start();

  auto pending = std::async(std::launch::async, [&] { return acquire_hdr(bench, 120); });
  // Mid-bracket: two and a half frames have streamed through the relay.
  ASSERT_TRUE(wait_until([&] { return relay.stats().stream_packets > kPacketsPerFrame * 5 / 2; }, 120s))
      << relay_figures(relay.stats()) << bench.logs();
  const uint64_t packets_at_kill = relay.stats().stream_packets;
  bench.gige().signal(SIGKILL);
  const auto t_kill = std::chrono::steady_clock::now();
  ASSERT_EQ(bench.gige().wait(10s), -SIGKILL);
  const ConsoleRun failed = pending.get();
  const double kill_to_answer_s = seconds_since(t_kill);
  EXPECT_EQ(failed.j.value("outcome", ""), "failed") << failed.out << bench.logs();
  EXPECT_EQ(failed.j.value("error", "").rfind("disconnected: ", 0), 0u) << failed.j.value("error", "");
  EXPECT_EQ(failed.j.value("archive_path", ""), "");
  expect_archive_holds(bench.archive(), {});

  // The camera comes back: the idle server re-opens it within a few heartbeats.
  bench.start_gige();
  const auto t_restart = std::chrono::steady_clock::now();
  ASSERT_TRUE(wait_until([&] { return reconnect_figures(bench.egsed_log()).has_value(); }, 90s)) << bench.logs();
  const double restart_to_reconnect_s = seconds_since(t_restart);
  const auto [reconnect_ms, lost_s] = *reconnect_figures(bench.egsed_log());

  const ConsoleRun ok = acquire_hdr(bench, 120);
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << bench.logs();
  EXPECT_EQ(ok.j["result"].value("camera_retries", -1), 0);
  EXPECT_EQ(ok.j["result"]["camera_stats"].value("reconnects", 0), 1);
  expect_archive_holds(bench.archive(), {folder_of(ok.j)});
  std::printf("camera fault: sim-gige killed after %llu stream packets (frame %.1f of the bracket): answered `%s` %.1f s "
              "after the kill, archive empty; restarted: reconnected %.1f s after sim-gige served again (re-open %.0f ms, "
              "%.1f s lost in all); next bracket archived whole; test %.1f s\n",
              static_cast<unsigned long long>(packets_at_kill), double(packets_at_kill) / kPacketsPerFrame,
              failed.j.value("error", "").substr(0, 60).c_str(), kill_to_answer_s, restart_to_reconnect_s, reconnect_ms,
              lost_s, seconds_since(t_test));
}

// Loss and reordering on the stream with the camera's packet resend: Aravis asks for every
// missing packet, the relay re-sends it (through the same lossy link) and every frame of the
// bracket arrives whole; the capture is archived whole.
void loss_is_resent(const std::string& name, uint32_t domain, double loss) {
  const auto t_test = std::chrono::steady_clock::now();
  GigeRelayOptions ro;
  ro.loss = loss;
  ro.reorder = 0.01;
  ro.seed = domain;
  GigeRelay relay(ro);
  relay.start();
  AravisBench bench(bench_options(name, domain, 20));
  bench.start();
  const auto t_cmd = std::chrono::steady_clock::now();
  const ConsoleRun ok = acquire_hdr(bench, 150);
  const double command_s = seconds_since(t_cmd);
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << relay_figures(relay.stats()) << bench.logs();
  const GigeRelayStats s = relay.stats();
  const json cs = ok.j["result"]["camera_stats"];
  EXPECT_GT(s.dropped, 0u);
  EXPECT_GT(s.reordered, 0u);
  EXPECT_GT(s.capability_rewrites, 0u) << "the relay offered packet resend";
  EXPECT_GT(s.resent, 0u) << "Aravis asked for the lost packets";
  EXPECT_GT(cs.value("resent_packets", uint64_t{0}), 0u);
  expect_archive_holds(bench.archive(), {folder_of(ok.j)});
  std::printf("camera fault: %.0f %% loss + 1 %% reordering: %s; server: %llu frames delivered, %llu dropped "
              "(incomplete), %llu packets resent, %llu missing; %d retakes; acquire_hdr %.1f s; test %.1f s\n",
              loss * 100, relay_figures(s).c_str(), static_cast<unsigned long long>(cs.value("frames_delivered", uint64_t{0})),
              static_cast<unsigned long long>(cs.value("frames_dropped", uint64_t{0})),
              static_cast<unsigned long long>(cs.value("resent_packets", uint64_t{0})),
              static_cast<unsigned long long>(cs.value("missing_packets", uint64_t{0})),
              ok.j["result"].value("camera_retries", -1), command_s, seconds_since(t_test));
}

TEST(CameraFaults, OnePercentLossAndReorderingAreResentAndTheCaptureIsWhole) {
  loss_is_resent("camfault-loss1", 183, 0.01);
}

TEST(CameraFaults, FivePercentLossAndReorderingAreResentAndTheCaptureIsWhole) {
  loss_is_resent("camfault-loss5", 184, 0.05);
}

// The same 1 % loss from a camera without packet resend (the fake camera's own GVCP
// capabilities: Aravis does not ask): no frame of 6900 packets arrives
// whole, every one is dropped as incomplete, the grab times out, the bracket is retaken once
// on a re-opened camera and the command fails `timeout`; nothing is archived. With the loss
// gone the next bracket is archived whole.
TEST(CameraFaults, LossWithoutResendFailsTimeoutAndArchivesNothing) {
  const auto t_test = std::chrono::steady_clock::now();
  GigeRelayOptions ro;
  ro.loss = 0.01;
  ro.resend = false;
  ro.seed = 185;
  GigeRelay relay(ro);
  relay.start();
  constexpr double kFrameTimeoutS = 6;
  AravisBench bench(bench_options("camfault-noresend", 185, kFrameTimeoutS));
  bench.start();
  const auto t_cmd = std::chrono::steady_clock::now();
  const ConsoleRun failed = acquire_hdr(bench, 120);
  const double command_s = seconds_since(t_cmd);
  EXPECT_EQ(failed.j.value("outcome", ""), "failed") << failed.out << bench.logs();
  const std::string error = failed.j.value("error", "");
  EXPECT_EQ(error.rfind("timeout: ", 0), 0u) << error;
  EXPECT_NE(error.find("after 1 retake"), std::string::npos) << error;
  expect_archive_holds(bench.archive(), {});
  const GigeRelayStats s = relay.stats();
  EXPECT_EQ(s.resent, 0u);
  EXPECT_EQ(s.capability_rewrites, 0u) << "the device offered no resend";

  relay.set_loss(0);
  const ConsoleRun ok = acquire_hdr(bench, 120);
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << bench.logs();
  const json cs = ok.j["result"]["camera_stats"];
  EXPECT_GT(cs.value("frames_dropped", uint64_t{0}), 0u) << "the incomplete frames of the failed command";
  expect_archive_holds(bench.archive(), {folder_of(ok.j)});
  std::printf("camera fault: 1 %% loss, no resend: %s; answered `%s` after %.1f s (frame timeout %.0f s, one retake); "
              "server dropped %llu incomplete frames; archive empty; loss off: next bracket whole; test %.1f s\n",
              relay_figures(s).c_str(), error.substr(0, 60).c_str(), command_s, kFrameTimeoutS,
              static_cast<unsigned long long>(cs.value("frames_dropped", uint64_t{0})), seconds_since(t_test));
}

// The stream stalls (no packet reaches the server; the control channel answers): the grab
// times out, the server re-opens the camera and retakes the bracket from the start; the stall
// ends meanwhile and the bracket is archived whole, its answer saying it was retaken once.
TEST(CameraFaults, AStalledStreamIsRetakenOnAReopenedCameraAndArchivedWhole) {
  const auto t_test = std::chrono::steady_clock::now();
  GigeRelay relay({});
  relay.start();
  constexpr double kFrameTimeoutS = 8;
  AravisBench bench(bench_options("camfault-stall", 186, kFrameTimeoutS));
  bench.start();
  // A first bracket before the stall: the stream is known good.
  const ConsoleRun first = acquire_hdr(bench, 120);
  ASSERT_EQ(first.j.value("outcome", ""), "succeeded") << first.out << bench.logs();

  // Only a re-open after the stall counts: on a loaded machine the first bracket may have
  // needed one already (seen once beside two CPU burners: the stall then ended at once).
  const size_t log_at_stall = bench.egsed_log().size();
  relay.stall(true);
  const auto t_stall = std::chrono::steady_clock::now();
  auto pending = std::async(std::launch::async, [&] { return acquire_hdr(bench, 120); });
  ASSERT_TRUE(wait_until(
      [&] { return bench.egsed_log().find("re-opening the camera", log_at_stall) != std::string::npos; }, 90s))
      << bench.logs();
  const double stall_to_retake_s = seconds_since(t_stall);
  relay.stall(false);
  const ConsoleRun ok = pending.get();
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << bench.logs();
  EXPECT_EQ(ok.j["result"].value("camera_retries", -1), 1);
  const GigeRelayStats s = relay.stats();
  EXPECT_GT(s.stalled, 0u);
  expect_archive_holds(bench.archive(), {folder_of(first.j), folder_of(ok.j)});
  std::printf("camera fault: stream stalled: %llu packets held back; grab timed out and the camera re-opened %.1f s "
              "after the stall began (frame timeout %.0f s); bracket retaken once and archived whole; test %.1f s\n",
              static_cast<unsigned long long>(s.stalled), stall_to_retake_s, kFrameTimeoutS, seconds_since(t_test));
}

// A bench behind a clean relay whose sim-gige stamps the applied exposure into every frame
// (--frame-info) and injects an exposure fault (`fault`: its option, from frame 2 on).
struct ExposureFaultBench {
  GigeRelay relay{GigeRelayOptions{}};
  AravisBench bench;
  ExposureFaultBench(const std::string& name, uint32_t domain, const std::string& fault) : bench(options(name, domain, fault)) {
    relay.start();
    bench.start();
  }
  static AravisBenchOptions options(const std::string& name, uint32_t domain, const std::string& fault) {
    AravisBenchOptions o = bench_options(name, domain, 20);
    o.gige_args = {"--frame-info", fault, "2"};
    return o;
  }
};

// An acquire_hdr (the console waits up to 150 s) and its time, from the console's start to its answer.
struct TimedAcquire {
  ConsoleRun run;
  double seconds;
};
TimedAcquire timed_acquire(AravisBench& bench) {
  const auto t0 = std::chrono::steady_clock::now();
  ConsoleRun run = acquire_hdr(bench, 150);
  return {std::move(run), seconds_since(t0)};
}

// The camera acknowledges an exposure (ExposureTime reads back the new value) but the sensor
// keeps the old one: the frames' own information (sim-gige --frame-info) disagrees with the
// exposure the camera accepted, every retake of the frame says so, and the bracket fails
// `exposure not applied`; the server re-opens the camera (every setting written again) and
// retakes the bracket from the start, which the camera now applies: archived whole, answered
// with camera_retries 1.
TEST(CameraFaults, AnExposureTheCameraDidNotApplyIsCaughtFromTheFrameAndRetakenOnAReopenedCamera) {
  const auto t_test = std::chrono::steady_clock::now();
  ExposureFaultBench rig("camfault-exposure", 187, "--miss-exposure-after");
  AravisBench& bench = rig.bench;
  const auto [ok, command_s] = timed_acquire(bench);
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << bench.logs();
  EXPECT_EQ(ok.j["result"].value("camera_retries", -1), 1);
  const std::string log = bench.egsed_log();
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("bracket failed \\((exposure not applied: [^)]*)\\)"))) << bench.logs();
  const std::string why = m[1];
  EXPECT_NE(why.find("after 4 tries"), std::string::npos) << why;  // the sequencer's three retakes, then the error
  expect_archive_holds(bench.archive(), {folder_of(ok.j)});
  // The archived frames are at the exposures the answer names (the retaken bracket's).
  const Capture c = read_capture(bench.archive() / folder_of(ok.j));
  std::vector<double> archived;
  for (const auto& f : c.manifest.views.at(0).frames) archived.push_back(f.exposure_us);
  EXPECT_EQ(json(archived), ok.j["result"]["exposures_us"]);
  std::printf("camera fault: exposure acknowledged but not applied: `%s`; camera re-opened, bracket retaken once and "
              "archived whole (%zu frames); acquire_hdr %.1f s; test %.1f s\n",
              why.c_str(), archived.size(), command_s, seconds_since(t_test));
}

// An exposure stuck for good (sim-gige --stuck-exposure-after: from frame 2 on the sensor
// applies no ExposureTime change, each write acknowledged and read back): the first bracket
// fails `exposure not applied`, the retake on the re-opened camera fails the same way, the
// command fails with that typed error, nothing is archived and Status names the camera fault.
// The camera repaired (SIGUSR1 to sim-gige: the fault ends, the connection untouched), the next
// bracket is archived whole on the first take and Status says the camera is ok.
TEST(CameraFaults, AnExposureStuckForGoodFailsTypedAfterOneRetakeArchivesNothingAndWorksOnceRepaired) {
  const auto t_test = std::chrono::steady_clock::now();
  ExposureFaultBench rig("camfault-stuck", 197, "--stuck-exposure-after");
  AravisBench& bench = rig.bench;
  const auto [failed, command_s] = timed_acquire(bench);
  ASSERT_EQ(failed.j.value("outcome", ""), "failed") << failed.out << bench.logs();
  const std::string error = failed.j.value("error", "");
  EXPECT_EQ(error.rfind("exposure not applied: ", 0), 0u) << error;
  EXPECT_NE(error.find("(after 1 retake on a re-opened camera)"), std::string::npos) << error;
  EXPECT_EQ(failed.j.value("archive_path", ""), "");
  expect_archive_holds(bench.archive(), {});
  // Both takes failed the same way (the first one is logged with its retake).
  EXPECT_NE(bench.egsed_log().find("bracket failed (exposure not applied: "), std::string::npos) << bench.logs();
  json st;
  EXPECT_TRUE(wait_until([&] {
    st = bench.console({"status"}, 60s).j;
    return st.is_object() && st.value("camera_health", "").rfind("exposure not applied: ", 0) == 0;
  })) << st.dump();
  const std::string health = st.value("camera_health", "");

  bench.gige().signal(SIGUSR1);
  ASSERT_TRUE(wait_until([&] { return bench.gige().out().find("faults cleared") != std::string::npos; })) << bench.logs();
  const auto [ok, fixed_to_archived_s] = timed_acquire(bench);
  ASSERT_EQ(ok.j.value("outcome", ""), "succeeded") << ok.out << bench.logs();
  EXPECT_EQ(ok.j["result"].value("camera_retries", -1), 0);
  expect_archive_holds(bench.archive(), {folder_of(ok.j)});
  EXPECT_TRUE(wait_until([&] {
    st = bench.console({"status"}, 60s).j;
    return st.is_object() && st.value("camera_health", "") == "ok";
  })) << st.dump();
  std::printf("camera fault: exposure stuck for good: answered `%s` after %.1f s, archive empty, Status camera_health "
              "`%s`; repaired: next bracket archived whole on the first take %.1f s later; test %.1f s\n",
              error.c_str(), command_s, health.substr(0, 80).c_str(), fixed_to_archived_s, seconds_since(t_test));
  RecordProperty("stuck_failed_ms", static_cast<int>(command_s * 1e3));
}

}  // namespace
}  // namespace sta::test
