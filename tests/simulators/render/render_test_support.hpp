// Helpers shared by the renderer's tests.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/renderer.hpp"

namespace sta::render::test_support {

// Geometry and radiometry checks: no blur, no vignetting, no arm shadows, two threads.
inline RenderOptions plain_options(cv::Rect roi) {
  RenderOptions o;
  o.blur = false;
  o.vignetting = false;
  o.arm.enabled = false;
  o.threads = 2;
  o.roi = roi;
  return o;
}

// The camera at a quarter of its resolution: same field of view and distortion, fast renders.
inline CameraModel quarter_camera(CameraModel cam) {
  cam.width /= 4;
  cam.height /= 4;
  cam.fx /= 4;
  cam.fy /= 4;
  cam.cx = (cam.width - 1) / 2.0;
  cam.cy = (cam.height - 1) / 2.0;
  return cam;
}

}  // namespace sta::render::test_support
