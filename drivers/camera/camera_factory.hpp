// Opens the camera named by a configuration string:
//   sim                      the simulated camera over the caller's FrameSource
//   aravis:<address-or-id>   GigE Vision / USB3 Vision through Aravis (never discovery)
//   v4l2:/dev/videoN         a V4L2 (UVC) camera
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "drivers/camera/aravis_camera.hpp"
#include "drivers/camera/camera.hpp"
#include "drivers/camera/frame_source.hpp"
#include "drivers/camera/sim_camera.hpp"

#include <memory>
#include <string>

namespace sta {

struct CameraFactoryContext {
  std::shared_ptr<FrameSource> sim_source;  // required for "sim"
  CameraModel model;                        // the sim camera's sensor limits (ICD camera)
  SimCameraOptions sim;
  AravisOptions aravis;
};

struct CameraSpec {
  std::string backend;  // "sim", "aravis", "v4l2"
  std::string target;   // address / id / device path; empty for sim
};

// Throws CameraError(invalid_parameter) that quotes the spec when it is malformed.
CameraSpec parse_camera_spec(const std::string& spec);

// The camera, not yet opened.
std::unique_ptr<Camera> make_camera(const std::string& spec, const CameraFactoryContext& context);

}  // namespace sta
