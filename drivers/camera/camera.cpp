#include "drivers/camera/camera.hpp"

namespace sta {

const char* to_string(CameraErrorKind kind) {
  switch (kind) {
    case CameraErrorKind::timeout: return "timeout";
    case CameraErrorKind::disconnected: return "disconnected";
    case CameraErrorKind::invalid_parameter: return "invalid parameter";
    case CameraErrorKind::device_error: return "device error";
  }
  return "unknown camera error";
}

const char* to_string(PixelFormat f) {
  switch (f) {
    case PixelFormat::mono8: return "Mono8";
    case PixelFormat::mono12: return "Mono12";
    case PixelFormat::mono16: return "Mono16";
  }
  return "unknown pixel format";
}

}  // namespace sta
