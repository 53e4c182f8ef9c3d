#include "drivers/camera/camera_factory.hpp"

#include "drivers/camera/v4l2_camera.hpp"

namespace sta {
namespace {

[[noreturn]] void bad_spec(const std::string& spec, const std::string& why) {
  throw CameraError(CameraErrorKind::invalid_parameter,
                    "camera spec '" + spec + "': " + why +
                        " (expected sim, aravis:<address-or-device-id> or v4l2:/dev/videoN)");
}

}  // namespace

CameraSpec parse_camera_spec(const std::string& spec) {
  if (spec == "sim") return {"sim", ""};
  const auto colon = spec.find(':');
  if (colon == std::string::npos) bad_spec(spec, "unknown backend");
  CameraSpec s{spec.substr(0, colon), spec.substr(colon + 1)};
  if (s.backend == "sim") bad_spec(spec, "sim takes no argument");
  if (s.backend != "aravis" && s.backend != "v4l2") bad_spec(spec, "unknown backend '" + s.backend + "'");
  if (s.target.empty()) bad_spec(spec, s.backend + " needs " + (s.backend == "v4l2" ? "a device path" : "an address or id"));
  if (s.backend == "v4l2" && !s.target.starts_with("/dev/"))
    bad_spec(spec, "v4l2 device '" + s.target + "' is not a /dev path");
  return s;
}

std::unique_ptr<Camera> make_camera(const std::string& spec, const CameraFactoryContext& context) {
  const CameraSpec s = parse_camera_spec(spec);
  if (s.backend == "sim") {
    if (!context.sim_source) bad_spec(spec, "the simulated camera needs a frame source from the caller");
    return std::make_unique<SimCamera>(context.sim_source, context.model, context.sim);
  }
  if (s.backend == "aravis") return std::make_unique<AravisCamera>(s.target, context.aravis);
  return std::make_unique<V4l2Camera>(s.target);
}

}  // namespace sta
