// Replays every committed corpus input (tests/fuzz/corpus/<target>/: the seeds and every
// reproducer of a fixed finding) through its fuzz target in the normal build, so that each is
// checked in every test run, not only when the fuzzers run (scripts/fuzz.sh).
#include "tests/fuzz/targets.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <vector>

namespace sta::fuzz {
namespace {

namespace fs = std::filesystem;

class FuzzCorpusReplay : public testing::TestWithParam<NamedTarget> {};

TEST_P(FuzzCorpusReplay, EveryCommittedInputIsAcceptedOrRejectedClearly) {
  const fs::path dir = fs::path(STA_SOURCE_DIR) / "tests/fuzz/corpus" / GetParam().name;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 3u) << dir << ": a corpus needs valid and near-valid seeds";
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    const std::vector<uint8_t> bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    EXPECT_NO_THROW(GetParam().run(bytes.data(), bytes.size())) << f;
  }
  RecordProperty("inputs", static_cast<int>(files.size()));
}

INSTANTIATE_TEST_SUITE_P(Targets, FuzzCorpusReplay, testing::ValuesIn(kTargets),
                         [](const testing::TestParamInfo<NamedTarget>& i) { return std::string(i.param.name); });

}  // namespace
}  // namespace sta::fuzz
