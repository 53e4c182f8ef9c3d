// The ICD sensor model as the preprocessing sees it: raw = black + electrons / gain, with
// shot noise, read noise, quantisation and dark current. Every threshold of the exposure
// control and of the merge follows from these numbers, none is tuned to a scene.
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <stdexcept>
#include <string>

namespace sta::preprocess {

// Every bad input to the preprocessing (sizes, exposures, flat-field, an unusable bracket).
class PreprocessError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

struct SensorModel {
  double black_dn = 0.0;
  double gain_e_per_dn = 1.0;
  double read_noise_e = 0.0;
  double dark_e_per_s = 0.0;
  double full_well_e = 0.0;
  int max_dn = 4095;
  double clip_dn = 4095.0;  // where the pixel stops responding: full well or the ADC's top code

  // Validates the camera's sensor keys; throws PreprocessError naming the bad key.
  static SensorModel from_camera(const CameraModel& camera);

  // Expected DN of a pixel that collected no light during `exposure_us` (black + dark current).
  [[nodiscard]] double offset_dn(double exposure_us) const {
    return black_dn + dark_e_per_s * exposure_us * 1e-6 / gain_e_per_dn;
  }
  // Variance (electrons^2) of a frame's signal that does not depend on the light:
  // read noise, quantisation (gain^2 / 12) and dark-current shot noise.
  [[nodiscard]] double signal_independent_variance_e2(double exposure_us) const {
    return read_noise_e * read_noise_e + gain_e_per_dn * gain_e_per_dn / 12.0 +
           dark_e_per_s * exposure_us * 1e-6;
  }
  // Standard deviation (DN) of a pixel whose signal is `signal_dn` above the offset.
  [[nodiscard]] double sigma_dn(double signal_dn, double exposure_us = 0.0) const;
  // Signal (DN above the offset) at which the pixel's SNR equals `snr`.
  [[nodiscard]] double signal_for_snr_dn(double snr, double exposure_us = 0.0) const;
  // Highest DN trusted as unclipped: 3 sigma below the clip level, so that noise on a
  // pixel just under the clip does not reach it.
  [[nodiscard]] double saturation_dn() const;
};

}  // namespace sta::preprocess
