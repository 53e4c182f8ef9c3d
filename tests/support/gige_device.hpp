// Whether a GigE Vision device answers its control channel at an address (a direct open,
// no discovery broadcast): the readiness check of the fake and simulated cameras.
#pragma once

#include <arv.h>

namespace sta::test {

inline bool gige_device_answers(const char* address) {
  GError* error = nullptr;
  if (ArvCamera* cam = arv_camera_new(address, &error)) {
    g_object_unref(cam);
    return true;
  }
  g_clear_error(&error);
  return false;
}

}  // namespace sta::test
