#include "algorithms/preprocess/flat_field.hpp"

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include <cmath>

namespace sta::preprocess {

namespace {

std::string size_text(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

// A full 2-D polynomial of degree 4 in (u, v) = (p - c) / half-diagonal: it holds the
// ICD vignetting 1 + a1 r^2 + a2 r^4 exactly (also decentred), and nothing of the PRNU.
constexpr int kDegree = 4;
constexpr int kTerms = (kDegree + 1) * (kDegree + 2) / 2;

struct SmoothShape {
  Eigen::Matrix<double, kTerms, 1> coef;
  double cx, cy, inv_scale;

  // Powers by products: std::pow here cost ~4 s per 5 MP flat (150 M calls).
  static void basis(double u, double v, double* out) {
    double pu[kDegree + 1], pv[kDegree + 1];
    pu[0] = pv[0] = 1.0;
    for (int i = 1; i <= kDegree; ++i) {
      pu[i] = pu[i - 1] * u;
      pv[i] = pv[i - 1] * v;
    }
    int k = 0;
    for (int d = 0; d <= kDegree; ++d)
      for (int j = 0; j <= d; ++j) out[k++] = pu[d - j] * pv[j];
  }
  // One image row: the polynomial in u with v fixed, by Horner (5 M pixels per flat).
  void row(int y, int width, float* out) const {
    const double v = (y - cy) * inv_scale;
    double cu[kDegree + 1] = {};  // coefficient of u^i
    double pv = 1.0;
    for (int j = 0; j <= kDegree; ++j, pv *= v)
      for (int d = j; d <= kDegree; ++d) cu[d - j] += coef[d * (d + 1) / 2 + j] * pv;
    for (int x = 0; x < width; ++x) {
      const double u = (x - cx) * inv_scale;
      double acc = cu[kDegree];
      for (int i = kDegree - 1; i >= 0; --i) acc = acc * u + cu[i];
      out[x] = static_cast<float>(acc);
    }
  }
  [[nodiscard]] double at(double x, double y) const {
    double b[kTerms];
    basis((x - cx) * inv_scale, (y - cy) * inv_scale, b);
    double s = 0;
    for (int k = 0; k < kTerms; ++k) s += coef[k] * b[k];
    return s;
  }
};

// Least-squares fit to block means of the black-removed flat (blocks average the flat's noise).
SmoothShape fit_smooth_shape(const cv::Mat& signal, const CameraModel& camera) {
  const int lw = std::min(signal.cols, 128);
  const int lh = std::max(1, static_cast<int>(std::lround(static_cast<double>(signal.rows) * lw / signal.cols)));
  cv::Mat low;
  cv::resize(signal, low, cv::Size(lw, lh), 0, 0, cv::INTER_AREA);
  SmoothShape shape;
  shape.cx = camera.cx;
  shape.cy = camera.cy;
  shape.inv_scale = 1.0 / camera.half_diagonal_px();
  Eigen::MatrixXd A(lw * lh, kTerms);
  Eigen::VectorXd b(lw * lh);
  const double sx = static_cast<double>(signal.cols) / lw, sy = static_cast<double>(signal.rows) / lh;
  for (int y = 0; y < lh; ++y)
    for (int x = 0; x < lw; ++x) {
      const int i = y * lw + x;
      double row[kTerms];
      SmoothShape::basis(((x + 0.5) * sx - 0.5 - shape.cx) * shape.inv_scale,
                         ((y + 0.5) * sy - 0.5 - shape.cy) * shape.inv_scale, row);
      for (int k = 0; k < kTerms; ++k) A(i, k) = row[k];
      b[i] = low.at<float>(y, x);
    }
  shape.coef = A.colPivHouseholderQr().solve(b);
  return shape;
}

}  // namespace

FlatField flat_field_from_vignetting(const CameraModel& camera) {
  if (camera.width <= 0 || camera.height <= 0) throw PreprocessError("camera model: resolution must be > 0");
  FlatField ff;
  ff.source = "vignetting model";
  ff.inverse_response.create(camera.height, camera.width, CV_32F);
  for (int y = 0; y < camera.height; ++y) {
    auto* row = ff.inverse_response.ptr<float>(y);
    for (int x = 0; x < camera.width; ++x) {
      const double v = camera.vignetting_at(x, y);
      if (!(v > 0.0)) throw PreprocessError("camera model: vignetting a1/a2 give a response <= 0 in the corners");
      row[x] = static_cast<float>(1.0 / v);
    }
  }
  return ff;
}

FlatField flat_field_from_frame(const cv::Mat& flat_dn, const CameraModel& camera, const std::string& what) {
  if (flat_dn.empty()) throw PreprocessError(what + " is empty");
  if (flat_dn.type() != CV_16UC1) throw PreprocessError(what + " must be a 16-bit single-channel image of raw DN");
  if (flat_dn.cols != camera.width || flat_dn.rows != camera.height)
    throw PreprocessError(what + " is " + size_text(flat_dn.cols, flat_dn.rows) + " but the camera is " +
                          size_text(camera.width, camera.height));
  const SensorModel sensor = SensorModel::from_camera(camera);

  cv::Mat signal;
  flat_dn.convertTo(signal, CV_32F, 1.0, -sensor.black_dn);
  double min_dn = 0, max_dn = 0;
  cv::minMaxLoc(flat_dn, &min_dn, &max_dn);
  if (max_dn >= sensor.saturation_dn())
    throw PreprocessError(what + " is saturated in places (max " + std::to_string(static_cast<int>(max_dn)) +
                          " DN): take it at a shorter exposure");
  // A flat this dark is mostly noise; 20x the read noise keeps its block means to ~0.1 %.
  const double min_signal = 20.0 * sensor.sigma_dn(0.0);
  if (min_dn - sensor.black_dn < min_signal)
    throw PreprocessError(what + " is too dark in places (min " + std::to_string(static_cast<int>(min_dn)) +
                          " DN, black level " + std::to_string(sensor.black_dn) + "): take it at a longer exposure");

  const SmoothShape shape = fit_smooth_shape(signal, camera);
  const double centre = shape.at(camera.cx, camera.cy);
  cv::Mat smooth(signal.size(), CV_32F);
  for (int y = 0; y < smooth.rows; ++y) {
    shape.row(y, smooth.cols, smooth.ptr<float>(y));
  }
  double smooth_min = 0;
  cv::minMaxLoc(smooth, &smooth_min);
  if (!(smooth_min > 0)) throw PreprocessError(what + " does not look like a flat field (its smooth shape reaches 0)");

  // Scatter of the flat around its smooth shape = PRNU (+) the flat's own noise.
  cv::Mat rel;
  cv::divide(signal, smooth, rel);
  cv::Scalar mean, stddev;
  cv::meanStdDev(rel, mean, stddev);
  FlatField ff;
  ff.flat_scatter_rms = stddev[0];
  const double prnu2 = camera.prnu_rms * camera.prnu_rms;
  ff.flat_noise_rms = std::sqrt(std::max(0.0, ff.flat_scatter_rms * ff.flat_scatter_rms - prnu2));
  // Per pixel leaves the flat's noise as residual, smooth leaves the PRNU: keep the smaller.
  ff.per_pixel = ff.flat_noise_rms < camera.prnu_rms;
  ff.source = ff.per_pixel ? "flat frame (per pixel)" : "flat frame (smooth)";
  const cv::Mat& response = ff.per_pixel ? signal : smooth;
  response.convertTo(ff.inverse_response, CV_32F);
  cv::divide(centre, ff.inverse_response, ff.inverse_response);
  return ff;
}

}  // namespace sta::preprocess
