// Shared by the tests that drive the sta binary (sta-sim, sta-localize, sta-eval): run a
// tool, read a JSON file, render one simulated far capture once per test binary.
#pragma once

#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

namespace sta::test {

inline const std::filesystem::path kSta = std::filesystem::path(STA_BINARY_DIR) / "server" / "sta";

struct Run {
  int rc = -1;
  std::string out;  // stdout and stderr together
};

// A shell command line (bounded at 600 s), its stdout and stderr together.
inline Run run_shell(const std::string& command) {
  const std::string cmd = "timeout 600 " + command + " 2>&1";
  Run r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (size_t n = fread(buf, 1, sizeof buf, p)) r.out.append(buf, n);
  const int st = pclose(p);
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

inline Run run(const std::string& args) { return run_shell("timeout 300 " + kSta.string() + " " + args); }

inline nlohmann::json read_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return nlohmann::json::parse(ss.str());
}

// A simulated far capture (seed 7, sun 20,40) in test-scratch/NAME, rendered when absent
// (the simulator writes a capture folder atomically, so a folder that exists is complete).
inline std::filesystem::path sim_far_capture(const std::string& name) {
  const std::filesystem::path d = std::filesystem::path(STA_BINARY_DIR) / "test-scratch" / name;
  if (!std::filesystem::exists(d / "capture.json")) {
    std::filesystem::create_directories(d.parent_path());
    run("sim capture --target bit_carousel --viewpoint far --seed 7 --sun 20,40 --supersample 3 --threads 2 --out " + d.string());
  }
  return d;
}

// A simulated OS container capture (sun 20,40) in test-scratch/NAME, rendered when absent:
// the held tube in front of the face, a drawn occupancy and served slot, the prior off by up
// to the ICD bound at far.
inline std::filesystem::path sim_os_capture(const std::string& name, const std::string& viewpoint, int seed) {
  const std::filesystem::path d = std::filesystem::path(STA_BINARY_DIR) / "test-scratch" / name;
  if (!std::filesystem::exists(d / "capture.json")) {
    std::filesystem::create_directories(d.parent_path());
    run("sim capture --target os_container --viewpoint " + viewpoint + " --seed " + std::to_string(seed) +
        " --sun 20,40 --supersample 3 --threads 2 --out " + d.string());
  }
  return d;
}

// A simulated tag-board capture (os_lid or workbench, sun 60,40) in test-scratch/NAME,
// rendered when absent. The binaries that share one NAME share its rendering. The default
// supersampling (8): at 3 the tags' edges alias enough to move their corners ~0.8 px.
// The sun stands 60 deg to the side so that the arm's wrist shadow (at 20,40 it cuts the
// lid's tag 3, which libapriltag then misses) stays off the board: these tests expect every
// layout tag; shadows across tags are the datasets' job (scripts/tag-dataset.sh).
inline std::filesystem::path sim_tag_capture(const std::string& name, const std::string& target, const std::string& viewpoint,
                                             int seed) {
  const std::filesystem::path d = std::filesystem::path(STA_BINARY_DIR) / "test-scratch" / name;
  if (!std::filesystem::exists(d / "capture.json")) {
    std::filesystem::create_directories(d.parent_path());
    run("sim capture --target " + target + " --viewpoint " + viewpoint + " --seed " + std::to_string(seed) +
        " --sun 60,40 --threads 2 --out " + d.string());
  }
  return d;
}

// The os_lid close capture (seed 1) the tag localize and eval tests share, rendered once.
inline const std::filesystem::path& lid_close() {
  static const std::filesystem::path dir = sim_tag_capture("tag_os_lid_close_seed1", "os_lid", "close", 1);
  return dir;
}

// The error components sta-eval tables, in its order and with its names: |error| in mm and
// deg from an estimate and the truth (ICD definitions), and the nearest-rank 95th percentile.
inline const std::array<std::string, 8> kComponents = {"Trans X [mm]", "Trans Y [mm]", "Trans Z [mm]", "Trans Mag [mm]",
                                                       "Rot X [deg]",  "Rot Y [deg]",  "Rot Z [deg]",  "Rot Mag [deg]"};
inline std::array<double, 8> abs_errors(const Pose& est, const Pose& truth) {
  const PoseError e = pose_error(est, truth);
  const Eigen::Vector3d t = e.translation_m * 1000.0, r = e.rotation_rad * 180.0 / M_PI;
  return {std::abs(t.x()), std::abs(t.y()), std::abs(t.z()), t.norm(), std::abs(r.x()), std::abs(r.y()), std::abs(r.z()), r.norm()};
}
inline double nearest_rank_p95(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1];
}

// A result of `status` whose pose is `truth` moved by dt_mm and turned by the rotation vector
// dr_deg, with a diagonal covariance of these sigmas and a CRB half of them: the estimates
// sta-eval --results is checked on.
inline LocalizationResult result_off_truth(const std::string& target, const std::string& status, const Pose& truth,
                                           const Eigen::Vector3d& dt_mm, const Eigen::Vector3d& dr_deg, double sigma_t_mm,
                                           double sigma_r_deg) {
  LocalizationResult r;
  r.target = target;
  r.status = status;
  const Eigen::Vector3d rv = dr_deg * M_PI / 180.0;
  const Eigen::Matrix3d dR = rv.norm() > 0 ? Eigen::AngleAxisd(rv.norm(), rv.normalized()).toRotationMatrix() : Eigen::Matrix3d::Identity();
  r.T_cam_target = make_pose(dR * truth.linear(), truth.translation() + dt_mm / 1000.0);
  Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Zero();
  for (int i = 0; i < 3; ++i) {
    C(i, i) = std::pow(deg2rad(sigma_r_deg), 2);
    C(3 + i, 3 + i) = std::pow(sigma_t_mm / 1000.0, 2);
  }
  r.covariance_6x6 = C;
  const double sr = deg2rad(sigma_r_deg) / 2, st = sigma_t_mm / 2000.0;
  r.diagnostics["crb_sigma_rotvec_rad_t_m"] = {sr, sr, sr, st, st, st};
  return r;
}

// The truth pose of a capture folder (truth.T_cam_target).
inline Pose truth_pose(const std::filesystem::path& dir) {
  return pose_from_json(read_json(dir / "capture.json")["truth"]["T_cam_target"], "truth.T_cam_target");
}

// The files of capture `from` (without its result.json) copied into `to`, then its manifest
// edited by `edit` (which may also change the copied folder) and written back.
inline void copy_capture_edited(const std::filesystem::path& from, const std::filesystem::path& to,
                                const std::function<void(nlohmann::json&, const std::filesystem::path&)>& edit) {
  std::filesystem::create_directories(to);
  for (const auto& e : std::filesystem::directory_iterator(from))
    if (e.is_regular_file() && e.path().filename() != "result.json") std::filesystem::copy(e.path(), to / e.path().filename());
  nlohmann::json m = read_json(to / "capture.json");
  edit(m, to);
  std::ofstream(to / "capture.json") << m.dump(2);
}

// A fresh scratch folder NAME holding capture `from` with its manifest edited by `edit`.
inline std::filesystem::path edited_copy_of(const std::filesystem::path& from, const std::string& name,
                                            const std::function<void(nlohmann::json&, const std::filesystem::path&)>& edit) {
  const std::filesystem::path d = scratch_dir(name);
  copy_capture_edited(from, d, edit);
  return d;
}

}  // namespace sta::test
