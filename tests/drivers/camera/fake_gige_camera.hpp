// `arv-fake-gv-camera-0.8 -i 127.0.0.1` as a child process for a test (the driver layer's
// AravisFakeCameraProcess, with a test's generous start-up deadline). Only one can bind
// 127.0.0.1:3956 at a time: the CTest RESOURCE_LOCK "gige_fake_camera" keeps test processes apart.
#pragma once

#include "drivers/camera/aravis_fake_camera_process.hpp"
#include "tests/support/wait.hpp"

namespace sta::test {

class FakeGigeCamera : public AravisFakeCameraProcess {
 public:
  static constexpr const char* kAddress = "127.0.0.1";
  FakeGigeCamera()
      : AravisFakeCameraProcess(kAddress, kGenerous) {}
};

}  // namespace sta::test
