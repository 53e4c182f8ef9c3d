// `sta archive verify`'s checks, one damage at a time on an archive the server's own Archive
// wrote: each is found and named, and an undamaged archive is whole.
#include "server/daemon/archive.hpp"
#include "server/daemon/archive_verify.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <sys/resource.h>

#include <algorithm>
#include <csignal>
#include <fstream>

namespace sta::daemon {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

CaptureToArchive capture(const std::string& id) {
  CaptureToArchive c;
  c.target = "bit_carousel";
  c.label = "far";
  c.command_id = id;
  c.camera = sta::test::icd().camera;
  cv::Mat f(48, 64, CV_16UC1);
  cv::randu(f, 0, 4096);
  c.frames = {{f, 100.0}, {f * 2, 200.0}};
  c.T_base_flange = Pose::Identity();
  return c;
}

// Two whole captures and the commands that made them.
struct Fixture {
  fs::path dir;
  std::vector<fs::path> captures;
  explicit Fixture(const std::string& name) : dir(sta::test::scratch_dir("verify-" + name) / "archive") {
    Archive a(dir);
    for (const std::string id : {"v:1", "v:2"}) {
      captures.push_back(a.commit(a.begin(capture(id)), std::nullopt, cv::Mat()));
      append_file_synced(dir / "commands.jsonl",
                         json{{"ack", {{"command_id", id}, {"accepted", true}}}}.dump() + "\n" +
                             json{{"result", {{"command_id", id}, {"outcome", "succeeded"}, {"archive_path", captures.back().string()}}}}
                                 .dump() +
                             "\n");
    }
  }
  [[nodiscard]] std::string problems() const {
    std::string all;
    for (const auto& p : verify_archive(dir).problems) all += p + "\n";
    return all;
  }
};

TEST(ArchiveVerify, AWholeArchiveIsWholeAndEveryFileIsChecked) {
  Fixture f("whole");
  const auto r = verify_archive(f.dir);
  EXPECT_TRUE(r.whole()) << f.problems();
  EXPECT_EQ(r.captures, 2);
  EXPECT_EQ(r.files, 6);  // camera.yaml and two frames each
  EXPECT_EQ(r.index_lines, 2);
  EXPECT_EQ(r.command_lines, 4);
}

TEST(ArchiveVerify, AFrameChangedTruncatedOrGoneIsNamed) {
  Fixture f("frames");
  const fs::path a = f.captures[0], b = f.captures[1];
  {
    std::fstream io(a / "v0_f0.png", std::ios::in | std::ios::out | std::ios::binary);
    io.seekp(100);
    io.put('\x5a');
  }
  fs::resize_file(b / "v0_f1.png", fs::file_size(b / "v0_f1.png") - 10);
  const std::string p = f.problems();
  EXPECT_NE(p.find(a.filename().string() + ": v0_f0.png: CRC-32"), std::string::npos) << p;
  EXPECT_NE(p.find(b.filename().string() + ": v0_f1.png: " + std::to_string(fs::file_size(b / "v0_f1.png")) + " bytes, the manifest states"),
            std::string::npos)
      << p;
  fs::remove(a / "v0_f1.png");
  EXPECT_NE(f.problems().find(a.filename().string() + ": not a readable capture"), std::string::npos) << f.problems();
}

TEST(ArchiveVerify, IndexAndFoldersMustNameTheSameCapturesOnce) {
  Fixture f("index");
  fs::create_directories(f.dir / ".tmp-20260101T000000Z-00009-bit_carousel-far");
  const std::string line0 = [&] {
    std::ifstream in(f.dir / "index.jsonl");
    std::string l;
    std::getline(in, l);
    return l;
  }();
  std::ofstream(f.dir / "index.jsonl") << line0 << "\n" << line0 << "\n{\"capture\": \"gone\"}\n{\"capture\": 5}\n";
  const std::string p = f.problems();
  EXPECT_NE(p.find("temporary folder of an interrupted capture"), std::string::npos) << p;
  EXPECT_NE(p.find("index.jsonl line 2: capture " + f.captures[0].filename().string() + " indexed a second time"), std::string::npos) << p;
  EXPECT_NE(p.find("index.jsonl line 3: capture gone has no folder"), std::string::npos) << p;
  EXPECT_NE(p.find("index.jsonl line 4: not an index record"), std::string::npos) << p;
  EXPECT_NE(p.find(f.captures[1].filename().string() + ": capture folder not in index.jsonl"), std::string::npos) << p;
}

TEST(ArchiveVerify, CommandRecordsMustBeWholeAnsweredOnceAndTheirCapturesPresent) {
  Fixture f("commands");
  append_file_synced(f.dir / "commands.jsonl",
                     json{{"result", {{"command_id", "v:1"}, {"outcome", "failed"}}}}.dump() + "\n" +
                         json{{"result", {{"command_id", "v:3"}, {"outcome", "failed"}}}}.dump() + "\n" +
                         json{{"ack", {{"command_id", "v:4"}, {"accepted", true}}}}.dump() + "\n" +
                         json{{"result", {{"command_id", "v:4"}, {"outcome", "succeeded"}, {"archive_path", "/x/archive/nowhere"}}}}.dump() +
                         "\n{\"ack\": {\"comm\n");
  std::string p = f.problems();
  EXPECT_NE(p.find("commands.jsonl line 5: v:1 answered a second time"), std::string::npos) << p;
  EXPECT_NE(p.find("commands.jsonl line 8: v:4 succeeded with capture nowhere, which is not in the archive"), std::string::npos) << p;
  EXPECT_NE(p.find("commands.jsonl line 9: not a whole ack or result record"), std::string::npos) << p;
  const auto notes = verify_archive(f.dir).notes;
  EXPECT_TRUE(std::any_of(notes.begin(), notes.end(), [](const std::string& n) { return n.find("result of v:3 without its ack") != std::string::npos; }));
  // A torn line the server has quarantined (it stays in the file) is a note, not a problem.
  append_file_synced(f.dir / "commands.quarantine.jsonl", json{{"line", 9}, {"text", "{\"ack\": {\"comm"}}.dump() + "\n");
  p = f.problems();
  EXPECT_EQ(p.find("line 9"), std::string::npos) << p;
}

TEST(ArchiveVerify, NotAFolderIsAnError) {
  EXPECT_THROW(verify_archive("/no/such/archive"), std::runtime_error);
}

// A failed append (a full disk) is cut back: no torn line for the next one to join.
TEST(ArchiveVerify, AFailedAppendLeavesTheFileAsItWas) {
  const auto dir = sta::test::scratch_dir("verify-append");
  const fs::path file = dir / "commands.jsonl";
  append_file_synced(file, "{\"ack\": {}}\n");
  const auto size = fs::file_size(file);
  struct rlimit old {};
  getrlimit(RLIMIT_FSIZE, &old);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  struct rlimit small = old;
  small.rlim_cur = size + 8;
  setrlimit(RLIMIT_FSIZE, &small);
  EXPECT_ANY_THROW(append_file_synced(file, std::string(100, 'x') + "\n"));
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  EXPECT_EQ(fs::file_size(file), size);
}

}  // namespace
}  // namespace sta::daemon
