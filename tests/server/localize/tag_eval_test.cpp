// sta-eval on tag-board data: the table per target and viewpoint (mean and p95 of every
// component), success, confident wrong, the goal lines of issue 14, tag recall and corner
// error against the truth, accuracy against the viewing angle and the tags visible, the
// development / held-out split - recomputed here from the truth and the estimates given;
// and the same report on a tiny rendered set localized by sta-eval itself.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "server/localize/localize_capture.hpp"
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

using test::lid_close;

using test::abs_errors;
using test::kComponents;
using test::nearest_rank_p95;

// One capture of the synthetic-result dataset (copies of one rendered os_lid close capture
// with the labels, the truth pose and the result edited).
struct TagCase {
  std::string name;
  int seed;
  std::string viewpoint;
  bool tilted;             // truth.view_perturbation present: the steep set
  double board_tilt_deg;   // the truth pose turned about the board's x axis (viewing angle)
  int hidden_id;           // a layout tag the truth marks as occluded (-1: none)
  std::string status;
  Eigen::Vector3d dt_mm, dr_deg;
  double sigma_t_mm, sigma_r_deg;
};

TEST(StaEvalTag, TablesGoalsAndBinsRecomputedFromTruthOnGivenResults) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json")) << "sta-sim did not produce an os_lid capture";
  const std::vector<TagCase> cases = {
      {"c1", 1, "close", false, 0, -1, "ok", {0.01, -0.02, 0.03}, {0.005, -0.01, 0.002}, 0.02, 0.01},
      {"c2", 2, "close", false, 0, 2, "ok", {-0.03, 0.01, -0.05}, {0.01, 0.02, -0.004}, 0.02, 0.01},
      {"c3", 3, "close", false, 25, -1, "failed", {}, {}, 0, 0},
      {"f1", 4, "far", false, 0, -1, "ok", {0.1, 0.2, -0.6}, {0.05, -0.03, 0.01}, 0.2, 0.05},
      {"t1", 5, "close", true, 40, -1, "ok", {0.05, 0.05, 0.1}, {0.01, 0.01, 0.01}, 0.05, 0.02},
      {"h1", 1001, "close", false, 0, -1, "ok", {0.2, 0.0, 0.0}, {0.0, 0.0, 0.0}, 0.02, 0.01},  // 10 sigma: confident wrong
  };
  const fs::path ds = test::scratch_dir("tag_eval_given");
  const Pose rendered = test::truth_pose(lid_close());
  const TagBoardModel& lid = test::icd().os_lid;
  struct TagExpected {
    int n = 0, successes = 0, confident_wrong = 0;
    std::array<std::vector<double>, 8> errors;
  };
  std::map<std::string, TagExpected> expected;  // group
  std::map<std::string, double> angle;       // capture -> viewing angle
  for (const auto& k : cases) {
    const fs::path d = ds / k.name;
    const Pose truth = rendered * make_pose(Eigen::AngleAxisd(deg2rad(k.board_tilt_deg), Eigen::Vector3d::UnitX()).toRotationMatrix(),
                                            Eigen::Vector3d::Zero());
    test::copy_capture_edited(lid_close(), d, [&](json& m, const fs::path&) {
      json& t = m["truth"];
      t["seed"] = k.seed;
      t["viewpoint"] = k.viewpoint;
      t["T_cam_target"] = pose_to_json(truth);
      t.erase("tags");
      if (k.tilted) t["view_perturbation"] = {{"tilt_deg", k.board_tilt_deg}};
      if (k.hidden_id >= 0) t["tags"]["list"] = {{{"id", k.hidden_id}, {"role", "layout"}, {"unoccluded_corners", 2}}};
    });
    angle[k.name] = rad2deg(std::acos(-truth.linear().col(2).dot(truth.translation().normalized())));
    LocalizationResult r;
    r.target = "os_lid";
    r.status = k.status;
    if (k.status != "failed") {
      r = test::result_off_truth("os_lid", k.status, truth, k.dt_mm, k.dr_deg, k.sigma_t_mm, k.sigma_r_deg);
      // Every layout tag used, its corners 0.1 px right of the truth's projection, sigma
      // 0.05 px; one more detection ignored (another layout's id).
      json tags = json::array();
      for (const auto& tag : lid.tags) {
        const auto q = tag_corners_image(test::icd().camera, tag, truth);
        ASSERT_TRUE(q);
        json corners = json::array();
        for (const auto& p : *q) corners.push_back({p.x() + 0.1, p.y()});
        tags.push_back({{"id", tag.id}, {"used", true}, {"corners_px", corners}, {"corner_sigma_px", {0.05, 0.05, 0.05, 0.05}}});
      }
      tags.push_back({{"id", 11}, {"used", false}, {"ignored", "not in the layout"}, {"corners_px", json::array()}});
      r.diagnostics["tags"] = tags;
    } else {
      r.error = "synthetic failure";
    }
    std::ofstream(d / "result.json") << result_to_json(r).dump(2);
    const std::string group = "os_lid " + k.viewpoint + (k.tilted ? " tilted" : "");
    auto& e = expected[group];
    ++e.n;
    if (k.status == "ok") {
      const auto errs = abs_errors(*r.T_cam_target, truth);
      double worst = 0;
      for (int i = 0; i < 3; ++i)
        worst = std::max({worst, errs[static_cast<size_t>(i)] / k.sigma_t_mm, errs[static_cast<size_t>(4 + i)] / k.sigma_r_deg});
      if (worst > 5) ++e.confident_wrong;
      else ++e.successes;
      for (size_t c = 0; c < 8; ++c) e.errors[c].push_back(errs[c]);
    }
  }
  const auto r = run("eval " + ds.string() + " --results --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 1) << "a confident wrong pose makes sta-eval exit 1\n" << r.out;
  const json j = read_json(ds / "eval" / "eval.json");
  EXPECT_EQ(j["target"], "os_lid");
  EXPECT_EQ(j["dataset_counts"]["development"], 5);
  EXPECT_EQ(j["dataset_counts"]["held_out"], 1);
  const json& all = j["variants"]["tag corners as points"];
  ASSERT_EQ(all.size(), 3u) << all.dump();
  for (const auto& [group, e] : expected) {
    SCOPED_TRACE(group);
    ASSERT_TRUE(all.contains(group)) << all.dump();
    const json& s = all[group];
    EXPECT_EQ(s["captures"], e.n);
    EXPECT_EQ(s["confident_wrong"], e.confident_wrong);
    EXPECT_NEAR(s["success_rate"].get<double>(), static_cast<double>(e.successes) / e.n, 1e-12);
    for (size_t c = 0; c < 8; ++c) {
      double mean = 0;
      for (double x : e.errors[c]) mean += x / static_cast<double>(e.errors[c].size());
      EXPECT_NEAR(s["mean"][kComponents[c]].get<double>(), mean, 1e-9) << kComponents[c];
      EXPECT_NEAR(s["p95"][kComponents[c]].get<double>(), nearest_rank_p95(e.errors[c]), 1e-9) << kComponents[c];
    }
    // Corners: 0.1 px off everywhere, sigma 0.05 px: RMS 0.1 px, 0.1 / 0.05 / sqrt(2) per axis.
    EXPECT_NEAR(s["corner_error_rms_px"].get<double>(), 0.1, 1e-6);
    EXPECT_NEAR(s["corner_error_rms_vs_sigma"].get<double>(), 2.0 / std::sqrt(2.0), 1e-4);
  }
  // Tags visible: all four at the rendered close view, three where the truth hides tag 2;
  // used: every layout tag of a result with tags, the extra detection ignored.
  std::map<std::string, json> per;
  for (const auto& p : j["per_capture"]) per[p["capture"]] = p;
  EXPECT_EQ(per["c1"]["tags_visible"], 4);
  EXPECT_EQ(per["c1"]["tags_visible_used"], 4);
  EXPECT_EQ(per["c1"]["tags_ignored"], 1);
  EXPECT_EQ(per["c2"]["tags_visible"], 3);
  EXPECT_EQ(per["c2"]["tags_used"], 4);
  EXPECT_EQ(per["c3"]["tags_visible_used"], 0);                    // failed: nothing used
  EXPECT_EQ(per["c3"]["tags_missed"].size(), per["c3"]["tags_visible"].get<size_t>());
  for (const auto& [name, a] : angle) EXPECT_NEAR(per[name]["viewing_angle_deg"].get<double>(), a, 1e-9) << name;
  // The bins hold every capture once, by the truth's viewing angle and tags visible.
  int binned_a = 0, binned_t = 0;
  std::set<std::string> angle_bins;
  for (const auto& b : j["accuracy_vs_viewing_angle"]) {
    binned_a += b["summary"]["captures"].get<int>();
    angle_bins.insert(b["bin"]);
  }
  for (const auto& b : j["accuracy_vs_tags_visible"]) binned_t += b["summary"]["captures"].get<int>();
  EXPECT_EQ(binned_a, static_cast<int>(cases.size()));
  EXPECT_EQ(binned_t, static_cast<int>(cases.size()));
  for (const auto& [name, a] : angle) {
    const int lo = 10 * static_cast<int>(std::floor(a / 10));
    EXPECT_TRUE(angle_bins.count(std::to_string(lo) + "-" + std::to_string(lo + 10))) << name << " " << a;
  }
  // Goals: the nominal close group fails on the confident wrong held-out capture and the
  // failure; the tilted group is reported, not judged.
  EXPECT_FALSE(j["goals_met"].get<bool>());
  EXPECT_FALSE(j["goals"]["os_lid close"]["met"].get<bool>());
  EXPECT_FALSE(j["goals"]["os_lid close tilted"]["judged"].get<bool>());
  EXPECT_TRUE(j["goals"]["os_lid far"]["met"].get<bool>()) << j["goals"].dump();
  EXPECT_TRUE(j["set_goals"]["development"].contains("os_lid close"));
  const std::string md = r.out;
  for (const char* s : {"Goals (issue 14)", "NOT MET", "Accuracy against the viewing angle", "Accuracy against the layout tags visible",
                        "## Set: development", "## Set: held-out", "corner error vs truth"})
    EXPECT_NE(md.find(s), std::string::npos) << s << "\n" << md;
  for (const char* p : {"error_vs_viewpoint.png", "error_vs_sun_elevation.png", "error_vs_viewing_angle.png", "error_vs_tags_visible.png"})
    EXPECT_TRUE(fs::exists(ds / "eval" / p)) << p;
}

TEST(StaEvalTag, TinyRenderedSetOfBothBoardsIsLocalizedAndTabled) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json"));
  const fs::path lid_far = test::sim_tag_capture("tag_os_lid_far_seed2", "os_lid", "far", 2);
  const fs::path bench_far = test::sim_tag_capture("tag_workbench_far_seed1001", "workbench", "far", 1001);
  ASSERT_TRUE(fs::exists(lid_far / "capture.json"));
  ASSERT_TRUE(fs::exists(bench_far / "capture.json"));
  const fs::path ds = test::scratch_dir("tag_eval_rendered");
  test::copy_capture_edited(lid_close(), ds / "lid_close", [](json&, const fs::path&) {});
  test::copy_capture_edited(lid_far, ds / "lid_far", [](json&, const fs::path&) {});
  test::copy_capture_edited(bench_far, ds / "bench_far", [](json&, const fs::path&) {});
  const auto r = run("eval " + ds.string() + " --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 0) << r.out;
  const json j = read_json(ds / "eval" / "eval.json");
  EXPECT_EQ(j["target"], "os_lid, workbench");
  EXPECT_EQ(j["source"], "localized");
  EXPECT_EQ(j["dataset_counts"]["development"], 2);
  EXPECT_EQ(j["dataset_counts"]["held_out"], 1);
  const json& all = j["variants"]["tag corners as points"];
  for (const char* g : {"os_lid close", "os_lid far", "workbench far"}) {
    SCOPED_TRACE(g);
    ASSERT_TRUE(all.contains(g)) << all.dump();
    // The localizer's accuracy is tag_localize_test's business; here the table's content.
    EXPECT_EQ(all[g]["captures"], 1);
    EXPECT_TRUE(all[g].contains("success_rate"));
    EXPECT_EQ(all[g]["tags_visible"], 4);
    EXPECT_EQ(all[g]["tags_visible_used"], 4);
    EXPECT_EQ(all[g]["corners_compared"], 16);
    EXPECT_TRUE(std::isfinite(all[g]["corner_error_rms_px"].get<double>()));
    for (const auto& c : kComponents) EXPECT_TRUE(all[g]["p95"].contains(c)) << c;
    EXPECT_TRUE(j["goals"].contains(g));
  }
  EXPECT_TRUE(j["goals"]["os_lid close"].contains("translation_mean_mm"));
  EXPECT_FALSE(j["goals"]["os_lid far"].contains("translation_mean_mm"));  // the accuracy goal is the close viewpoints'
  EXPECT_FALSE(j["accuracy_vs_viewing_angle"].empty());
  EXPECT_FALSE(j["accuracy_vs_tags_visible"].empty());
  for (const char* p : {"error_vs_viewing_angle.png", "error_vs_tags_visible.png", "error_vs_viewpoint.png"})
    EXPECT_TRUE(fs::exists(ds / "eval" / p)) << p;
  // The table names each target and viewpoint; the sets are reported apart.
  for (const char* s : {"| os_lid close |", "| workbench far |", "## Set: held-out", "Tag boards (os_lid, workbench)"})
    EXPECT_NE(r.out.find(s), std::string::npos) << s << "\n" << r.out;
}

TEST(StaEvalTag, VariantsAreRefusedForTagBoards) {
  ASSERT_TRUE(fs::exists(lid_close() / "capture.json"));
  const fs::path ds = test::scratch_dir("tag_eval_variants");
  test::copy_capture_edited(lid_close(), ds / "a", [](json&, const fs::path&) {});
  const auto r = run("eval " + ds.string() + " --variants --out " + (ds / "eval").string());
  EXPECT_EQ(r.rc, 2) << r.out;
  EXPECT_NE(r.out.find("tag corners are points"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace sta
