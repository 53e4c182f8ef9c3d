#include "algorithms/preprocess/sensor_model.hpp"

#include <algorithm>
#include <cmath>

namespace sta::preprocess {

namespace {
void require(bool ok, const std::string& what) {
  if (!ok) throw PreprocessError("camera model: " + what);
}
}  // namespace

SensorModel SensorModel::from_camera(const CameraModel& camera) {
  require(camera.bit_depth >= 8 && camera.bit_depth <= 16,
          "sensor.bit_depth " + std::to_string(camera.bit_depth) + " is outside 8..16");
  require(camera.gain_e_per_dn > 0.0, "sensor.gain_e_per_dn must be > 0");
  require(camera.full_well_e > 0.0, "sensor.full_well_e must be > 0");
  require(camera.read_noise_e >= 0.0, "sensor.read_noise_e must be >= 0");
  require(camera.dark_current_e_per_s >= 0.0, "sensor.dark_current_e_per_s must be >= 0");
  require(camera.black_level_dn >= 0.0 && camera.black_level_dn < camera.max_dn(),
          "sensor.black_level_dn must lie in 0..max DN");
  SensorModel s;
  s.black_dn = camera.black_level_dn;
  s.gain_e_per_dn = camera.gain_e_per_dn;
  s.read_noise_e = camera.read_noise_e;
  s.dark_e_per_s = camera.dark_current_e_per_s;
  s.full_well_e = camera.full_well_e;
  s.max_dn = camera.max_dn();
  s.clip_dn = std::min<double>(s.max_dn, s.black_dn + s.full_well_e / s.gain_e_per_dn);
  return s;
}

double SensorModel::sigma_dn(double signal_dn, double exposure_us) const {
  const double var_e2 = std::max(signal_dn, 0.0) * gain_e_per_dn + signal_independent_variance_e2(exposure_us);
  return std::sqrt(var_e2) / gain_e_per_dn;
}

double SensorModel::signal_for_snr_dn(double snr, double exposure_us) const {
  // S / sqrt(S + v) = snr  ->  S = (snr^2 + snr * sqrt(snr^2 + 4 v)) / 2   (electrons)
  const double v = signal_independent_variance_e2(exposure_us);
  const double s_e = 0.5 * (snr * snr + snr * std::sqrt(snr * snr + 4.0 * v));
  return s_e / gain_e_per_dn;
}

double SensorModel::saturation_dn() const {
  return clip_dn - 3.0 * sigma_dn(clip_dn - black_dn);
}

}  // namespace sta::preprocess
