// Simulation contexts shared by the sta-sim capture tests: the ICD camera, and the same camera
// at a quarter of its resolution (fast captures).
#pragma once

#include "protocol/capture/capture_format.hpp"
#include "simulators/capture/capture_writer.hpp"
#include "tests/simulators/render/render_test_support.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include <unistd.h>

namespace sta::sim {

inline const SimContext& context() {
  static const SimContext ctx = [] {
    SimContext c;
    c.icd = test::icd();
    c.camera_file = std::filesystem::path(STA_TEST_ICD_DIR) / "camera" / "sta_reference_camera.yaml";
    c.config = load_sim_config(std::filesystem::path(STA_SOURCE_DIR) / "config" / "sim" / "sim.yaml");
    c.rays = render::make_ray_table(c.icd.camera, 2);
    return c;
  }();
  return ctx;
}

// The ICD camera at a quarter of its resolution (same field of view and distortion), written
// as a camera file so the capture names the camera it was rendered with.
inline const SimContext& small_context() {
  static const SimContext ctx = [] {
    SimContext c = context();
    CameraModel& cam = c.icd.camera;
    cam = render::test_support::quarter_camera(cam);
    std::ifstream in(c.camera_file);
    std::string text((std::istreambuf_iterator<char>(in)), {});
    auto set = [&](const std::string& from, const std::string& to) {
      const auto at = text.find(from);
      ASSERT_NE(at, std::string::npos) << from;
      text.replace(at, from.size(), to);
    };
    set("resolution: {width: 2448, height: 2048}", "resolution: {width: 612, height: 512}");
    set("fx: 2463.768", "fx: 615.942");
    set("fy: 2463.768", "fy: 615.942");
    set("cx: 1223.5", "cx: 305.5");
    set("cy: 1023.5", "cy: 255.5");
    // One folder per process: ctest runs every case as its own process, in parallel, and a
    // shared folder would be wiped by one while another copies the file from it.
    c.camera_file = test::scratch_dir("sim_small_camera-" + std::to_string(::getpid())) / "sta_reference_camera.yaml";
    std::ofstream(c.camera_file) << text;
    c.rays = render::make_ray_table(cam, 2);
    return c;
  }();
  return ctx;
}

// A fast capture request: two threads, no flat, noise, blur or supersampling, one exposure.
inline CaptureRequest quick_request(const std::string& target, const std::string& viewpoint, uint64_t seed) {
  CaptureRequest req;
  req.target = target;
  req.viewpoint = viewpoint;
  req.seed = seed;
  req.threads = 2;
  req.flat = false;
  req.noise = false;
  req.blur = false;
  req.supersample = 1;
  req.exposures_us = {2000};
  return req;
}

// Writes `req` with the quarter-resolution camera into a scratch folder and reads it back.
inline CaptureManifest write_small(const CaptureRequest& req, const std::string& name) {
  const std::filesystem::path dir = test::scratch_dir(name) / "cap";
  write_capture(small_context(), req, dir);
  return read_capture(dir).manifest;
}

// Expects `req` to be refused with a SimInputError whose message contains `what`, and nothing
// left in the output's parent folder.
inline void expect_rejected(const SimContext& ctx, const CaptureRequest& req, const std::string& what,
                            const std::string& name) {
  const std::filesystem::path dir = test::scratch_dir("sim_bad_" + name) / "cap";
  try {
    write_capture(ctx, req, dir);
    ADD_FAILURE() << "accepted " << name;
  } catch (const SimInputError& e) {
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir)) << name;
  EXPECT_TRUE(std::filesystem::is_empty(dir.parent_path())) << name << ": left something behind";
}

}  // namespace sta::sim
