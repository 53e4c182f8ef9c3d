#include "simulators/render/scene_frame_source.hpp"

#include <stdexcept>

namespace sta::render {

SceneFrameSource::SceneFrameSource(CameraModel cam, Scene scene, std::function<Pose()> T_base_cam,
                                   const Pose& T_base_scene, RenderOptions render_options,
                                   ExposeOptions expose_options, uint64_t noise_seed)
    : cam_(std::move(cam)),
      scene_(std::move(scene)),
      T_base_cam_(std::move(T_base_cam)),
      T_base_scene_(T_base_scene),
      render_options_(std::move(render_options)),
      expose_options_(expose_options),
      noise_seed_(noise_seed) {
  render_options_.roi = {};
  rays_ = make_ray_table(cam_, render_options_.threads);
  if (expose_options_.prnu) prnu_ = prnu_gain(cam_, expose_options_.camera_seed, {0, 0, cam_.width, cam_.height});
}

cv::Mat SceneFrameSource::render(const FrameRequest& request) {
  std::lock_guard lock(mutex_);
  const Pose T_base_cam = T_base_cam_();
  const Eigen::Matrix4d key = T_base_cam.matrix();
  if (!cached_pose_ || !cached_pose_->isApprox(key, 0.0)) {
    const Pose T_cam_scene = T_base_cam.inverse() * T_base_scene_;
    cached_ = render_irradiance(scene_, cam_, *rays_, T_cam_scene, render_options_).e_per_s;
    cached_pose_ = key;
    ++renders_;
  }
  cv::Rect roi(request.roi_x, request.roi_y, request.roi_width, request.roi_height);
  if (roi.width == 0 || roi.height == 0) roi = {0, 0, cam_.width, cam_.height};
  if ((roi & cv::Rect(0, 0, cam_.width, cam_.height)) != roi)
    throw std::invalid_argument("frame request ROI lies outside the sensor");
  ExposeOptions eo = expose_options_;
  eo.gain = request.gain;
  return expose(cached_(roi), roi.tl(), cam_, request.exposure_us, mix_seed(noise_seed_, request.frame_index), eo,
                expose_options_.prnu ? prnu_(roi) : cv::Mat());
}

}  // namespace sta::render
