// The project ships its own copy of the ICD (config/icd); it must match the customer's
// folder (../shared/icd) byte for byte whenever that folder exists.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>

namespace {

namespace fs = std::filesystem;

std::set<std::string> files_under(const fs::path& root) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file()) out.insert(fs::relative(e.path(), root).string());
  return out;
}

std::string bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TEST(IcdCopy, ShippedCopyMatchesSharedIcd) {
  const fs::path shared = STA_SHARED_ICD_DIR;
  const fs::path ours = STA_TEST_ICD_DIR;
  if (!fs::is_directory(shared)) GTEST_SKIP() << "no ../shared/icd beside this checkout: nothing to compare against";
  const auto theirs = files_under(shared);
  const auto mine = files_under(ours);
  EXPECT_EQ(mine, theirs) << "config/icd and ../shared/icd hold different file lists";
  for (const auto& f : theirs) {
    if (!mine.count(f)) continue;
    EXPECT_EQ(bytes(ours / f), bytes(shared / f)) << "config/icd/" << f << " differs from ../shared/icd/" << f;
  }
}

}  // namespace
