// A FrameSource that renders a scene seen from a moving camera: the simulated camera
// backend (and the simulated GigE camera) ask it for frames. The camera pose comes from a
// provider (the arm simulator's T_base_flange * T_flange_cam); the irradiance is cached while
// the pose is unchanged, so an exposure bracket costs one render plus one exposure per frame.
#pragma once

#include "drivers/camera/frame_source.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/sensor.hpp"

#include <functional>
#include <mutex>
#include <optional>

namespace sta::render {

class SceneFrameSource : public FrameSource {
 public:
  // T_base_cam: current camera pose in the arm base frame; T_base_scene: where the scene
  // (the target) sits in the base frame (simulation configuration).
  SceneFrameSource(CameraModel cam, Scene scene, std::function<Pose()> T_base_cam, const Pose& T_base_scene,
                   RenderOptions render_options, ExposeOptions expose_options, uint64_t noise_seed);

  cv::Mat render(const FrameRequest& request) override;
  [[nodiscard]] int width() const override { return cam_.width; }
  [[nodiscard]] int height() const override { return cam_.height; }
  [[nodiscard]] long renders() const { return renders_; }  // irradiance renders so far

 private:
  CameraModel cam_;
  Scene scene_;
  std::function<Pose()> T_base_cam_;
  Pose T_base_scene_;
  RenderOptions render_options_;
  ExposeOptions expose_options_;
  uint64_t noise_seed_;
  std::shared_ptr<const RayTable> rays_;
  cv::Mat prnu_;
  std::mutex mutex_;
  std::optional<Eigen::Matrix4d> cached_pose_;
  cv::Mat cached_;
  long renders_ = 0;
};

}  // namespace sta::render
