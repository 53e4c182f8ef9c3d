// HDR merge of an exposure bracket into linear radiance, flat-field fused into the same pass.
//
// Output unit: electrons per second collected by a pixel at the optical centre (vignetting
// and PRNU divided out by the flat-field map). Divide by the camera's
// photometry.sun_albedo1_e_per_s for "fraction of a sunlit white Lambertian surface".
//
// Per pixel, frames sorted by exposure t_i, signal s_i = DN_i - black - dark(t_i):
//  - frame 0 (shortest) is used when DN_0 is below the saturation level (3 sigma under clip);
//    frame i > 0 is used when frame i-1 predicts it below `predicted_saturation_fraction`
//    of the clip signal AND DN_i itself is unclipped. Deciding on the SHORTER frame keeps
//    the choice independent of frame i's own noise, so no truncation bias near the clip.
//  - R_i = g s_i / t_i. Weight w_i = 1 / var(R_i) = t_i^2 / (R^ t_i + sigma0_i^2), the ICD
//    shot + read + quantisation + dark noise, with ONE signal estimate R^ per pixel (from the
//    longest used frame) shared by all frames. Using each frame's own noisy value in its
//    weight would favour frames that happened to read low and bias the mean downwards; with
//    a shared R^ the weight ratios are t_i / t_j in the shot-noise regime, independent of
//    any frame's noise.
//  - Flags: saturated everywhere (no frame used; radiance holds the lower bound the
//    shortest frame allows), dark everywhere (the best frame's signal SNR < dark_snr;
//    radiance holds the estimate, clamped at 0). Neither is a measurement.
#pragma once

#include "algorithms/common/cpu_dispatch.hpp"
#include "algorithms/preprocess/flat_field.hpp"
#include "algorithms/preprocess/log_base.hpp"
#include "algorithms/preprocess/sensor_model.hpp"

#include <opencv2/core.hpp>

#include <cstdint>
#include <span>

namespace sta::preprocess {

enum PixelFlag : uint8_t { kPixelValid = 0, kPixelSaturated = 1, kPixelDark = 2 };

struct MergeOptions {
  double predicted_saturation_fraction = 0.9;
  double dark_snr = 3.0;
  // Brackets of up to 8 frames take a loop compiled for their frame count (every frame's
  // values stay in registers); false takes the general loop for any count. Both give the
  // same bits (tested); the switch is there for that test.
  bool fixed_count_loops = true;
  // The best instruction set the merge may use (simd::best_isa() caps it further): every
  // level gives the same bits (tested); the option is there for that test.
  simd::Isa max_isa = simd::Isa::kAvx512;
};

struct MergeStats {
  int64_t pixels = 0;
  int64_t saturated_everywhere = 0;
  int64_t dark_everywhere = 0;
  double radiance_floor_e_per_s = 0.0;  // noise-equivalent radiance of the longest frame
};

class HdrMerger {
 public:
  explicit HdrMerger(const SensorModel& sensor, MergeOptions options = {});

  // frames: CV_16UC1 raw DN, all the same size, any order; exposures in microseconds (> 0).
  // flat: inverse response of the same size, or nullptr for none. radiance (CV_32F) and
  // flags (CV_8U, PixelFlag) are (re)allocated only when their size changes.
  // Throws PreprocessError naming the frame or exposure at fault, or when every pixel is
  // saturated in every frame. Rows run in stripes over OpenCV's thread pool
  // (cv::setNumThreads); the result does not depend on the thread count.
  // log: when given, also its log radiance (floor: the longest frame's noise-equivalent
  // radiance, MergeStats::radiance_floor_e_per_s) and block means, made in the same pass for
  // Tonemapper::apply_log: the radiance is not read back from memory for the tonemap.
  MergeStats merge(std::span<const cv::Mat> frames, std::span<const double> exposures_us,
                   const FlatField* flat, cv::Mat& radiance, cv::Mat& flags, LogRadiance* log = nullptr);

 private:
  SensorModel sensor_;
  MergeOptions options_;
};

// Validates a bracket (non-empty, 16-bit, equal sizes, finite positive exposures, and the
// expected size when `expected` is not empty); throws PreprocessError naming the fault.
void validate_bracket(std::span<const cv::Mat> frames, std::span<const double> exposures_us,
                      cv::Size expected = {});

}  // namespace sta::preprocess
