// A small independent renderer of AprilTag boards for the tag-board tests: supersampled ray
// casting of flat tags (libapriltag's own tag36h11 images, the ICD convention: size_m is the
// black square, one white cell around it) through the distorting camera, Gaussian blur, noise.
// It knows nothing of the localizer; it is the tests' truth.
#pragma once

#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/model/icd_types.hpp"
#include "algorithms/tag_board/tag_board_localizer.hpp"
#include "tests/support/undistort_grid.hpp"

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>
#include <vector>

namespace sta::test {

struct SynthTag {
  int id = 0;  // the code drawn (need not be in the layout)
  Eigen::Vector3d center_m = Eigen::Vector3d::Zero();
  double size_m = 0.03;
};

struct SynthTagsOptions {
  double black = 0.03, white = 0.6;  // albedo of ink and board (radiance units)
  double blur_sigma_px = 1.0;
  double noise = 0.004;  // Gaussian noise sigma, radiance units
  int supersample = 3;  // edge pixels get 32x32 jittered samples
  unsigned seed = 1;
};

struct SynthTagsImage {
  cv::Mat radiance;    // CV_32F
  cv::Mat tonemapped;  // CV_8U
};

// The layout's tags (all, or those listed by index) as SynthTags.
inline std::vector<SynthTag> layout_tags(const TagBoardModel& m, const std::vector<int>& which = {}) {
  std::vector<SynthTag> out;
  for (size_t i = 0; i < m.tags.size(); ++i) {
    if (!which.empty() && std::find(which.begin(), which.end(), static_cast<int>(i)) == which.end()) continue;
    out.push_back({m.tags[i].id, m.tags[i].center_m, m.tags[i].size_m});
  }
  return out;
}

// The true corners (distorted pixels, tag_corners_target's order) of a layout tag at T.
inline std::array<Eigen::Vector2d, 4> true_corners_px(const CameraModel& cam, const TagMarker& t, const Pose& T) {
  std::array<Eigen::Vector2d, 4> out;
  const auto c = tag_board::tag_corners_target(t);
  for (size_t k = 0; k < 4; ++k) out[k] = project_point<double>(cam, Eigen::Vector3d(T * c[k]));
  return out;
}

inline SynthTagsImage render_tags(const CameraModel& cam, const std::vector<SynthTag>& tags, const Pose& T_cam_target,
                                  const SynthTagsOptions& o) {
  const UndistortGrid grid(cam);
  cv::Mat rad(cam.height, cam.width, CV_32F, cv::Scalar(o.white));
  apriltag_family_t* fam = tag36h11_create();
  const Pose Ti = T_cam_target.inverse();
  const Eigen::Vector3d n_cam = T_cam_target.linear() * Eigen::Vector3d::UnitZ();
  for (const SynthTag& t : tags) {
    image_u8_t* img = apriltag_to_image(fam, static_cast<uint32_t>(t.id));
    const int cells = img->width;
    const double cell = t.size_m / fam->width_at_border;
    const double half = cell * cells / 2;
    // Image bounding box of the tag with its white ring.
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const double sx : {-1.0, 1.0})
      for (const double sy : {-1.0, 1.0}) {
        const Eigen::Vector2d p = project_point<double>(cam, Eigen::Vector3d(T_cam_target * (t.center_m + Eigen::Vector3d(sx * half, sy * half, 0))));
        x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
      }
    const int ix0 = std::max(0, static_cast<int>(x0) - 2), ix1 = std::min(cam.width - 1, static_cast<int>(x1) + 2);
    const int iy0 = std::max(0, static_cast<int>(y0) - 2), iy1 = std::min(cam.height - 1, static_cast<int>(y1) + 2);
    const Eigen::Vector3d p0 = T_cam_target * t.center_m;
    // Albedo at a distorted-pixel position (white outside the tag).
    auto sample = [&](double sx, double sy) {
      const Eigen::Vector2d n = grid(sx, sy);
      const Eigen::Vector3d d(n.x(), n.y(), 1.0);
      const double s = n_cam.dot(p0) / n_cam.dot(d);
      const Eigen::Vector3d q = Ti * Eigen::Vector3d(s * d) - t.center_m;
      if (std::abs(q.x()) > half || std::abs(q.y()) > half) return o.white;
      const int ci = std::clamp(static_cast<int>((q.x() + half) / (2 * half) * cells), 0, cells - 1);
      const int cj = std::clamp(static_cast<int>((half - q.y()) / (2 * half) * cells), 0, cells - 1);
      return img->buf[cj * img->stride + ci] > 127 ? o.white : o.black;
    };
    const int S = o.supersample;
    std::mt19937 jitter(o.seed * 7919u + static_cast<unsigned>(t.id));
    std::uniform_real_distribution<double> U01(0.0, 1.0);
    // Coarse pass: an S x S grid; a pixel whose samples differ, or next to one, is an edge pixel.
    const cv::Rect box(ix0, iy0, ix1 - ix0 + 1, iy1 - iy0 + 1);
    cv::Mat coarse(box.size(), CV_32F), straddle(box.size(), CV_8U, cv::Scalar(0));
    for (int y = iy0; y <= iy1; ++y)
      for (int x = ix0; x <= ix1; ++x) {
        double acc = 0, lo = 1e9, hi = -1e9;
        for (int j = 0; j < S; ++j)
          for (int i = 0; i < S; ++i) {
            const double v = sample(x - 0.5 + (i + 0.5) / S, y - 0.5 + (j + 0.5) / S);
            acc += v, lo = std::min(lo, v), hi = std::max(hi, v);
          }
        coarse.at<float>(y - iy0, x - ix0) = static_cast<float>(acc / (S * S));
        straddle.at<uchar>(y - iy0, x - ix0) = hi > lo ? 255 : 0;
      }
    cv::dilate(straddle, straddle, cv::Mat::ones(3, 3, CV_8U));
    for (int y = iy0; y <= iy1; ++y)
      for (int x = ix0; x <= ix1; ++x) {
        float& out = rad.at<float>(y, x);
        if (!straddle.at<uchar>(y - iy0, x - ix0)) {
          out = coarse.at<float>(y - iy0, x - ix0);
          continue;
        }
        // A regular grid quantises an edge's position to 1/n pixel along whole rows and
        // columns (a bias that does not average out along a straight edge); jittered strata
        // leave a small random error instead.
        constexpr int E = 24;
        double acc = 0;
        for (int j = 0; j < E; ++j)
          for (int i = 0; i < E; ++i) acc += sample(x - 0.5 + (i + U01(jitter)) / E, y - 0.5 + (j + U01(jitter)) / E);
        out = static_cast<float>(acc / (E * E));
      }
    std::free(img->buf);
    std::free(img);
  }
  tag36h11_destroy(fam);
  if (o.blur_sigma_px > 0) cv::GaussianBlur(rad, rad, cv::Size(0, 0), o.blur_sigma_px, o.blur_sigma_px, cv::BORDER_REPLICATE);
  if (o.noise > 0) {
    cv::Mat noise(rad.size(), CV_32F);
    cv::RNG rng(o.seed);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, o.noise);
    rad += noise;
  }
  SynthTagsImage out;
  out.radiance = rad;
  rad.convertTo(out.tonemapped, CV_8U, 230.0 / o.white);
  return out;
}

}  // namespace sta::test
