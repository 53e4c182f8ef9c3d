// A campaign split into shards (sta sim dataset --shard I/N, sta eval --shard I/N) and merged
// (sta eval --merge) gives the very bytes of the unsharded run: each shard's captures are the
// whole dataset's captures, and the merged report (eval.json, eval.md, the plots, the
// outcomes) equals the unsharded report file for file. Timing is left out (--no-timing):
// shards run on unlike machines, and the time is the one column that is not a function of
// the captures.
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <map>
#include <set>

namespace sta {
namespace {

namespace fs = std::filesystem;
using test::run;

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Every file under dir (relative path -> bytes).
std::map<std::string, std::string> files(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).generic_string()] = slurp(e.path());
  return out;
}

std::set<std::string> capture_folders(const fs::path& dataset) {
  std::set<std::string> out;
  for (const auto& e : fs::directory_iterator(dataset))
    if (fs::exists(e.path() / "capture.json")) out.insert(e.path().filename().string());
  return out;
}

// Three far captures of the Bit Carousel under three suns: a campaign in miniature.
const std::string kCampaign = "sim dataset --target bit_carousel --viewpoints far --suns 3 --seeds 1 --seed 200 --supersample 1 -j 2";

// The whole campaign and its unsharded evaluation (campaign/, eval/) in test-scratch/NAME,
// made afresh (never a report of an older build). Each test its own NAME: CTest runs the
// cases of this binary in parallel processes.
fs::path whole_campaign(const std::string& name) {
  const fs::path dir = test::scratch_dir(name);
  const auto r = run(kCampaign + " --out " + (dir / "campaign").string());
  EXPECT_EQ(r.rc, 0) << r.out;
  const auto e = run("eval " + (dir / "campaign").string() + " --no-timing --out " + (dir / "eval").string());
  EXPECT_EQ(e.rc, 0) << e.out;
  return dir;
}

void expect_same_files(const fs::path& a, const fs::path& b) {
  const auto fa = files(a), fb = files(b);
  std::set<std::string> na, nb;
  for (const auto& [n, _] : fa) na.insert(n);
  for (const auto& [n, _] : fb) nb.insert(n);
  ASSERT_EQ(na, nb) << a << " vs " << b;
  for (const auto& [n, bytes] : fa) EXPECT_TRUE(bytes == fb.at(n)) << n << " differs between " << a << " and " << b;
}

TEST(StaEvalShards, ShardedDatasetAndEvaluationMergeToTheUnshardedBytes) {
  const fs::path d = test::scratch_dir("eval_shards");
  const fs::path whole = whole_campaign("eval_shards_whole") / "campaign", whole_eval = whole.parent_path() / "eval";
  const auto names = capture_folders(whole);
  ASSERT_EQ(names.size(), 3u);
  ASSERT_TRUE(fs::exists(whole_eval / "eval.md"));
  test::Run r;

  // sta sim dataset --shard: two machines' shares, each capture as the whole dataset has it.
  std::set<std::string> union_names;
  for (int i = 0; i < 2; ++i) {
    const fs::path part = d / ("s" + std::to_string(i)) / "campaign";
    r = run(kCampaign + " --shard " + std::to_string(i) + "/2 --out " + part.string());
    ASSERT_EQ(r.rc, 0) << r.out;
    for (const auto& n : capture_folders(part)) {
      EXPECT_TRUE(union_names.insert(n).second) << n << " in two shards";
      expect_same_files(part / n, whole / n);
    }
    const auto index = test::read_json(part / "index.json");
    EXPECT_EQ(index["shard"]["index"], i);
    EXPECT_EQ(index["shard"]["count"], 2);
    EXPECT_EQ(index["shard"]["cases"], 3);
  }
  EXPECT_EQ(union_names, names);

  // The unsharded evaluation, then the same campaign evaluated as shards and merged, both ways:
  // shards of the whole dataset (sta eval --shard) and the datasets made as shards.
  std::string merge_eval = "eval --merge", merge_datasets = "eval --merge";
  for (int i = 0; i < 2; ++i) {
    const fs::path e = d / ("e" + std::to_string(i));
    r = run("eval " + whole.string() + " --shard " + std::to_string(i) + "/2 --no-timing --out " + e.string());
    ASSERT_EQ(r.rc, 0) << r.out;
    merge_eval += " " + e.string();
    const fs::path part = d / ("s" + std::to_string(i));
    r = run("eval " + (part / "campaign").string() + " --no-timing --out " + (part / "eval").string());
    ASSERT_EQ(r.rc, 0) << r.out;
    merge_datasets += " " + (part / "eval").string();
  }
  r = run(merge_eval + " --out " + (d / "merged_eval").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  expect_same_files(d / "merged_eval", whole_eval);
  // The shard datasets have paths of their own: the merged report takes the whole one's name.
  r = run(merge_datasets + " --out " + (d / "merged_datasets").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("give --label NAME"), std::string::npos) << r.out;
  r = run(merge_datasets + " --label " + whole.string() + " --out " + (d / "merged_datasets").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  expect_same_files(d / "merged_datasets", whole_eval);
  std::printf("shard merge: 3 captures in 2 shards, both ways, byte-identical to the unsharded eval (%zu files)\n",
              files(whole_eval).size());
}

// The same campaign as a Slurm job array (scripts/campaign-array.sh, one task per shard) on a
// single-node Slurm started for the test (scripts/slurm-local.sh), merged: the unsharded bytes.
TEST(StaEvalShards, ASlurmJobArrayRunsTheCampaignAndMergesToTheUnshardedBytes) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root for the private network namespace of scripts/slurm-local.sh";
  for (const char* tool : {"slurmctld", "slurmd", "sbatch", "munged"})
    if (test::run_shell(std::string("which ") + tool).rc != 0)
      GTEST_SKIP() << tool << " not installed (scripts/install-deps.sh installs Slurm): the shard-merge test alone covers "
                   << "the campaign split";
  const fs::path d = test::scratch_dir("eval_shards_slurm");
  const fs::path whole = whole_campaign("eval_shards_slurm_whole");
  const std::string src = STA_SOURCE_DIR;
  const auto t0 = std::chrono::steady_clock::now();
  // The options of kCampaign after "sim dataset", each task adding its --shard and --out.
  const std::string sim_args = kCampaign.substr(std::string("sim dataset ").size());
  auto r = test::run_shell("env STA=" + test::kSta.string() + " bash " + src + "/scripts/slurm-local.sh sbatch --wait --array=0-1 -o " +
                 (d / "task-%a.log").string() + " " + src + "/scripts/campaign-array.sh " + d.string() + " " + sim_args);
  const double slurm_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(r.rc, 0) << r.out << slurp(d / "task-0.log") << slurp(d / "task-1.log");
  r = run("eval --merge " + (d / "eval-0").string() + " " + (d / "eval-1").string() + " --label " + (whole / "campaign").string() +
          " --out " + (d / "eval").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  expect_same_files(d / "eval", whole / "eval");
  std::printf("slurm: a 2-task job array on a single-node Slurm (started, run, stopped) in %.1f s; merged report "
              "byte-identical to the unsharded eval\n",
              slurm_s);
}

TEST(StaEvalShards, AnIncompleteOrOverlappingMergeAndABadShardAreRefusedByName) {
  const fs::path d = test::scratch_dir("eval_shards_bad");
  const fs::path whole = d / "campaign";
  auto r = run(kCampaign + " --shard 0/3 --out " + whole.string());  // one case: enough to evaluate
  ASSERT_EQ(r.rc, 0) << r.out;
  r = run("eval " + whole.string() + " --no-timing --out " + (d / "e0").string());
  ASSERT_EQ(r.rc, 0) << r.out;
  r = run("eval --merge " + (d / "e0").string() + " --out " + (d / "m").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("shard(s) 1/3, 2/3 missing"), std::string::npos) << r.out;
  r = run("eval --merge " + (d / "e0").string() + " " + (d / "e0").string() + " --out " + (d / "m").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("again"), std::string::npos) << r.out;
  r = run("eval " + whole.string() + " --shard 0/2 --out " + (d / "e1").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("already shard"), std::string::npos) << r.out;
  for (const std::string bad : {"2/2", "1", "1/-2", "a/b", "0/0"}) {
    r = run("eval " + whole.string() + " --shard " + bad);
    EXPECT_EQ(r.rc, 2) << bad << ": " << r.out;
    EXPECT_NE(r.out.find("--shard '" + bad + "'"), std::string::npos) << r.out;
    r = run(kCampaign + " --shard " + bad + " --out " + (d / "never").string());
    EXPECT_EQ(r.rc, 2) << bad << ": " << r.out;
    EXPECT_FALSE(fs::exists(d / "never"));
  }
  r = run(kCampaign + " --shard 5/7 --out " + (d / "empty").string());  // 3 cases: shard 5 of 7 has none
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("this shard has none"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace sta
