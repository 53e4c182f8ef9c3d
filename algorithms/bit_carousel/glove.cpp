// Stage "glove" of the Bit Carousel localizer (stages.hpp): the glove's offset from its marks.
#include "algorithms/bit_carousel/stages.hpp"
#include "algorithms/common/edge_circle.hpp"
#include "algorithms/geometry/camera_projection.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sta::bit_carousel {

GloveResult refine_glove(const cv::Mat& radiance, const cv::Mat& invalid, const CameraModel& cam,
                         const BitCarouselModel& model, const CirclePnpSolution& pose, const ExpectedBoltSize& bolt_size) {
  GloveResult g;
  const Pose& T = pose.T_cam_target;
  const Eigen::Vector3d g0 = model.glove_nominal_center_m;
  const Eigen::Vector3d gc = T * g0;
  if (gc.z() <= 0) {
    g.problem = "the glove is behind the camera";
    return g;
  }
  const double f = 0.5 * (cam.fx + cam.fy);
  const double px_per_m = f / gc.z();
  const Eigen::Vector2d center_px = project_point<double>(cam, gc);
  const double mark_r = model.glove_mark_radius_m * px_per_m;
  const double reach = model.glove_face_radius_m + std::sqrt(2.0) * model.glove_mechanical_error_m + model.glove_mark_radius_m;
  const int half = static_cast<int>(std::ceil(reach * px_per_m + 3.0 * bolt_size.blur_px));
  const cv::Rect roi = cv::Rect(static_cast<int>(center_px.x()) - half, static_cast<int>(center_px.y()) - half, 2 * half + 1,
                                2 * half + 1) &
                       cv::Rect(0, 0, radiance.cols, radiance.rows);
  if (roi.width < 8 || roi.height < 8) {
    g.problem = "the glove is out of the field of view";
    return g;
  }
  // The marks' nominal positions for the estimated pose.
  const double e = bolt_size.blur_px;
  std::vector<Eigen::Vector3d> marks3;
  std::vector<Eigen::Vector2d> pred;
  CirclePnpOptions po;  // ellipse centre
  po.distortion = DistortionHandling::kInModel;  // the marks are measured in distorted pixels
  for (const auto& o : model.glove_mark_offsets_m) {
    marks3.emplace_back(g0.x() + o.x(), g0.y() + o.y(), g0.z());
    CircleFeature cf;
    cf.center_target = marks3.back();
    cf.radius_m = model.glove_mark_radius_m;
    pred.push_back(circle_feature_prediction(cam, cf, T, po));
  }
  // A blob filter tuned to a mark (Laplacian of Gaussian at the mark's scale, sign flipped
  // so bright marks respond positively) on the log radiance. No albedo threshold: the
  // glove's specular sheen and sky light change the mark/face ratio, not the blob shape.
  const double blob_sigma = std::sqrt(0.5 * mark_r * mark_r + e * e);
  // The marks move together with the glove: the offset of the whole pattern that best
  // explains the response, searched over the glove's mechanical tolerance (both axes at
  // their limit) plus the edge spread. Each mark then refines on its own edges.
  const double search = std::sqrt(2.0) * model.glove_mechanical_error_m * px_per_m + e;
  const int ns = static_cast<int>(std::ceil(search));
  // The response is read only within ns of each predicted mark (bilinear: one more pixel),
  // so it is filtered only there. Values equal those of filtering the whole glove window:
  // the blur of a sub-matrix reads the real pixels around it (BORDER_REPLICATE only at the
  // image's edge, as before), and the Laplacian gets one pixel of margin, clipped to the
  // glove window so that its reflected border there is the one it had.
  cv::Mat response(roi.size(), CV_32F, cv::Scalar(0));
  for (const auto& p : pred) {
    const int cx = static_cast<int>(std::floor(p.x())) - roi.x, cy = static_cast<int>(std::floor(p.y())) - roi.y;
    const cv::Rect local = cv::Rect(cx - ns - 1, cy - ns - 1, 2 * ns + 4, 2 * ns + 4) & cv::Rect(0, 0, roi.width, roi.height);
    if (local.empty()) continue;
    const cv::Rect padded =
        cv::Rect(local.x - 1, local.y - 1, local.width + 2, local.height + 2) & cv::Rect(0, 0, roi.width, roi.height);
    // On the log radiance: a mark's step over the glove face is the same in sun and in the
    // arm's shadow, so a shadow across the glove does not let the sunlit marks outvote the
    // shaded ones in the pattern search.
    cv::Mat log_rad, smooth, lap;
    cv::max(radiance(padded + roi.tl()), 1e-12, log_rad);
    cv::log(log_rad, log_rad);
    cv::GaussianBlur(log_rad, smooth, cv::Size(0, 0), blob_sigma, blob_sigma, cv::BORDER_REPLICATE);
    cv::Laplacian(smooth, lap, CV_32F, 3);
    lap(local - padded.tl()).convertTo(response(local), CV_32F, -1.0);
  }
  auto resp = [&](const Eigen::Vector2d& p) {
    const auto v = sample_bilinear(response, p.x() - roi.x, p.y() - roi.y);
    return v ? static_cast<double>(*v) : 0.0;
  };
  double best_score = -1e300;
  Eigen::Vector2d shift = Eigen::Vector2d::Zero();
  for (int dy = -ns; dy <= ns; ++dy)
    for (int dx = -ns; dx <= ns; ++dx) {
      if (dx * dx + dy * dy > search * search) continue;
      double sc = 0.0;
      for (const auto& p : pred) sc += resp(p + Eigen::Vector2d(dx, dy));
      if (sc > best_score) {
        best_score = sc;
        shift = Eigen::Vector2d(dx, dy);
      }
    }
  std::vector<GloveMarkMatch> matches;
  for (size_t k = 0; k < pred.size(); ++k) {
    EdgeCircleOptions eo;
    eo.r_min_px = 0.4 * mark_r;
    eo.r_max_px = std::min(1.6 * mark_r + e, 1.7 * mark_r + 1.0);  // the next mark is 3.5 mark radii away
    eo.polarity = -1;
    eo.rays = std::clamp(static_cast<int>(std::lround(std::numbers::pi * mark_r)), 16, 64);
    eo.min_edge_points = 8;
    eo.model_band_max_px = 3.0 * e + 2.0;
    const auto ec = refine_edge_circle(radiance, invalid, pred[k] + shift, eo, nullptr);
    if (!ec || (ec->ellipse.center - pred[k] - shift).norm() > mark_r) continue;
    const double r_fit = std::sqrt(ec->ellipse.semi_major * ec->ellipse.semi_minor);
    if (r_fit < 0.5 * mark_r * std::sqrt(bolt_size.min_axis_ratio) || r_fit > 1.5 * mark_r + e) continue;
    matches.push_back({static_cast<int>(k), pred[k], ec->ellipse.center,
                       std::sqrt(std::max(0.0, 0.5 * ec->center_covariance.trace()))});
  }
  // All marks move together: a match whose shift disagrees with the median by more than a
  // mark radius belongs to something else.
  if (matches.size() >= 2) {
    std::vector<double> sx, sy;
    for (const auto& m : matches) {
      sx.push_back(m.detected_px.x() - m.predicted_px.x());
      sy.push_back(m.detected_px.y() - m.predicted_px.y());
    }
    std::nth_element(sx.begin(), sx.begin() + static_cast<std::ptrdiff_t>(sx.size() / 2), sx.end());
    std::nth_element(sy.begin(), sy.begin() + static_cast<std::ptrdiff_t>(sy.size() / 2), sy.end());
    const Eigen::Vector2d med(sx[sx.size() / 2], sy[sy.size() / 2]);
    std::erase_if(matches, [&](const GloveMarkMatch& m) { return (m.detected_px - m.predicted_px - med).norm() >= mark_r; });
  }
  // The marks are a few pixels apart on one plane, so a glove offset shifts them all by the
  // same vector to well under their noise. A mark whose shift disagrees with the others' mean
  // by more than max(0.3 px, 6 sigma) was pulled by something else (a shadow edge across it,
  // a glint): leave it out, worst first, while three or more remain.
  while (matches.size() >= 3) {
    size_t worst = 0;
    double worst_excess = 0.0;
    for (size_t i = 0; i < matches.size(); ++i) {
      Eigen::Vector2d others = Eigen::Vector2d::Zero();
      double var_others = 0.0;
      for (size_t j = 0; j < matches.size(); ++j)
        if (j != i) {
          others += matches[j].detected_px - matches[j].predicted_px;
          var_others += matches[j].sigma_px * matches[j].sigma_px;
        }
      const double n = static_cast<double>(matches.size() - 1);
      others /= n;
      const double tol = std::max(0.3, 6.0 * std::sqrt(matches[i].sigma_px * matches[i].sigma_px + var_others / (n * n)));
      const double excess = (matches[i].detected_px - matches[i].predicted_px - others).norm() / tol;
      if (excess > worst_excess) {
        worst_excess = excess;
        worst = i;
      }
    }
    if (worst_excess <= 1.0) break;
    matches.erase(matches.begin() + static_cast<std::ptrdiff_t>(worst));
  }
  g.marks = matches;
  // One mark alone cannot be told from a glint: two or more that move together can.
  if (matches.size() < 2) {
    g.problem = "only " + std::to_string(matches.size()) + " of " + std::to_string(pred.size()) +
                " glove marks were found near their expected positions";
    return g;
  }
  // Glove centre offset in the target's x/y (the glove face plane): Gauss-Newton on the
  // marks' predicted ellipse centres, which turns the pixel shift into metres with the
  // intrinsics, the distortion and the estimated depth.
  auto predict = [&](const CameraModel& c, const Pose& Tp, const GloveMarkMatch& m, const Eigen::Vector2d& off) {
    CircleFeature cf;
    cf.center_target = marks3[static_cast<size_t>(m.mark)] + Eigen::Vector3d(off.x(), off.y(), 0.0);
    cf.radius_m = model.glove_mark_radius_m;
    return circle_feature_prediction(c, cf, Tp, po);
  };
  Eigen::Matrix2d JtJ = Eigen::Matrix2d::Zero();
  double ss = 0.0;
  auto solve_offset = [&](const CameraModel& c, const Pose& Tp, Eigen::Vector2d o) {
    for (int it = 0; it < 8; ++it) {
      JtJ.setZero();
      Eigen::Vector2d Jtr = Eigen::Vector2d::Zero();
      ss = 0.0;
      for (const auto& m : matches) {
        const Eigen::Vector2d r = predict(c, Tp, m, o) - m.detected_px;
        Eigen::Matrix2d J;
        constexpr double h = 1e-6;
        for (int a = 0; a < 2; ++a) {
          Eigen::Vector2d dp = o;
          dp[a] += h;
          J.col(a) = (predict(c, Tp, m, dp) - predict(c, Tp, m, o)) / h;
        }
        JtJ += J.transpose() * J;
        Jtr += J.transpose() * r;
        ss += r.squaredNorm();
      }
      const Eigen::Vector2d step = -JtJ.ldlt().solve(Jtr);
      o += step;
      if (step.norm() < 1e-12) break;
    }
    return o;
  };
  const Eigen::Vector2d o = solve_offset(cam, T, Eigen::Vector2d::Zero());
  const double dof = std::max(1.0, 2.0 * static_cast<double>(matches.size()) - 2.0);
  const Eigen::Matrix2d cov_marks = JtJ.inverse() * (matches.size() > 1 ? ss / dof : 1.0);
  // The offset is measured relative to the pose: the pose's own error carries into it, and
  // so do the intrinsics, directly and through the pose (total derivative along
  // d(pose)/d(intrinsics)). Central differences of the re-solved offset.
  Eigen::Matrix<double, 2, 6> d_dpose, d_dintr;
  for (int k = 0; k < 6; ++k) {
    Eigen::Matrix<double, 6, 1> dx = Eigen::Matrix<double, 6, 1>::Zero();
    dx[k] = 1e-5;  // rad or m
    d_dpose.col(k) = (solve_offset(cam, perturb_pose(T, dx), o) - solve_offset(cam, perturb_pose(T, -dx), o)) / 2e-5;
    const double h = kIntrinsicDiffStep[static_cast<size_t>(k)];
    const Eigen::Matrix<double, 6, 1> dT = pose.d_pose_d_intrinsics.col(k) * h;
    d_dintr.col(k) = (solve_offset(perturb_intrinsic(cam, k, h), perturb_pose(T, dT), o) -
                      solve_offset(perturb_intrinsic(cam, k, -h), perturb_pose(T, -dT), o)) /
                     (2.0 * h);
  }
  g.offset_m = o;
  g.cov_calibration_m2 = d_dintr * cam.calibration_sigma.covariance() * d_dintr.transpose();
  g.cov_m2 = cov_marks + d_dpose * pose.measurement_covariance * d_dpose.transpose() + g.cov_calibration_m2;
  for (auto& m : g.marks) m.predicted_px = predict(cam, T, m, Eigen::Vector2d::Zero());
  return g;
}

}  // namespace sta::bit_carousel
