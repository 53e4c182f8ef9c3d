#include "algorithms/preprocess/preprocessor.hpp"

namespace sta::preprocess {

Preprocessor::Preprocessor(const CameraModel& camera, const cv::Mat& flat_dn, PreprocessOptions options)
    : camera_(camera),
      sensor_(SensorModel::from_camera(camera)),
      options_(options),
      flat_(flat_dn.empty() ? flat_field_from_vignetting(camera) : flat_field_from_frame(flat_dn, camera)),
      merger_(sensor_, options.merge),
      tonemapper_(options.tonemap) {
  if (options_.undistort) undistorter_.emplace(camera_);
}

const Undistorter& Preprocessor::undistorter() const {
  if (!undistorter_) undistorter_.emplace(camera_);
  return *undistorter_;
}

void Preprocessor::run(std::span<const cv::Mat> frames, std::span<const double> exposures_us, PreprocessedImage& out) {
  validate_bracket(frames, exposures_us, cv::Size(camera_.width, camera_.height));
  // The merge pass also makes the tonemap's log radiance and block means: the radiance is
  // not read back for the tonemap (the same bits as Tonemapper::apply on it).
  log_.block = options_.tonemap.base_block_px;
  out.merge = merger_.merge(frames, exposures_us, &flat_, out.radiance, out.flags, &log_);
  out.tonemap = tonemapper_.apply_log(log_, out.tonemapped, options_.tonemap_depth);
  if (options_.undistort)
    undistorter().apply(out.tonemapped, out.undistorted);
  else
    out.undistorted.release();
}

}  // namespace sta::preprocess
