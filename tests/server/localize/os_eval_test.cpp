// sta-eval on OS container data: the Table 2 layout per viewpoint and per set (development
// seeds 1-99, held-out 1001+), the ratio to the published means, success, confident wrong,
// the success rate against the prior's error, the slot recall - every figure recomputed here
// from the captures' truth and the estimates.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <vector>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

const fs::path& os_far() {
  static const fs::path dir = test::sim_os_capture("os_localize_far_seed3", "far", 3);
  return dir;
}

using test::abs_errors;
using test::kComponents;
using test::nearest_rank_p95;

struct Expected {
  int n = 0, successes = 0, confident_wrong = 0;
  std::array<std::vector<double>, 8> errors;
};

// Table 2 means (../shared/icd/README.md): far, then close.
const std::map<std::string, std::array<double, 8>> kTable2 = {
    {"far", {0.234, 0.330, 6.557, 6.501, 2.835, 2.246, 0.173, 4.861}},
    {"close", {0.035, 0.089, 0.532, 1.263, 0.690, 0.775, 0.109, 1.164}}};

// One capture of the synthetic-result dataset: its seed and viewpoint, the prior's error
// (cm and deg, exact), the estimate's error (mm, deg) and sigmas, the status.
struct Case {
  std::string name;
  int seed;
  std::string viewpoint;
  double prior_level;
  std::string status;
  Eigen::Vector3d dt_mm, dr_deg;
  double sigma_t_mm, sigma_r_deg;
};

TEST(StaEvalOs, Table2PerSetRecomputedFromTruthOnGivenResults) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json")) << "sta-sim did not produce an OS capture";
  const std::vector<Case> cases = {
      {"d1", 5, "far", 0, "ok", {0.1, -0.2, 3.0}, {0.5, -1.0, 0.1}, 2.0, 1.0},
      {"d2", 6, "far", 5, "ok", {-0.3, 0.4, -6.0}, {1.5, 0.2, -0.3}, 2.0, 1.0},
      {"d3", 7, "far", 10, "failed", {}, {}, 0, 0},
      {"d4", 8, "close", 0, "ok", {0.01, 0.02, -0.3}, {0.2, -0.4, 0.05}, 0.5, 0.5},
      {"h1", 1005, "far", 15, "ok", {0.2, 0.1, 1.0}, {0.1, 0.1, 0.05}, 2.0, 1.0},
      {"h2", 1006, "far", 20, "ok", {20.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, 2.0, 1.0},  // 10 sigma: confident wrong
      {"x1", 300, "far", 5, "alarm", {1.0, 1.0, 1.0}, {1.0, 1.0, 1.0}, 2.0, 1.0},  // neither set
  };
  const fs::path ds = test::scratch_dir("os_eval_given");
  const Pose truth = test::truth_pose(os_far());
  const Eigen::Vector3d tdir = Eigen::Vector3d(1, -2, 2).normalized(), rdir = Eigen::Vector3d(-1, 1, 3).normalized();
  std::map<std::string, std::map<std::string, Expected>> expected;  // set -> viewpoint
  std::map<int, std::pair<int, int>> by_prior;                      // level -> (captures, successes)
  for (const auto& k : cases) {
    const fs::path d = ds / k.name;
    test::copy_capture_edited(os_far(), d, [&](json& m, const fs::path&) {
      m["truth"]["seed"] = k.seed;
      m["truth"]["viewpoint"] = k.viewpoint;
      const Pose prior = make_pose(Eigen::AngleAxisd(deg2rad(k.prior_level), rdir).toRotationMatrix() * truth.linear(),
                                   truth.translation() + 0.01 * k.prior_level * tdir);
      m["prior"]["T_cam_target"] = pose_to_json(prior);
    });
    LocalizationResult r;
    r.target = "os_container";
    r.status = k.status;
    if (k.status != "failed") r = test::result_off_truth("os_container", k.status, truth, k.dt_mm, k.dr_deg, k.sigma_t_mm, k.sigma_r_deg);
    else r.error = "synthetic failure";
    std::ofstream(d / "result.json") << result_to_json(r).dump(2);
    // The expectation, from the truth and the estimate as written.
    const std::string set = k.seed >= 1001 ? "held-out" : k.seed <= 99 ? "development" : "other";
    auto& e = expected[set][k.viewpoint];
    ++e.n;
    bool success = false;
    if (k.status == "ok") {
      const auto errs = abs_errors(*r.T_cam_target, test::truth_pose(d));
      double worst = 0;
      for (int i = 0; i < 3; ++i) worst = std::max({worst, errs[static_cast<size_t>(i)] / k.sigma_t_mm, errs[static_cast<size_t>(4 + i)] / k.sigma_r_deg});
      if (worst > 5) ++e.confident_wrong;
      else success = true;
      e.successes += success;
      for (size_t c = 0; c < 8; ++c) e.errors[c].push_back(errs[c]);
    }
    auto& b = by_prior[static_cast<int>(k.prior_level)];
    ++b.first;
    b.second += success;
  }
  const auto r = run("eval " + ds.string() + " --results --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 1) << "a confident wrong pose makes sta-eval exit 1\n" << r.out;
  const json j = read_json(ds / "eval" / "eval.json");
  EXPECT_EQ(j["target"], "os_container");
  EXPECT_EQ(j["source"], "result.json");
  EXPECT_EQ(j["dataset_set"], "mixed");
  EXPECT_EQ(j["dataset_counts"]["development"], 4);
  EXPECT_EQ(j["dataset_counts"]["held_out"], 2);
  EXPECT_EQ(j["dataset_counts"]["other"], 1);
  for (const auto& [set, views] : expected)
    for (const auto& [vp, e] : views) {
      SCOPED_TRACE(set + " / " + vp);
      ASSERT_TRUE(j["sets"].contains(set) && j["sets"][set].contains(vp)) << j["sets"].dump();
      const json& s = j["sets"][set][vp];
      EXPECT_EQ(s["captures"], e.n);
      EXPECT_EQ(s["confident_wrong"], e.confident_wrong);
      EXPECT_NEAR(s["success_rate"].get<double>(), static_cast<double>(e.successes) / e.n, 1e-12);
      for (size_t c = 0; c < 8; ++c) {
        if (e.errors[c].empty()) continue;
        double mean = 0;
        for (double x : e.errors[c]) mean += x / static_cast<double>(e.errors[c].size());
        EXPECT_NEAR(s["mean"][kComponents[c]].get<double>(), mean, 1e-9) << kComponents[c];
        EXPECT_NEAR(s["p95"][kComponents[c]].get<double>(), nearest_rank_p95(e.errors[c]), 1e-9) << kComponents[c];
      }
    }
  // The development far means over Table 2, as the report prints them (4 decimals).
  const auto& dev_far = expected["development"]["far"];
  double tz = 0;
  for (double x : dev_far.errors[2]) tz += x / static_cast<double>(dev_far.errors[2].size());
  const std::string md = r.out;
  EXPECT_NE(md.find("## Set: development"), std::string::npos) << md;
  EXPECT_NE(md.find("## Set: held-out"), std::string::npos) << md;
  EXPECT_NE(md.find("Published Table 2"), std::string::npos) << md;
  char cell[32];
  std::snprintf(cell, sizeof cell, "%.4f", tz / kTable2.at("far")[2]);
  EXPECT_NE(md.find(cell), std::string::npos) << "ratio " << cell << " not in the report\n" << md;
  // Success against the prior's error, per exact magnitude.
  ASSERT_EQ(j["success_vs_prior_error"].size(), by_prior.size());
  for (const auto& b : j["success_vs_prior_error"]) {
    const int level = b["prior_error_cm_deg"].get<int>();
    ASSERT_TRUE(by_prior.count(level)) << b.dump();
    EXPECT_EQ(b["captures"], by_prior[level].first) << level;
    EXPECT_EQ(b["successes"], by_prior[level].second) << level;
  }
  EXPECT_TRUE(fs::exists(ds / "eval" / "success_vs_prior_error.png"));
  EXPECT_TRUE(fs::exists(ds / "eval" / "error_vs_viewpoint.png"));
}

TEST(StaEvalOs, ADatasetOfTwoTargetsIsRefused) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  const fs::path bc = test::sim_far_capture("eval_sim_far_seed7");
  const fs::path ds = test::scratch_dir("os_eval_two_targets");
  test::copy_capture_edited(os_far(), ds / "os", [](json&, const fs::path&) {});
  test::copy_capture_edited(bc, ds / "bc", [](json&, const fs::path&) {});
  const auto r = run("eval " + ds.string() + " --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("one target at a time"), std::string::npos) << r.out;
}

TEST(StaEvalOs, ResultsModeNamesACaptureWithoutResult) {
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  const fs::path ds = test::scratch_dir("os_eval_no_result");
  test::copy_capture_edited(os_far(), ds / "a", [](json&, const fs::path&) {});
  const auto r = run("eval " + ds.string() + " --results --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 1) << r.out;
  const json j = read_json(ds / "eval" / "eval.json");
  ASSERT_EQ(j["unreadable"].size(), 1u);
  EXPECT_NE(j["unreadable"][0].get<std::string>().find("result.json"), std::string::npos) << j["unreadable"].dump();
}

// Localized by sta-eval itself: a development and a held-out far capture. The errors it
// tabulates are the estimates sta-localize writes, against the truth; the slot recall counts
// only measured centres.
TEST(StaEvalOs, TinyRenderedDatasetLocalizedAndRecomputed) {
  const fs::path held = test::sim_os_capture("os_eval_far_seed1004", "far", 1004);
  ASSERT_TRUE(fs::exists(os_far() / "capture.json"));
  ASSERT_TRUE(fs::exists(held / "capture.json"));
  const fs::path ds = test::scratch_dir("os_eval_rendered");
  test::copy_capture_edited(os_far(), ds / "dev", [](json&, const fs::path&) {});
  test::copy_capture_edited(held, ds / "held", [](json&, const fs::path&) {});
  const auto r = run("eval " + ds.string() + " -j 2 --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 0) << r.out;
  const json j = read_json(ds / "eval" / "eval.json");
  EXPECT_EQ(j["source"], "localized");
  for (const auto& [name, set] : {std::pair<std::string, std::string>{"dev", "development"}, {"held", "held-out"}}) {
    SCOPED_TRACE(name);
    ASSERT_EQ(run("localize " + (ds / name).string()).rc, 0);
    const json res = read_json(ds / name / "result.json");
    const auto errs = abs_errors(pose_from_json(res["T_cam_target"], "T_cam_target"), test::truth_pose(ds / name));
    ASSERT_TRUE(j["sets"].contains(set)) << j["sets"].dump();
    const json& s = j["sets"][set]["far"];
    EXPECT_EQ(s["captures"], 1);
    EXPECT_EQ(s["success_rate"], 1.0);
    for (size_t c = 0; c < 8; ++c) EXPECT_NEAR(s["mean"][kComponents[c]].get<double>(), errs[c], 1e-9) << kComponents[c];
    // Slot recall: the expected slots are counted and most are found with measured centres
    // (a floor, not a figure: the detector's recall is sta-eval's to report); every match is
    // checked against the truth (matches may include slots partly hidden, so they are not
    // bounded by the expected ones).
    const json* pc = nullptr;
    for (const auto& p : j["per_capture"])
      if (p["capture"] == name) pc = &p;
    ASSERT_NE(pc, nullptr);
    std::printf("%s: slots in view %d, detected %d, matched right %d\n", name.c_str(), (*pc)["slots_in_view"].get<int>(),
                (*pc)["slots_detected"].get<int>(), (*pc)["slots_matched"].get<int>());
    EXPECT_GT((*pc)["slots_in_view"].get<int>(), 10);
    EXPECT_GT((*pc)["slots_detected"].get<int>(), (*pc)["slots_in_view"].get<int>() / 2);
    EXPECT_LE((*pc)["slots_detected"].get<int>(), (*pc)["slots_in_view"].get<int>());
    EXPECT_EQ((*pc)["slots_matched_wrong"], 0);
    EXPECT_EQ((*pc)["slots_matched"].get<int>() + (*pc)["slots_matched_wrong"].get<int>(), res["diagnostics"]["inliers"].get<int>());
  }
  // The same results read back from result.json give the same tables.
  const auto rr = run("eval " + ds.string() + " --results --out " + (ds / "eval_results").string());
  EXPECT_EQ(rr.rc, 0) << rr.out;
  const json jr = read_json(ds / "eval_results" / "eval.json");
  for (const std::string set : {"development", "held-out"})
    for (const auto& c : kComponents)
      EXPECT_NEAR(jr["sets"][set]["far"]["mean"][c].get<double>(), j["sets"][set]["far"]["mean"][c].get<double>(), 1e-9) << set << " " << c;
}

}  // namespace
}  // namespace sta
