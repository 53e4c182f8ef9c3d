// The `sta sim-gige` command line: bad arguments are named and exit with status 2 before
// anything is served (no device is opened, so no GigE lock is needed).
#include "tests/server/daemon/process.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace sta {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

TEST(SimGigeCli, BadArgumentsAreNamedAndExitWithStatusTwo) {
  const fs::path dir = fs::temp_directory_path() / ("sta-sim-gige-cli-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  auto run = [&](std::vector<std::string> args) {
    test::Process p(args, (dir / "out").string(), (dir / "err").string());
    const int rc = p.wait(30s);
    return std::make_pair(rc, p.err());
  };
  auto [rc1, err1] = run({"sim-gige", "--arm-socket", (dir / "none.sock").string(), "--target", "moon_base"});
  EXPECT_EQ(rc1, 2);
  EXPECT_NE(err1.find("unknown target 'moon_base'"), std::string::npos) << err1;
  auto [rc2, err2] = run({"sim-gige", "--arm-socket", (dir / "none.sock").string(), "--scale", "1.5"});
  EXPECT_EQ(rc2, 2);
  EXPECT_NE(err2.find("--scale"), std::string::npos) << err2;
  auto [rc3, err3] = run({"sim-gige", "--arm-socket", (dir / "none.sock").string(), "--scale", "0.1"});
  EXPECT_EQ(rc3, 2);
  EXPECT_NE(err3.find("none.sock"), std::string::npos) << "an absent arm simulator must be named: " << err3;
  auto [rc4, err4] = run({"sim-gige", "--arm-socket", (dir / "none.sock").string(), "--sun", "north"});
  EXPECT_EQ(rc4, 2);
  EXPECT_NE(err4.find("--sun 'north'"), std::string::npos) << err4;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace sta
