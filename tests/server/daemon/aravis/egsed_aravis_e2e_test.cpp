// sta-egsed through the bench camera driver, end to end: `sta arm-sim` (the arm over its CAN
// protocol), `sta sim-gige` (a GigE Vision device on 127.0.0.1 rendering the world from the
// arm's pose) and `sta egsed` (camera backend aravis:127.0.0.1, so every frame goes through
// AravisCamera) run as separate processes; the consoles send commands over DDS on the
// loopback configuration. The daemon has no ground truth on this backend (only the simulator
// knows where the target is), so the test computes it from the same world sim-gige builds
// (gige::make_gige_world on the same request) and the flange pose the arm reported.
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "simulators/gige/gige_world.hpp"
#include "tests/server/daemon/aravis/aravis_bench.hpp"
#include "tests/server/daemon/stage_truth.hpp"
#include "tests/support/wait.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <set>

namespace sta::test {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace std::chrono_literals;

std::array<double, 16> pose_numbers(const json& j) {
  std::array<double, 16> a{};
  for (size_t r = 0; r < 4; ++r)
    for (size_t c = 0; c < 4; ++c) a[r * 4 + c] = j.at(r).at(c).get<double>();
  return a;
}

// One localization (a stage of the approach) against the simulator's truth and the archive:
// the truth is where sim-gige's world puts the target, seen from the camera at the flange pose
// the arm reported for this view (noise-free telemetry: the pose sim-gige rendered from).
struct StageErrors {
  double translation_mm = NAN, rotation_deg = NAN, glove_mm = NAN, prior_mm = NAN;
};

// Regression guards, about 2.5x the worst of 9 runs (the frames' noise depends on how many the
// exposure search takes, so runs differ): measured far 0.0034-0.0067 mm 0.0002-0.0018 deg,
// intermediate 0.0002-0.0017 mm 0.0002-0.0015 deg, close 0.0004-0.0010 mm 0.0004-0.0013 deg,
// glove at most 0.0019 mm. A threefold loss of accuracy fails.
struct StageBound {
  double translation_mm, rotation_deg;
};
const std::map<std::string, StageBound> kStageBounds = {
    {"far", {0.017, 0.0045}}, {"intermediate", {0.0042, 0.0039}}, {"close", {0.0026, 0.0033}}};
constexpr double kGloveBoundMm = 0.0048;
StageErrors check_stage(const json& stage, const gige::GigeWorld& world, const fs::path& archive) {
  StageErrors out;
  const std::string vp = stage.value("viewpoint", "?");
  SCOPED_TRACE(vp);
  if (stage["result"].value("status", "") != "ok") {
    ADD_FAILURE() << stage.dump(2);
    return out;
  }
  EXPECT_FALSE(stage.contains("truth")) << "the daemon has no truth on the aravis backend";
  if (!kStageBounds.count(vp)) {
    ADD_FAILURE() << "unexpected viewpoint " << vp;
    return out;
  }
  const StageBound bound = kStageBounds.at(vp);
  const StageTruth graded = grade_stage(stage, world.T_flange_cam, world.T_base_scene);
  const Pose& truth_T_cam_target = graded.T_cam_target;
  out.translation_mm = graded.translation_mm;
  out.rotation_deg = graded.rotation_deg;
  EXPECT_LT(out.translation_mm, bound.translation_mm) << "estimate " << stage["result"]["T_cam_target"].dump();
  EXPECT_LT(out.rotation_deg, bound.rotation_deg);
  const PoseError eb = pose_error(pose_from_json(stage["T_base_target_est"], "T_base_target_est"), world.T_base_scene);
  std::printf("%s T_base_target error %.5f mm\n", vp.c_str(), eb.translation_m.norm() * 1000.0);
  EXPECT_LT(eb.translation_m.norm() * 1000.0, bound.translation_mm);  // the same error, in the base frame
  if (!stage["result"].contains("glove_offset_mm")) {
    ADD_FAILURE() << "no glove offset: " << stage["result"].dump(2);
  } else {
    const Eigen::Vector2d glove(stage["result"]["glove_offset_mm"][0].get<double>(),
                                stage["result"]["glove_offset_mm"][1].get<double>());
    out.glove_mm = (glove - world.spec.glove_offset_m * 1000.0).norm();
    EXPECT_LT(out.glove_mm, kGloveBoundMm) << "glove " << glove.transpose();
  }

  // The capture: whole, in this archive, at the ICD resolution, with the pose and no truth.
  const std::string capture_path = stage.value("capture", "");
  if (!fs::is_directory(capture_path)) {
    ADD_FAILURE() << "no capture folder '" << capture_path << "'";
    return out;
  }
  EXPECT_EQ(fs::path(capture_path).parent_path(), archive);
  const Capture capture = read_capture(capture_path);
  EXPECT_EQ(capture.camera.width, 2448);
  EXPECT_EQ(capture.camera.height, 2048);
  if (capture.manifest.views.size() != 1u) {
    ADD_FAILURE() << capture.manifest.views.size() << " views";
    return out;
  }
  const CaptureView& view = capture.manifest.views[0];
  EXPECT_GE(view.frames.size(), 2u) << "an HDR bracket";
  const cv::Mat frame = cv::imread((fs::path(capture_path) / view.frames.back().file).string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(frame.type(), CV_16UC1);
  EXPECT_EQ(frame.size(), cv::Size(2448, 2048));
  EXPECT_TRUE(view.T_base_flange && pose_numbers(pose_to_json(*view.T_base_flange)) == pose_numbers(stage["T_base_flange"]));
  EXPECT_TRUE(capture.manifest.truth.is_null() || capture.manifest.truth.empty()) << capture.manifest.truth.dump();
  if (capture.manifest.prior_T_cam_target)
    out.prior_mm = pose_error(*capture.manifest.prior_T_cam_target, truth_T_cam_target).translation_m.norm() * 1000.0;
  const json archived = json::parse(Process::slurp(capture_path + "/result.json"));
  EXPECT_EQ(pose_numbers(archived["T_cam_target"]), pose_numbers(stage["result"]["T_cam_target"]));
  return out;
}

// The progressive approach (far, intermediate, close; each estimate places the next
// viewpoint), every frame through AravisCamera at the ICD resolution: each stage within
// kStageBounds of the simulator's truth, the three captures archived whole and indexed,
// and sta-localize on the close capture reproduces the live result exactly.
TEST(EgsedAravis, ProgressiveApproachThroughAravisCameraMatchesTheSimulatorTruthAndIsArchived) {
  const auto t_start = std::chrono::steady_clock::now();
  AravisBench bench;
  bench.start();

  const auto t_approach = std::chrono::steady_clock::now();
  const auto run = bench.console({"send", "approach", "--target", "bit_carousel", "--timeout", "200"}, 240s);
  const double approach_s = seconds_since(t_approach);
  ASSERT_EQ(run.code, 0) << run.out << run.err << bench.logs();
  ASSERT_EQ(run.j.value("outcome", ""), "succeeded") << run.out;
  const json& stages = run.j["result"]["stages"];
  ASSERT_EQ(stages.size(), 3u) << run.out;

  const gige::GigeWorld world = gige::make_gige_world(aravis_world_request(bench.options()));
  std::vector<std::string> viewpoints, captures;
  std::vector<StageErrors> errors;
  for (const auto& stage : stages) {
    viewpoints.push_back(stage.value("viewpoint", ""));
    captures.push_back(stage.value("capture", ""));
    errors.push_back(check_stage(stage, world, bench.archive()));
  }
  EXPECT_EQ(viewpoints, (std::vector<std::string>{"far", "intermediate", "close"}));
  // The estimate is not the prior: the far view starts from the teach point, 16 mm and
  // 1.7 deg off the truth.
  EXPECT_GT(errors[0].prior_mm, 10.0);
  const PoseError final_error =
      pose_error(pose_from_json(run.j["result"]["T_base_target_est"], "T_base_target_est"), world.T_base_scene);
  std::printf("final T_base_target error %.5f mm\n", final_error.translation_m.norm() * 1000.0);
  EXPECT_LT(final_error.translation_m.norm() * 1000.0, kStageBounds.at("close").translation_mm);  // the close stage's

  // The archive: exactly these three captures, all indexed, nothing left half-written.
  EXPECT_EQ(run.j.value("archive_path", ""), captures[0] + ";" + captures[1] + ";" + captures[2]);
  std::set<std::string> folders, indexed, expected;
  for (const auto& c : captures) expected.insert(fs::path(c).filename().string());
  for (const auto& e : fs::directory_iterator(bench.archive()))
    if (e.is_directory()) folders.insert(e.path().filename().string());
  std::ifstream index(bench.archive() / "index.jsonl");
  for (std::string line; std::getline(index, line);) indexed.insert(json::parse(line)["capture"].get<std::string>());
  EXPECT_EQ(folders, expected);
  EXPECT_EQ(indexed, expected);

  // sta-localize on the archived close capture reproduces the live result exactly.
  const fs::path replay = bench.dir() / "replay.json";
  Process offline({"localize", captures[2], "--out", replay.string()}, (bench.dir() / "replay.out").string(),
                  (bench.dir() / "replay.err").string());
  ASSERT_EQ(offline.wait(120s), 0) << offline.err();
  const json replayed = json::parse(Process::slurp(replay.string()));
  const json archived = json::parse(Process::slurp(captures[2] + "/result.json"));
  EXPECT_EQ(replayed.value("status", ""), "ok");
  EXPECT_EQ(pose_numbers(replayed["T_cam_target"]), pose_numbers(archived["T_cam_target"]));
  EXPECT_EQ(replayed["glove_offset_mm"], archived["glove_offset_mm"]);

  // Both servers stop cleanly on SIGTERM.
  bench.egsed().signal(SIGTERM);
  EXPECT_EQ(bench.egsed().wait(20s), 0) << bench.logs();
  bench.gige().signal(SIGTERM);
  EXPECT_EQ(bench.gige().wait(20s), 0) << bench.logs();

  std::printf("aravis e2e: approach %.1f s command to result; test %.1f s\n", approach_s, seconds_since(t_start));
  for (size_t i = 0; i < stages.size() && i < errors.size(); ++i) {
    const auto& t = stages[i]["timing_ms"];
    std::printf("  %-12s error vs truth %.5f mm %.5f deg, glove %.5f mm; acquisition %.0f ms, preprocessing %.0f ms, "
                "localization %.0f ms\n",
                viewpoints[i].c_str(), errors[i].translation_mm, errors[i].rotation_deg, errors[i].glove_mm,
                t.value("acquisition", 0.0), t.value("preprocessing", 0.0), t.value("localization", 0.0));
  }
  std::printf("%s", bench.gige().out().c_str());
}

}  // namespace
}  // namespace sta::test
