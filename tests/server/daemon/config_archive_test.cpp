// The daemon's configuration validation, the archive's atomicity and recovery, and what the
// daemon archives when a localization throws (in process, over DDS on the loopback file).
#include "algorithms/geometry/viewpoint.hpp"
#include "algorithms/os_container/arm_roll.hpp"
#include "drivers/arm/arm.hpp"
#include "server/console/client.hpp"
#include "server/daemon/archive.hpp"
#include "server/daemon/config.hpp"
#include "server/daemon/daemon.hpp"
#include "server/localize/localize_capture.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <sys/resource.h>

#include <atomic>
#include <csignal>
#include <fstream>
#include <regex>
#include <thread>

namespace sta::daemon {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string sim_yaml() {
  std::ifstream in(std::string(STA_SOURCE_DIR) + "/config/server/sim.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

fs::path write_config(const std::string& name, const std::string& text) {
  const auto dir = sta::test::scratch_dir("daemon-config-" + name);
  // Keep the shipped file's relative paths valid.
  const auto file = fs::path(STA_SOURCE_DIR) / "config" / "server" / (".test-" + name + ".yaml");
  std::ofstream(file) << text;
  return file;
}

std::string config_error(const std::string& name, const std::string& text) {
  const auto file = write_config(name, text);
  try {
    load_daemon_config(file);
  } catch (const ConfigError& e) {
    fs::remove(file);
    return e.what();
  }
  fs::remove(file);
  return "";
}

// `text` with its first `from` replaced by `to` (a failure when there is none).
std::string replaced_once(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  if (pos != std::string::npos) text.replace(pos, from.size(), to);
  return text;
}

TEST(DaemonConfig, ShippedSimConfigLoads) {
  const auto c = load_daemon_config(fs::path(STA_SOURCE_DIR) / "config/server/sim.yaml");
  EXPECT_EQ(c.camera.backend, "sim");
  EXPECT_EQ(c.arm.backend, "sim");
  ASSERT_TRUE(c.simulation.has_value());
  EXPECT_TRUE(c.taught_T_base_target.count("bit_carousel"));
  EXPECT_EQ(c.digest.size(), 16u);
}

// The OS configuration: every viewpoint of every slot, rolled as the server rolls it, is inside
// the arm's workspace, placed from the teach point or from the true pose (where the estimates
// put the later stages).
TEST(DaemonConfig, ShippedOsConfigReachesEveryRolledOsViewpoint) {
  const auto c = load_daemon_config(fs::path(STA_SOURCE_DIR) / "config/server/sim-os.yaml");
  ASSERT_TRUE(c.simulation.has_value());
  ASSERT_EQ(c.taught_T_base_target.size(), 1u);  // the one target the simulated camera renders
  const Icd& icd = sta::test::icd();
  for (const Pose& T_base_target : {c.taught_T_base_target.at("os_container"), c.simulation->world_T_base_target.at("os_container")})
    for (int slot = 0; slot < icd.os_container.slot_count(); ++slot) {
      const double roll = os_container::choose_arm_roll(icd, slot).roll_deg;
      for (const char* vp : {"far", "intermediate", "close"}) {
        const Pose T = T_base_target * viewpoint_T_target_flange(icd, "os_container", vp, slot, roll);
        EXPECT_EQ(workspace_violation(c.arm.workspace, T), "") << "slot " << slot << " " << vp;
      }
    }
}

TEST(DaemonConfig, ErrorsNameTheKey) {
  const std::string base = sim_yaml();
  const auto replaced = [&](const std::string& from, const std::string& to) { return replaced_once(base, from, to); };
  EXPECT_NE(config_error("cam", replaced("backend: sim                 #", "backend: usb3 #")).find("camera.backend"), std::string::npos);
  EXPECT_NE(config_error("dom", replaced("domain: 0", "domain: 999")).find("dds.domain"), std::string::npos);
  EXPECT_NE(config_error("typo", replaced("queue_depth: 4", "queue_dept: 4")).find("queue_dept"), std::string::npos);
  EXPECT_NE(config_error("speed", replaced("speed_m_s: 0.20", "speed_m_s: 0.9")).find("arm.speed_m_s"), std::string::npos);
  EXPECT_NE(config_error("target", replaced("  bit_carousel:                # the teach", "  bit_carusel:  # the teach"))
                .find("targets.bit_carusel"),
            std::string::npos);
}

// Values that load but cannot work are errors naming their key (they were accepted).
TEST(DaemonConfig, OutOfRangeValuesAndBadPathsNameTheirKey) {
  const std::string base = sim_yaml();
  const auto replaced = [&](const std::string& from, const std::string& to) { return replaced_once(base, from, to); };
  const auto scratch = sta::test::scratch_dir("daemon-config-paths");
  std::ofstream(scratch / "a-file") << "x";
  const std::vector<std::tuple<std::string, std::string, std::string>> cases = {
      {"home", replaced("translation_m: [0.40, 0.0, 0.30]", "translation_m: [1.40, 0.0, 0.30]"),
       "arm.T_base_flange_home: the home pose is outside arm.workspace"},
      {"home-in-keep-out", replaced("radius_m: 0.05, z_min_m: -0.30, z_max_m: 0.15", "radius_m: 0.45, z_min_m: -0.30, z_max_m: 0.40"),
       "arm.T_base_flange_home: the home pose is inside arm.workspace.keep_out keep-out zone 'arm_base_column'"},
      {"keep-out-radius", replaced("radius_m: 0.05", "radius_m: -1"), "arm.workspace.keep_out[0].cylinder.radius_m"},
      {"queue0", replaced("queue_depth: 4", "queue_depth: 0"), "queue_depth: expected 1-64"},
      {"threads", replaced("render_threads: 2", "render_threads: 512"), "camera.render_threads: expected 1-64 threads"},
      {"threads0", replaced("render_threads: 2", "render_threads: 0"), "camera.render_threads: expected 1-64 threads"},
      {"hz5", replaced("telemetry_hz: 20", "telemetry_hz: 5"), "telemetry_hz: expected 10-50 Hz"},
      {"hz100", replaced("telemetry_hz: 20", "telemetry_hz: 100"), "telemetry_hz: expected 10-50 Hz"},
      {"archive-file", std::regex_replace(base, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + (scratch / "a-file").string()),
       "archive_dir: '" + (scratch / "a-file").string() + "' exists and is not a folder"},
      {"archive-under-file",
       std::regex_replace(base, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + (scratch / "a-file" / "archive").string()),
       "archive_dir: cannot create"},
      {"icd", std::regex_replace(base, std::regex(R"(icd_dir:[^\n]*)"), "icd_dir: /no/such/icd"),
       "icd_dir: ICD folder '/no/such/icd' does not exist"},
      // A name past NAME_MAX threw a bare std::filesystem_error (found writing the fuzz seeds:
      // tests/fuzz/corpus/daemon_config/regress_name_too_long.yaml).
      {"dds-name-too-long", replaced("config: ../dds/loopback.xml", "config: " + std::string(300, 'd')),
       "dds.config: cannot look up"},
      {"archive-name-too-long",
       std::regex_replace(base, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + std::string(300, 'a') + "/archive"),
       "archive_dir: cannot look up"},
  };
  for (const auto& [name, text, expected] : cases) {
    SCOPED_TRACE(name);
    const std::string e = config_error(name, text);
    EXPECT_NE(e.find(expected), std::string::npos) << e;
  }
  // The ends of the documented telemetry range load.
  EXPECT_EQ(config_error("hz10", replaced("telemetry_hz: 20", "telemetry_hz: 10")), "");
  EXPECT_EQ(config_error("hz50", replaced("telemetry_hz: 20", "telemetry_hz: 50")), "");
}

cv::Mat frame(int w, int h, uint16_t v) { return cv::Mat(h, w, CV_16UC1, cv::Scalar(v)); }

CaptureToArchive sample_capture() {
  CaptureToArchive c;
  c.target = "bit_carousel";
  c.label = "far";
  c.command_id = "t:1";
  c.camera = sta::test::icd().camera;
  c.frames = {{frame(64, 48, 100), 100.0}, {frame(64, 48, 400), 400.0}};
  c.T_base_flange = Pose::Identity();
  c.prior_T_cam_target = Pose::Identity();
  return c;
}

TEST(Archive, CaptureAppearsOnlyWhenWholeAndReadsBack) {
  const auto dir = sta::test::scratch_dir("archive-whole");
  Archive a(dir);
  const auto pending = a.begin(sample_capture());
  // Before commit: only a hidden temporary folder, nothing indexed.
  EXPECT_EQ(pending.tmp_dir.filename().string().rfind(".tmp-", 0), 0u);
  EXPECT_TRUE(a.index().empty());
  LocalizationResult r;
  r.target = "bit_carousel";
  r.status = "failed";
  r.error = "test";
  const auto path = a.commit(pending, r, cv::Mat());
  EXPECT_FALSE(fs::exists(pending.tmp_dir));
  const auto cap = read_capture(path);
  EXPECT_EQ(cap.manifest.views[0].frames.size(), 2u);
  EXPECT_EQ(cap.camera.fx, sta::test::icd().camera.fx);  // camera.yaml round-trips exactly
  EXPECT_EQ(cap.camera.k1, sta::test::icd().camera.k1);
  EXPECT_TRUE(fs::exists(path / "result.json"));
  ASSERT_EQ(a.index().size(), 1u);
  EXPECT_EQ(a.index()[0]["capture"], path.filename().string());
}

// An OS capture names the slot served (the capture format requires it; the localizer reads it).
TEST(Archive, AnOsCaptureNamesTheSlotServed) {
  const auto dir = sta::test::scratch_dir("archive-os-slot");
  Archive a(dir);
  CaptureToArchive c = sample_capture();
  c.target = "os_container";
  c.slot = 12;
  const auto path = a.commit(a.begin(c));
  EXPECT_EQ(read_capture(path).manifest.slot, 12);
  c.slot.reset();
  try {
    (void)a.begin(c);
    ADD_FAILURE() << "an OS capture without its slot was archived";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("slot"), std::string::npos) << e.what();
  }
  EXPECT_EQ(a.index().size(), 1u);
}

// The daemon localizes a staged capture while its files are written: what it sees must be
// exactly what read_capture and sta-localize see in the archived folder.
TEST(Archive, AStagedCaptureIsWhatTheArchivedFolderReadsBack) {
  const auto dir = sta::test::scratch_dir("archive-staged");
  Archive a(dir);
  CaptureToArchive c = sample_capture();
  c.camera.width = 64;
  c.camera.height = 48;
  c.camera.fx = 1234.5678901234567;
  c.camera.k2 = -0.0123456789012345678;
  cv::RNG rng(3);
  for (auto& f : c.frames) {
    f.image = cv::Mat(48, 64, CV_16UC1);
    rng.fill(f.image, cv::RNG::UNIFORM, 0, 4096);
  }
  cv::Mat flat(48, 64, CV_16UC1);
  rng.fill(flat, cv::RNG::UNIFORM, 2000, 3000);
  c.flat_field = flat;
  c.T_base_flange = Pose(Eigen::AngleAxisd(0.1234567890123, Eigen::Vector3d(1, 2, 3).normalized()));
  c.T_base_flange->translation() = Eigen::Vector3d(0.1 / 3, -0.2 / 7, 0.3 / 11);
  c.prior_T_cam_target = Pose(Eigen::AngleAxisd(0.987654321, Eigen::Vector3d(3, -1, 2).normalized()));
  c.prior_T_cam_target.translation() = Eigen::Vector3d(0.01 / 3, 0.02 / 7, 0.6 / 11);
  c.truth = {{"note", "simulation ground truth"}};

  const StagedCapture staged = a.stage(c);
  EXPECT_TRUE(a.index().empty());
  EXPECT_EQ(staged.pending.tmp_dir.filename().string().rfind(".tmp-", 0), 0u);
  a.write(staged);
  EXPECT_TRUE(a.index().empty()) << "written is not committed";
  const auto path = a.commit(staged.pending, std::nullopt, cv::Mat());
  const Capture back = read_capture(path);
  const Capture& live = staged.capture;
  EXPECT_EQ(camera_model_yaml(back.camera), camera_model_yaml(live.camera));
  EXPECT_EQ(back.camera.fx, c.camera.fx);
  EXPECT_EQ(back.camera.k2, c.camera.k2);
  ASSERT_TRUE(back.manifest.prior_T_cam_target && live.manifest.prior_T_cam_target);
  EXPECT_EQ(back.manifest.prior_T_cam_target->matrix(), live.manifest.prior_T_cam_target->matrix());
  EXPECT_EQ(back.manifest.views[0].T_base_flange->matrix(), live.manifest.views[0].T_base_flange->matrix());
  EXPECT_EQ(back.manifest.truth, live.manifest.truth);
  ASSERT_EQ(back.manifest.views[0].frames.size(), staged.frames.size());
  const CaptureImages images = load_capture_images(back);
  for (size_t i = 0; i < staged.frames.size(); ++i) {
    EXPECT_EQ(back.manifest.views[0].frames[i].exposure_us, live.manifest.views[0].frames[i].exposure_us);
    EXPECT_EQ(cv::norm(images.frames[i], staged.frames[i], cv::NORM_INF), 0.0) << i;
  }
  EXPECT_EQ(cv::norm(images.flat, staged.flat, cv::NORM_INF), 0.0);
  ASSERT_EQ(a.index().size(), 1u);
}

TEST(Archive, TheFlatFieldWrittenIsTheOneGivenAfterItChanges) {
  // The flat's PNG is encoded once per image: a changed flat (same size) must be written anew.
  const auto dir = sta::test::scratch_dir("archive-flat");
  Archive a(dir);
  cv::RNG rng(5);
  cv::Mat flat(48, 64, CV_16UC1);
  rng.fill(flat, cv::RNG::UNIFORM, 2000, 3000);
  std::vector<cv::Mat> written;
  for (int i = 0; i < 3; ++i) {
    CaptureToArchive c = sample_capture();
    c.camera.width = 64;
    c.camera.height = 48;
    if (i == 2) flat.at<uint16_t>(7, 9) += 1;  // in place: same buffer, other content
    c.flat_field = flat;
    const auto path = a.commit(a.begin(c), std::nullopt, cv::Mat());
    written.push_back(load_capture_images(read_capture(path)).flat);
    EXPECT_EQ(cv::norm(written.back(), flat, cv::NORM_INF), 0.0) << i;
  }
  EXPECT_NE(cv::norm(written[2], written[0], cv::NORM_INF), 0.0);
}

TEST(Archive, RecoveryRemovesPartialsAndReconcilesTheIndex) {
  const auto dir = sta::test::scratch_dir("archive-recover");
  fs::path whole;
  {
    Archive a(dir);
    a.begin(sample_capture());  // a crash before commit: the temporary folder stays
    whole = a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
    const auto unindexed = a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
    // Simulate a crash between rename and index append: drop the last index line...
    std::ifstream in(dir / "index.jsonl");
    std::string first;
    std::getline(in, first);
    in.close();
    // ...and a torn line plus a line for a folder that is gone.
    std::ofstream(dir / "index.jsonl") << first << "\n{\"capture\": \"gone\"}\n{\"capt";
  }
  Archive b(dir);
  EXPECT_EQ(b.recovery().removed_partial, 1);
  EXPECT_EQ(b.recovery().indexed_missing, 1);
  EXPECT_EQ(b.recovery().dropped_stale, 2);
  const auto idx = b.index();
  ASSERT_EQ(idx.size(), 2u);
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
  for (const auto& line : idx) EXPECT_TRUE(fs::exists(dir / line["capture"].get<std::string>() / "capture.json"));
}

// One bad line (`{"capture": 5}` stopped the daemon with a bare json type_error) is moved to
// index.quarantine.jsonl verbatim, named by file and line, and the archive opens.
TEST(Archive, MalformedIndexLinesAreQuarantinedNamedAndTheArchiveOpens) {
  const auto dir = sta::test::scratch_dir("archive-bad-index");
  std::string good;
  {
    Archive a(dir);
    a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
    std::ifstream in(dir / "index.jsonl");
    std::getline(in, good);
  }
  const std::vector<std::string> bad = {R"({"capture": 5})", R"([1, 2])", R"({"capture": "../../etc"})", R"({"target": "x"})",
                                        "not json at all"};
  {
    std::ofstream out(dir / "index.jsonl");
    out << bad[0] << "\n" << good << "\n";
    for (size_t i = 1; i < bad.size(); ++i) out << bad[i] << "\n";
  }
  Archive b(dir);
  EXPECT_EQ(b.recovery().dropped_stale, 5);
  ASSERT_EQ(b.recovery().notes.size(), 5u);
  EXPECT_EQ(b.recovery().notes[0], "index.jsonl line 1: capture: expected the capture folder's name (a string)");
  EXPECT_EQ(b.recovery().notes[1], "index.jsonl line 3: not a JSON object");
  EXPECT_NE(b.recovery().notes[2].find("line 4: capture: '../../etc' is not the name of a capture folder"), std::string::npos);
  EXPECT_NE(b.recovery().notes[4].find("line 6: not JSON"), std::string::npos);
  ASSERT_EQ(b.index().size(), 1u);
  EXPECT_EQ(b.index()[0].dump(), json::parse(good).dump());
  // Every dropped line is kept, verbatim, with its line number.
  std::ifstream q(dir / "index.quarantine.jsonl");
  std::vector<json> kept;
  for (std::string line; std::getline(q, line);) kept.push_back(json::parse(line));
  ASSERT_EQ(kept.size(), bad.size());
  for (size_t i = 0; i < bad.size(); ++i) {
    EXPECT_EQ(kept[i]["text"], bad[i]);
    EXPECT_EQ(kept[i]["file"], "index.jsonl");
  }
  EXPECT_EQ(kept[0]["line"], 1);
  // Reopening finds nothing more to do.
  Archive c(dir);
  EXPECT_EQ(c.recovery().dropped_stale, 0);
}

// The archive folder deleted under a running server: recreated, and said so (the notifier
// feeds Event, health() Status); a first start in a missing folder says so too.
TEST(Archive, AFolderDeletedUnderTheServerIsRecreatedAndSaidSo) {
  const auto dir = sta::test::scratch_dir("archive-deleted") / "archive";
  std::vector<std::string> told;
  Archive a(dir, [&](const std::string& t) { told.push_back(t); });
  EXPECT_TRUE(a.recovery().created);
  EXPECT_NE(a.health().find("did not exist at start"), std::string::npos) << a.health();
  a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
  EXPECT_TRUE(told.empty());
  fs::remove_all(dir);
  const auto path = a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
  ASSERT_EQ(told.size(), 1u);
  EXPECT_NE(told[0].find("was deleted while the server ran: recreated with an empty index"), std::string::npos) << told[0];
  EXPECT_EQ(a.health(), told[0]);
  ASSERT_EQ(a.index().size(), 1u);
  EXPECT_EQ(a.index()[0]["capture"], path.filename().string());
  a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
  EXPECT_EQ(told.size(), 1u);  // said once
}

// A write that fails (a full disk, injected as a file size limit) is the archive's health
// until a capture goes in whole; nothing written before it is lost, nothing half is left.
TEST(Archive, AFailedWriteIsItsHealthUntilACaptureGoesIn) {
  const auto dir = sta::test::scratch_dir("archive-full");
  Archive a(dir);
  const auto first = a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
  EXPECT_EQ(a.health(), "ok");
  CaptureToArchive big = sample_capture();
  cv::Mat noise(1024, 1024, CV_16UC1);
  cv::randu(noise, 0, 4096);  // does not compress below the limit
  big.frames = {{noise, 100.0}};
  struct rlimit old{};
  getrlimit(RLIMIT_FSIZE, &old);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = old;
  small.rlim_cur = 64 * 1024;
  setrlimit(RLIMIT_FSIZE, &small);
  EXPECT_ANY_THROW(a.begin(big));
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  EXPECT_NE(a.health().find("archive write failed: cannot write"), std::string::npos) << a.health();
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
  EXPECT_NO_THROW(read_capture(first));
  a.commit(a.begin(sample_capture()), std::nullopt, cv::Mat());
  EXPECT_EQ(a.health(), "ok");
  EXPECT_EQ(a.index().size(), 2u);
}

// The localization runs while the frames are being archived: when it throws, the frames must
// still be archived (whole, indexed, without a result) and named in the failed answer.
TEST(DaemonLocalize, ALocalizationThatThrowsStillArchivesTheFramesAndNamesThem) {
  const auto dir = sta::test::scratch_dir("daemon-localize-throws");
  std::string y = sim_yaml();
  y = std::regex_replace(y, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + (dir / "archive").string());
  y = std::regex_replace(y, std::regex(R"((\n\s+domain:)[^\n]*)"), "$1 214");
  y = std::regex_replace(y, std::regex(R"(sim_scale:[^\n#]*)"), "sim_scale: 0.25 ");
  const auto file = write_config("localize-throws", y);
  const DaemonConfig cfg = load_daemon_config(file);
  fs::remove(file);
  const Icd icd = load_icd(cfg.icd_dir);
  Hardware hw = make_hardware(cfg, icd);
  hw.localizers["bit_carousel"] = [](const Capture&, const CaptureImages&, LocalizationTiming&, cv::Mat&) -> LocalizationResult {
    throw std::runtime_error("the localizer failed on purpose");
  };
  std::atomic<bool> stop{false};
  console::Outcome o;
  {
    Daemon daemon(cfg, icd, std::move(hw));
    std::thread server([&] { daemon.run(stop); });
    console::Client client(cfg.dds_domain, cfg.dds_config.string());
    if (client.wait_for_server(std::chrono::seconds(60)))
      o = client.await(client.send("localize", {{"target", "bit_carousel"}}), std::chrono::seconds(300));
    stop = true;
    server.join();
  }
  ASSERT_TRUE(o.result.has_value()) << "no result";
  EXPECT_EQ(o.result->outcome, dds::Outcome::failed);
  EXPECT_NE(o.result->error.find("the localizer failed on purpose"), std::string::npos) << o.result->error;
  const fs::path capture = o.result->archive_path;
  ASSERT_FALSE(capture.empty()) << "the failed answer names no capture";
  EXPECT_EQ(capture.parent_path(), dir / "archive");
  const Capture back = read_capture(capture);
  EXPECT_GE(back.manifest.views.at(0).frames.size(), 1u);
  EXPECT_LE(back.manifest.views.at(0).frames.size(), static_cast<size_t>(cfg.acquisition.bracket_frames));
  EXPECT_EQ(load_capture_images(back).frames.size(), back.manifest.views[0].frames.size());
  EXPECT_FALSE(fs::exists(capture / "result.json"));
  for (const auto& e : fs::directory_iterator(dir / "archive")) EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
  Archive reopened(dir / "archive");
  EXPECT_EQ(reopened.recovery().removed_partial + reopened.recovery().indexed_missing + reopened.recovery().dropped_stale, 0);
  ASSERT_EQ(reopened.index().size(), 1u);
  EXPECT_EQ(reopened.index()[0]["capture"], capture.filename().string());
  EXPECT_FALSE(reopened.index()[0].contains("status"));
}

}  // namespace
}  // namespace sta::daemon
