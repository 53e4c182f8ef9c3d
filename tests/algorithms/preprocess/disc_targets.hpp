// Test-only: bolt-like targets (a bright disc with a dark concentric socket) rendered with
// sub-pixel-accurate antialiased edges, and a sub-pixel circle-centre finder (gradient maxima
// along rays, then cv::fitEllipse) used to compare images.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <functional>
#include <numbers>
#include <optional>
#include <vector>

namespace sta::test {

// Adds `delta` times the area coverage of the disc (centre c, radius r) to `img` (CV_32F).
// `to_plane` maps an image position to the plane in which the disc is a circle (identity
// for a disc drawn in the image itself; undistortion for a disc defined in the ideal plane).
inline void add_disc(cv::Mat& img, cv::Point2d c, double r, double delta,
                     const std::function<cv::Point2d(cv::Point2d)>& to_plane = {}, int ss = 8,
                     double bbox_margin = 3.0, std::optional<cv::Point2d> bbox_centre = std::nullopt) {
  const cv::Point2d bc = bbox_centre.value_or(c);
  const int x0 = std::max(0, static_cast<int>(std::floor(bc.x - r - bbox_margin)));
  const int x1 = std::min(img.cols - 1, static_cast<int>(std::ceil(bc.x + r + bbox_margin)));
  const int y0 = std::max(0, static_cast<int>(std::floor(bc.y - r - bbox_margin)));
  const int y1 = std::min(img.rows - 1, static_cast<int>(std::ceil(bc.y + r + bbox_margin)));
  for (int y = y0; y <= y1; ++y)
    for (int x = x0; x <= x1; ++x) {
      int inside = 0;
      for (int j = 0; j < ss; ++j)
        for (int i = 0; i < ss; ++i) {
          cv::Point2d p(x - 0.5 + (i + 0.5) / ss, y - 0.5 + (j + 0.5) / ss);
          if (to_plane) p = to_plane(p);
          const double dx = p.x - c.x, dy = p.y - c.y;
          inside += dx * dx + dy * dy < r * r;
        }
      img.at<float>(y, x) += static_cast<float>(delta * inside / (ss * ss));
    }
}

inline float bilinear(const cv::Mat& img, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  if (x0 < 0 || y0 < 0 || x0 + 1 >= img.cols || y0 + 1 >= img.rows) return 0.0f;
  const auto v = [&](int yy, int xx) { return static_cast<double>(img.at<float>(yy, xx)); };
  return static_cast<float>((1 - fy) * ((1 - fx) * v(y0, x0) + fx * v(y0, x0 + 1)) +
                            fy * ((1 - fx) * v(y0 + 1, x0) + fx * v(y0 + 1, x0 + 1)));
}

// Edge points of a roughly circular edge near (c0, r0): along each of `rays` rays, where the
// profile crosses the level halfway between its values at r0 - search and r0 + search
// (linear interpolation between 0.05 px samples; bilinear image interpolation is accurate
// there because a blurred edge is locally straight at its midpoint).
inline std::vector<cv::Point2f> edge_points(const cv::Mat& img, cv::Point2d c0, double r0, double search = 3.0,
                                            int rays = 180) {
  cv::Mat f;
  if (img.type() == CV_32F)
    f = img;
  else
    img.convertTo(f, CV_32F);
  std::vector<cv::Point2f> pts;
  const double step = 0.05;
  const int n = static_cast<int>(2 * search / step) + 1;
  std::vector<double> prof(n);
  for (int k = 0; k < rays; ++k) {
    const double a = 2 * std::numbers::pi * k / rays;
    const double ux = std::cos(a), uy = std::sin(a);
    for (int i = 0; i < n; ++i) {
      const double r = r0 - search + i * step;
      prof[i] = bilinear(f, c0.x + r * ux, c0.y + r * uy);
    }
    const double mid = 0.5 * (prof.front() + prof.back());
    const bool rising = prof.back() > prof.front();
    // The crossing nearest r0 (a blurred step crosses once).
    double best_r = 0, best_d = 1e9;
    for (int i = 0; i + 1 < n; ++i) {
      const double a0 = prof[i] - mid, a1 = prof[i + 1] - mid;
      if ((rising && a0 < 0 && a1 >= 0) || (!rising && a0 > 0 && a1 <= 0)) {
        const double r = r0 - search + (i + a0 / (a0 - a1)) * step;
        if (std::abs(r - r0) < best_d) {
          best_d = std::abs(r - r0);
          best_r = r;
        }
      }
    }
    if (best_d > search) continue;
    pts.emplace_back(static_cast<float>(c0.x + best_r * ux), static_cast<float>(c0.y + best_r * uy));
  }
  return pts;
}

inline cv::Point2d fit_centre(const std::vector<cv::Point2f>& pts) {
  const cv::RotatedRect e = cv::fitEllipse(pts);
  return {e.center.x, e.center.y};
}

inline cv::Point2d edge_centre(const cv::Mat& img, cv::Point2d c0, double r0, double search = 3.0) {
  return fit_centre(edge_points(img, c0, r0, search));
}

}  // namespace sta::test
