// sta-eval through the sta binary on copies of one simulated far capture: it names the
// dataset's set (development or held-out) from the seeds in the truth, reports the error
// against the reported covariance, and, when the capture's camera file is off from the
// camera that rendered it, the covariance it reads from that file's stated calibration
// uncertainty covers the error (issue 11).
#include "protocol/capture/capture_format.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "tests/server/localize/sta_cli.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fstream>
#include <functional>
#include <sstream>

namespace sta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

using test::read_json;
using test::run;

const fs::path& sim_capture() {
  static const fs::path dir = test::sim_far_capture("eval_sim_far_seed7");
  return dir;
}

// dataset/<name> copied from the simulated capture, its manifest and folder edited by `edit`.
void add_copy(const fs::path& dataset, const std::string& name, const std::function<void(json&, const fs::path&)>& edit) {
  test::copy_capture_edited(sim_capture(), dataset / name, edit);
}

auto with_seed(std::uint64_t seed) {
  return [seed](json& m, const fs::path&) { m["truth"]["seed"] = seed; };
}

TEST(StaEval, NamesTheDatasetSetFromTheSeeds) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json")) << "sta-sim did not produce a capture";
  const fs::path dev = test::scratch_dir("eval_dev"), held = test::scratch_dir("eval_held"), mixed = test::scratch_dir("eval_mixed");
  add_copy(dev, "a", with_seed(200));
  add_copy(held, "a", with_seed(900));
  add_copy(mixed, "a", with_seed(200));
  add_copy(mixed, "b", with_seed(950));
  for (const auto& [dir, set] : {std::pair{dev, "development"}, {held, "held-out"}, {mixed, "mixed"}}) {
    const auto r = run("eval " + dir.string() + " --out " + (dir / "eval").string());
    EXPECT_EQ(r.rc, 0) << r.out;
    EXPECT_NE(r.out.find(std::string("Dataset set: **") + set + "**"), std::string::npos) << r.out;
    const json j = read_json(dir / "eval" / "eval.json");
    EXPECT_EQ(j["dataset_set"], set);
    // Error against the reported covariance, per capture and per viewpoint.
    const json& pc = j["per_capture"][0];
    ASSERT_TRUE(pc.contains("mahalanobis")) << pc.dump();
    EXPECT_LT(pc["mahalanobis"]["pose"].get<double>(), 5.0);
    EXPECT_TRUE(j["variants"].begin()->contains("far"));
    EXPECT_NE(r.out.find("d translation mean / p95 / max"), std::string::npos) << r.out;
  }
}

// The capture's camera file written with the principal point 1 px and the focal length 1.2 px
// off the camera that rendered it (about the ICD's stated 1 sigma): the pose moves sideways
// by about z/f, and the reported covariance says so - unless the file states no uncertainty.
TEST(StaEval, CalibrationUncertaintyInTheCameraFileCoversACameraThatIsOff) {
  ASSERT_TRUE(fs::exists(sim_capture() / "capture.json")) << "sta-sim did not produce a capture";
  auto off_camera = [](bool state_uncertainty) {
    return [state_uncertainty](json& m, const fs::path& d) {
      const fs::path cam_file = d / m["camera_file"].get<std::string>();
      CameraModel c = load_camera_model(cam_file);
      c.cx += 1.0;
      c.fx += 1.2;
      c.fy += 1.2;
      if (!state_uncertainty) c.calibration_sigma = {};
      std::ofstream(cam_file) << camera_model_to_json(c).dump(2);
    };
  };
  const fs::path stated = test::scratch_dir("eval_calib_stated"), exact = test::scratch_dir("eval_calib_exact");
  add_copy(stated, "a", off_camera(true));
  add_copy(exact, "a", off_camera(false));
  const auto rs = run("eval " + stated.string() + " --out " + (stated / "eval").string());
  const auto re = run("eval " + exact.string() + " --out " + (exact / "eval").string());
  const json js = read_json(stated / "eval" / "eval.json")["per_capture"][0];
  const json je = read_json(exact / "eval" / "eval.json")["per_capture"][0];
  ASSERT_EQ(js["status"], "ok") << rs.out;
  ASSERT_EQ(je["status"], "ok") << re.out;
  const double tx = std::abs(js["trans_err_mm"][0].get<double>());
  EXPECT_GT(tx, 0.15) << "1 px of principal point at 0.8 m should move the pose about 0.3 mm sideways";
  EXPECT_LT(js["mahalanobis"]["translation"].get<double>(), 4.0) << js.dump();
  EXPECT_EQ(rs.rc, 0) << rs.out;  // no confident wrong pose
  // The same error with a camera file that claims to be exact: far outside its covariance.
  EXPECT_GT(je["mahalanobis"]["translation"].get<double>(), 10.0) << je.dump();
}

}  // namespace
}  // namespace sta
