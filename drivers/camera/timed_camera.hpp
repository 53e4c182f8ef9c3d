// A decorator over any Camera that adds up the time spent inside grab(): the camera's own
// part (exposure, readout and transfer; the simulated camera renders the frame there), which
// the daemon reports apart from its own processing (the bench split). Everything else passes
// straight through.
#pragma once

#include "drivers/camera/camera.hpp"

namespace sta {

class TimedCamera final : public Camera {
 public:
  explicit TimedCamera(Camera& camera) : c_(camera) {}
  [[nodiscard]] double grab_ms() const { return grab_ms_; }  // total over every grab() so far

  void open() override { c_.open(); }
  void close() override { c_.close(); }
  [[nodiscard]] bool is_open() const override { return c_.is_open(); }
  [[nodiscard]] CameraInfo info() const override { return c_.info(); }
  double set_exposure_us(double us) override { return c_.set_exposure_us(us); }
  double set_gain(double gain) override { return c_.set_gain(gain); }
  void set_roi(const Roi& roi) override { c_.set_roi(roi); }
  void set_pixel_format(PixelFormat f) override { c_.set_pixel_format(f); }
  Frame grab(std::chrono::milliseconds timeout) override {
    // Counted whether the grab returns or throws (a timeout is camera time too).
    struct Add {
      double& total;
      std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
      ~Add() { total += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count(); }
    } add{grab_ms_};
    return c_.grab(timeout);
  }
  void start_streaming(int buffers, std::function<void(Frame&&)> on_frame) override {
    c_.start_streaming(buffers, std::move(on_frame));
  }
  void stop_streaming() override { c_.stop_streaming(); }
  bool reconnect() override { return c_.reconnect(); }
  [[nodiscard]] CameraStats stats() const override { return c_.stats(); }

 private:
  Camera& c_;
  double grab_ms_ = 0.0;
};

}  // namespace sta
