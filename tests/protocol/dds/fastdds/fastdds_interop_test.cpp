// Another vendor's DDS against the real server: sta-egsed runs as its own process on the
// simulated camera and arm (Cyclone DDS, config/dds/loopback.xml, its own domain), and a
// console built on eProsima Fast DDS (fastdds_console.hpp) joins it over loopback unicast,
// reads the Status, and runs commands to their results. Fails when no Status or no Result
// arrives within generous deadlines, which is what happens when the console announces
// XTypes type information (Cyclone 0.10 drops the endpoint) or the ports are wrong.
#include "tests/protocol/dds/fastdds/fastdds_console.hpp"
#include "tests/server/daemon/process.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

#include <csignal>
#include <filesystem>
#include <fstream>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

constexpr uint32_t kDomain = 191;
constexpr auto kDeadline = 60s;  // discovery and a first render on two busy cores

// config/server/sim.yaml with its relative paths made absolute, this test's domain, archive
// and server id, and a quarter-scale sensor (the test is about the wire, not the image).
fs::path write_config(const fs::path& dir) {
  const fs::path shipped = fs::path(STA_SOURCE_DIR) / "config/server/sim.yaml";
  YAML::Node y = YAML::LoadFile(shipped.string());
  const auto absolute = [&](YAML::Node n) { n = (shipped.parent_path() / n.as<std::string>()).lexically_normal().string(); };
  absolute(y["icd_dir"]);
  absolute(y["dds"]["config"]);
  absolute(y["camera"]["model"]);
  y["dds"]["domain"] = kDomain;
  y["archive_dir"] = (dir / "archive").string();
  y["server_id"] = "egsed-fastdds";
  y["camera"]["sim_scale"] = 0.25;
  const fs::path out = dir / "egsed.yaml";
  std::ofstream(out) << YAML::Dump(y) << "\n";
  return out;
}

class FastDdsConsole : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(STA_BINARY_DIR) / "test-scratch" / "fastdds-interop";
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    server_ = std::make_unique<Process>(std::vector<std::string>{"egsed", "--config", write_config(dir_).string()},
                                        (dir_ / "egsed.out").string(), (dir_ / "egsed.err").string());
    fastdds::ConsoleOptions o;
    o.domain = kDomain;
    o.console_id = console_id_;
    console_ = std::make_unique<fastdds::Console>(o);
  }
  void TearDown() override {
    console_.reset();
    if (server_ && server_->running()) {
      server_->signal(SIGTERM);
      server_->wait(10s);
    }
  }
  [[nodiscard]] std::string log() const { return "\n--- sta-egsed stderr:\n" + Process::slurp((dir_ / "egsed.err").string()); }

  // Runs one command to its result: accepted, and a result with the same id and no error.
  // Success is judged from the error and the payload rather than `outcome`, which sta.idl is
  // turning from a string into an enum: this test compiles against either.
  sta::dds::CommandResult run(const std::string& kind, const std::string& params = "{}") {
    const std::string id = console_->send(kind, params);
    const auto ack = console_->wait_ack(id, kDeadline);
    EXPECT_TRUE(ack.has_value()) << kind << ": no CommandAck for " << id << log();
    if (ack) {
      EXPECT_TRUE(ack->accepted()) << kind << " rejected: " << ack->reason();
    }
    const auto result = console_->wait_result(id, kDeadline);
    if (!result) {
      ADD_FAILURE() << kind << ": no CommandResult for " << id << log();
      return {};
    }
    EXPECT_EQ(result->kind(), kind);
    EXPECT_EQ(result->console_id(), console_id_);
    EXPECT_EQ(result->error(), "") << kind << log();
    return *result;
  }

  const std::string console_id_ = "fastdds-test-" + std::to_string(::getpid());
  fs::path dir_;
  std::unique_ptr<Process> server_;
  std::unique_ptr<fastdds::Console> console_;
};

TEST_F(FastDdsConsole, ReadsStatusAndRunsPingGetStatusAndAcquireToTheirResults) {
  // The Status is transient-local keep-last 1: a late joiner gets the current one.
  const auto st = console_->status.wait_for([](const sta::dds::Status& s) { return s.server_id() == "egsed-fastdds"; },
                                            kDeadline);
  ASSERT_TRUE(st.has_value()) << "no Status from the server over Fast DDS" << log();
  EXPECT_FALSE(st->config_digest().empty());
  EXPECT_FALSE(st->archive_dir().empty());
  ASSERT_TRUE(console_->wait_for_server(kDeadline)) << "the server's command reader never matched" << log();

  const auto ping = run("ping");
  ASSERT_FALSE(ping.command_id().empty());  // empty: no result (reported by run)
  const json pong = json::parse(ping.result_json());
  EXPECT_TRUE(pong.value("pong", false)) << ping.result_json();
  EXPECT_EQ(pong.value("server_id", ""), "egsed-fastdds");

  const auto status = run("get_status");
  ASSERT_FALSE(status.command_id().empty());
  EXPECT_TRUE(json::parse(status.result_json()).contains("state")) << status.result_json();

  const auto acquire = run("acquire", R"({"target": "bit_carousel"})");
  ASSERT_FALSE(acquire.archive_path().empty()) << acquire.error() << log();
  EXPECT_TRUE(fs::exists(acquire.archive_path())) << acquire.archive_path();

  // The acquired frame arrives as an Image (about 0.6 MB: Cyclone fragments it, Fast DDS
  // reassembles it), mono16 with the size its header announces.
  const auto image = console_->images.wait_for(
      [&](const sta::dds::Image& i) { return i.command_id() == acquire.command_id(); }, kDeadline);
  ASSERT_TRUE(image.has_value()) << "no Image over Fast DDS" << log();
  EXPECT_EQ(image->encoding(), "mono16");
  EXPECT_EQ(image->data().size(), size_t{image->width()} * image->height() * 2);
  EXPECT_GT(image->width(), 0u);

  // Telemetry (best effort, 20 Hz) and the log (transient-local) arrive too.
  EXPECT_TRUE(console_->telemetry.wait_for([](const sta::dds::Telemetry& t) { return t.server_id() == "egsed-fastdds"; },
                                           kDeadline))
      << "no Telemetry over Fast DDS";
  EXPECT_TRUE(console_->events.wait_for([](const sta::dds::Event& e) { return !e.text().empty(); }, kDeadline))
      << "no Event over Fast DDS";
}

}  // namespace
}  // namespace sta::test
