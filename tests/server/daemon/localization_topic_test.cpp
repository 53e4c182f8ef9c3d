// The typed sta_Localization topic: a localize run by the daemon (in process, over DDS on the
// loopback file) is published as a Localization sample whose poses, covariance and capture are
// the JSON result's, and `sta console watch` started afterwards prints it. The localizer is a
// stand-in with a known answer, so that the test checks the daemon's publishing, not the localizer.
#include "protocol/capture/capture_format.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/console/client.hpp"
#include "server/daemon/config.hpp"
#include "server/daemon/daemon.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <regex>
#include <thread>

namespace sta::daemon {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::array<double, 16> row_major(const json& rows) {
  std::array<double, 16> m{};
  for (size_t r = 0; r < 4; ++r)
    for (size_t c = 0; c < 4; ++c) m[r * 4 + c] = rows.at(r).at(c).get<double>();
  return m;
}

TEST(DaemonLocalize, EveryLocalizationIsPublishedAsATypedSampleEqualToTheJsonResult) {
  const auto dir = sta::test::scratch_dir("daemon-localization-topic");
  std::ifstream in(std::string(STA_SOURCE_DIR) + "/config/server/sim.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string y = ss.str();
  const std::string src = std::string(STA_SOURCE_DIR) + "/config/";
  y = std::regex_replace(y, std::regex("icd_dir: \\.\\./icd"), "icd_dir: " + src + "icd");
  y = std::regex_replace(y, std::regex("config: \\.\\./dds/loopback.xml"), "config: " + src + "dds/loopback.xml");
  y = std::regex_replace(y, std::regex("model: \\.\\./icd/"), "model: " + src + "icd/");
  y = std::regex_replace(y, std::regex(R"(archive_dir:[^\n]*)"), "archive_dir: " + (dir / "archive").string());
  y = std::regex_replace(y, std::regex(R"((\n\s+domain:)[^\n]*)"), "$1 218");
  y = std::regex_replace(y, std::regex(R"(sim_scale:[^\n#]*)"), "sim_scale: 0.25 ");
  std::ofstream(dir / "egsed.yaml") << y;
  const DaemonConfig cfg = load_daemon_config(dir / "egsed.yaml");
  const Icd icd = load_icd(cfg.icd_dir);
  Hardware hw = make_hardware(cfg, icd);

  // A known answer: a pose 0.8 m ahead, tilted, with a covariance 2x its CRB in every sigma
  // but the last (3x), so the CRB ratio is 3.
  Pose T_cam_target = Pose::Identity();
  T_cam_target.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T_cam_target.translation() = Eigen::Vector3d(0.012, -0.034, 0.8);
  Eigen::Matrix<double, 6, 6> cov = Eigen::Matrix<double, 6, 6>::Zero();
  json crb = json::array();
  for (int i = 0; i < 6; ++i) {
    const double sigma = 1e-4 * (i + 1);
    crb.push_back(sigma);
    cov(i, i) = std::pow((i == 5 ? 3.0 : 2.0) * sigma, 2);
  }
  cov(0, 1) = cov(1, 0) = 1e-9;  // off the diagonal, to see the layout is row-major
  cov(2, 4) = 2e-9;
  cov(4, 2) = 2e-9;
  hw.localizers["bit_carousel"] = [&](const Capture& c, const CaptureImages&, LocalizationTiming&, cv::Mat&) {
    LocalizationResult r;
    r.target = c.manifest.target;
    r.status = "ok";
    r.T_cam_target = T_cam_target;
    r.covariance_6x6 = cov;
    r.diagnostics["crb_sigma_rotvec_rad_t_m"] = crb;
    return r;
  };

  std::atomic<bool> stop{false};
  console::Outcome o;
  std::vector<dds::Localization> got;
  std::string watched;
  {
    Daemon daemon(cfg, icd, std::move(hw));
    std::thread server([&] { daemon.run(stop); });
    console::Client client(cfg.dds_domain, cfg.dds_config.string());
    dds::Reader<dds::Localization> reader(client.participant());
    if (client.wait_for_server(std::chrono::seconds(60))) {
      o = client.await(client.send("localize", {{"target", "bit_carousel"}}), std::chrono::seconds(300));
      // Reliable and transient-local: the sample reaches this reader even if it matched late.
      sta::test::wait_until([&] {
        for (auto& l : reader.take()) got.push_back(std::move(l));
        return !got.empty();
      });
      // A console started afterwards shows it too (transient-local), in `watch`.
      sta::test::Process watch({"console", "--json", "--domain", std::to_string(cfg.dds_domain), "--dds-config",
                                cfg.dds_config.string(), "watch"},
                               (dir / "watch.out").string(), (dir / "watch.err").string());
      sta::test::wait_until([&] { return watch.out().find("\"topic\":\"localization\"") != std::string::npos; });
      watch.signal(SIGINT);
      EXPECT_EQ(watch.wait(std::chrono::seconds(30)), 0) << watch.err();
      std::istringstream lines(watch.out());
      for (std::string line; std::getline(lines, line);)
        if (line.find("\"topic\":\"localization\"") != std::string::npos) watched = line;
    }
    stop = true;
    server.join();
  }
  ASSERT_TRUE(o.result.has_value()) << "no result";
  ASSERT_EQ(o.result->outcome, dds::Outcome::succeeded) << o.result->error;
  ASSERT_EQ(got.size(), 1u) << "one localization, one sample";
  const json r = json::parse(o.result->result_json);
  const dds::Localization& l = got[0];
  EXPECT_EQ(l.command_id, o.command_id);
  EXPECT_EQ(l.server_id, cfg.server_id);
  EXPECT_EQ(l.target, "bit_carousel");
  EXPECT_EQ(l.viewpoint, "here");
  EXPECT_EQ(l.localization_status, dds::LocalizationStatus::ok);
  EXPECT_TRUE(l.pose_valid);
  EXPECT_EQ(l.capture_path, r["capture"].get<std::string>());
  EXPECT_EQ(l.capture_path, o.result->archive_path);
  // Bit-equal: both are the same doubles (nlohmann writes round-trip precision).
  EXPECT_EQ(l.T_cam_target, row_major(r["result"]["T_cam_target"]));
  EXPECT_EQ(l.T_base_target, row_major(r["T_base_target_est"]));
  for (size_t i = 0; i < 6; ++i)
    for (size_t k = 0; k < 6; ++k) EXPECT_EQ(l.covariance[i * 6 + k], r["result"]["covariance_6x6"][i][k].get<double>()) << i << k;
  EXPECT_NEAR(l.crb_ratio, 3.0, 1e-12);
  // And the JSON's pose is the localizer's.
  EXPECT_NEAR(l.T_cam_target[11], 0.8, 1e-15);
  ASSERT_FALSE(watched.empty()) << "watch printed no localization";
  const json w = json::parse(watched);
  EXPECT_EQ(w["command_id"], o.command_id);
  EXPECT_EQ(w["status"], "ok");
  EXPECT_EQ(w["T_base_target"], json(l.T_base_target));
}

}  // namespace
}  // namespace sta::daemon
