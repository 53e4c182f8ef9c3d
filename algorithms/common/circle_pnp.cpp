#include "algorithms/common/circle_pnp.hpp"

#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <opencv2/calib3d.hpp>

#include <Eigen/Dense>

#include <array>
#include <cmath>
#include <stdexcept>

namespace sta {

std::string to_string(CenterModel m) { return m == CenterModel::kEllipseCenter ? "ellipse-centre" : "point-projection"; }
std::string to_string(DistortionHandling d) {
  return d == DistortionHandling::kInModel ? "distortion-in-model" : "undistorted-points";
}

namespace {

// Centre of the image ellipse of a circle (centre c, plane basis u, v, radius r; camera
// frame) in normalised coordinates: the conic M = H^-T diag(1, 1, -r^2) H^-1 with
// H = [u v c] has its centre at -M22^-1 m. Templated for Ceres' automatic derivatives.
template <typename T>
Eigen::Matrix<T, 2, 1> ellipse_center(const Eigen::Matrix<T, 3, 1>& c, const Eigen::Matrix<T, 3, 1>& u,
                                      const Eigen::Matrix<T, 3, 1>& v, double r) {
  Eigen::Matrix<T, 3, 3> H;
  H.col(0) = u;
  H.col(1) = v;
  H.col(2) = c;
  const Eigen::Matrix<T, 3, 3> Hi = H.inverse();
  Eigen::Matrix<T, 3, 3> Cd = Eigen::Matrix<T, 3, 3>::Zero();
  Cd(0, 0) = T(1.0);
  Cd(1, 1) = T(1.0);
  Cd(2, 2) = T(-r * r);
  const Eigen::Matrix<T, 3, 3> M = Hi.transpose() * Cd * Hi;
  const T det = M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0);
  const T mx = M(0, 2), my = M(1, 2);
  return {-(M(1, 1) * mx - M(0, 1) * my) / det, -(-M(1, 0) * mx + M(0, 0) * my) / det};
}

template <typename T>
Eigen::Matrix<T, 2, 1> predict(const CameraModel& cam, const CircleFeature& f, const Eigen::Matrix<T, 3, 3>& R,
                               const Eigen::Matrix<T, 3, 1>& t, const CirclePnpOptions& opt) {
  const Eigen::Matrix<T, 3, 1> pc = R * f.center_target.cast<T>() + t;
  Eigen::Matrix<T, 2, 1> n;
  if (opt.center_model == CenterModel::kEllipseCenter && f.radius_m > 0) {
    const Eigen::Vector3d nt = f.normal_target.normalized();
    const Eigen::Vector3d ut = nt.unitOrthogonal();
    const Eigen::Vector3d vt = nt.cross(ut);
    n = ellipse_center<T>(pc, R * ut.cast<T>(), R * vt.cast<T>(), f.radius_m);
  } else {
    n = Eigen::Matrix<T, 2, 1>(pc.x() / pc.z(), pc.y() / pc.z());
  }
  if (opt.distortion == DistortionHandling::kInModel) return normalized_to_pixel(cam, distort_normalized(cam, n));
  return normalized_to_pixel(cam, n);
}

bool has_full_covariance(const CircleFeature& f) { return !f.covariance_px.isZero(0.0); }

struct Residual {
  const CameraModel* cam;
  const CircleFeature* f;
  CirclePnpOptions opt;
  Eigen::Matrix3d R0;  // the pose is exp(delta) * R0: a left perturbation in the camera frame
  bool full = false;   // f->covariance_px in use (W below); else the isotropic sigma_px
  Eigen::Matrix2d W = Eigen::Matrix2d::Identity();

  template <typename T>
  bool operator()(const T* delta, const T* t, T* res) const {
    T Rd[9];
    ceres::AngleAxisToRotationMatrix(delta, ceres::ColumnMajorAdapter3x3(Rd));
    Eigen::Matrix<T, 3, 3> Rdm;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) Rdm(r, c) = Rd[c * 3 + r];
    const Eigen::Matrix<T, 3, 3> R = Rdm * R0.cast<T>();
    const Eigen::Matrix<T, 3, 1> tv(t[0], t[1], t[2]);
    const Eigen::Matrix<T, 2, 1> p = predict<T>(*cam, *f, R, tv, opt);
    const Eigen::Vector2d& m = opt.distortion == DistortionHandling::kInModel ? f->measured_px : f->measured_undist_px;
    if (full) {
      const T dx = p.x() - T(m.x()), dy = p.y() - T(m.y());
      res[0] = T(W(0, 0)) * dx + T(W(0, 1)) * dy;
      res[1] = T(W(1, 0)) * dx + T(W(1, 1)) * dy;
      return true;
    }
    res[0] = (p.x() - T(m.x())) / T(f->sigma_px);
    res[1] = (p.y() - T(m.y())) / T(f->sigma_px);
    return true;
  }
};

// Whitened residuals of every feature at a fixed pose for camera `c`. The measurement enters
// as the distorted pixel the detector saw (`distorted`); with undistorted points it is
// undistorted with `c` itself, as the localizer would have done with that camera.
Eigen::VectorXd residuals_for_camera(const CameraModel& c, std::span<const CircleFeature> features,
                                     const std::vector<Eigen::Vector2d>& distorted, const Pose& T, const CirclePnpOptions& opt) {
  Eigen::VectorXd r(2 * static_cast<Eigen::Index>(features.size()));
  for (size_t i = 0; i < features.size(); ++i) {
    const Eigen::Vector2d p = predict<double>(c, features[i], T.linear(), T.translation(), opt);
    const Eigen::Vector2d m = opt.distortion == DistortionHandling::kInModel ? distorted[i] : undistort_pixel(c, distorted[i]);
    r.segment<2>(2 * static_cast<Eigen::Index>(i)) =
        has_full_covariance(features[i]) ? Eigen::Vector2d(feature_whitening(features[i]) * (p - m))
                                         : Eigen::Vector2d((p - m) / features[i].sigma_px);
  }
  return r;
}

// d(whitened residuals)/d(fx, fy, cx, cy, k1, k2) at a fixed pose, by central differences.
Eigen::MatrixXd residual_intrinsics_jacobian(const CameraModel& cam, std::span<const CircleFeature> features, const Pose& T,
                                             const CirclePnpOptions& opt) {
  std::vector<Eigen::Vector2d> distorted;
  for (const auto& f : features) {
    if (opt.distortion == DistortionHandling::kInModel) {
      distorted.push_back(f.measured_px);
    } else {  // the distorted pixel that undistorts to exactly what the solver used
      const Eigen::Vector2d n((f.measured_undist_px.x() - cam.cx) / cam.fx, (f.measured_undist_px.y() - cam.cy) / cam.fy);
      distorted.push_back(normalized_to_pixel(cam, distort_normalized(cam, n)));
    }
  }
  Eigen::MatrixXd R(2 * static_cast<Eigen::Index>(features.size()), 6);
  for (int k = 0; k < 6; ++k) {
    const double h = kIntrinsicDiffStep[static_cast<size_t>(k)];
    R.col(k) = (residuals_for_camera(perturb_intrinsic(cam, k, h), features, distorted, T, opt) -
                residuals_for_camera(perturb_intrinsic(cam, k, -h), features, distorted, T, opt)) /
               (2.0 * h);
  }
  return R;
}

}  // namespace

Eigen::Matrix2d feature_whitening(const CircleFeature& f) {
  if (!has_full_covariance(f)) return Eigen::Matrix2d::Identity() / f.sigma_px;
  // C = V L V^T, so W = L^-1/2 V^T gives W^T W = C^-1 (eigenvectors, not Cholesky: a corner
  // whose one edge is poorly fitted has a covariance too ill-conditioned for LLT's rounding).
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(0.5 * (f.covariance_px + f.covariance_px.transpose()));
  const Eigen::Vector2d ev = es.eigenvalues();
  if (!(ev.minCoeff() > 0) || !ev.allFinite())
    throw std::invalid_argument("circle_pnp: a feature's covariance_px is not positive definite");
  return ev.cwiseSqrt().cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
}

double whitened_norm2(const CircleFeature& f, const Eigen::Vector2d& r_px) {
  if (!has_full_covariance(f)) return r_px.squaredNorm() / (f.sigma_px * f.sigma_px);
  return (feature_whitening(f) * r_px).squaredNorm();
}

CameraModel perturb_intrinsic(CameraModel cam, int index, double delta) {
  switch (index) {
    case 0: cam.fx += delta; break;
    case 1: cam.fy += delta; break;
    case 2: cam.cx += delta; break;
    case 3: cam.cy += delta; break;
    case 4: cam.k1 += delta; break;
    case 5: cam.k2 += delta; break;
    default: throw std::invalid_argument("perturb_intrinsic: index " + std::to_string(index) + " is not 0..5");
  }
  return cam;
}

Pose perturb_pose(const Pose& T, const Eigen::Matrix<double, 6, 1>& dx) {
  return make_pose(pose_from_rotvec(dx.head<3>(), Eigen::Vector3d::Zero()).linear() * T.linear(), T.translation() + dx.tail<3>());
}

Eigen::Vector2d circle_feature_prediction(const CameraModel& cam, const CircleFeature& f, const Pose& T,
                                          const CirclePnpOptions& opt) {
  return predict<double>(cam, f, T.linear(), T.translation(), opt);
}

std::optional<Pose> circle_pnp_initial(const CameraModel& cam, std::span<const CircleFeature> features) {
  if (features.size() < 4) return std::nullopt;
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (const auto& f : features) {
    obj.emplace_back(f.center_target.x(), f.center_target.y(), f.center_target.z());
    const Eigen::Vector2d n = undistort_to_normalized(cam, f.measured_px);
    img.emplace_back(n.x(), n.y());
  }
  const cv::Matx33d K = cv::Matx33d::eye();
  for (const int method : {cv::SOLVEPNP_SQPNP, cv::SOLVEPNP_IPPE}) {
    cv::Mat rvec, tvec;
    bool ok = false;
    try {
      ok = cv::solvePnP(obj, img, K, cv::noArray(), rvec, tvec, false, method);
    } catch (const cv::Exception&) {
      ok = false;  // IPPE rejects non-planar sets; SQPnP rejects degenerate ones
    }
    if (!ok) continue;
    const Eigen::Vector3d rv(rvec.at<double>(0), rvec.at<double>(1), rvec.at<double>(2));
    const Eigen::Vector3d tv(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
    const Pose T = pose_from_rotvec(rv, tv);
    bool in_front = true;
    for (const auto& f : features) in_front &= (T * f.center_target).z() > 0;
    if (in_front && T.matrix().allFinite()) return T;
  }
  return std::nullopt;
}

std::optional<CirclePnpSolution> circle_pnp_refine(const CameraModel& cam, std::span<const CircleFeature> features,
                                                   const Pose& T0, const CirclePnpOptions& opt) {
  if (features.size() < 3) return std::nullopt;
  Eigen::Matrix3d R0 = T0.linear();
  double delta[3] = {0, 0, 0};
  double t[3] = {T0.translation().x(), T0.translation().y(), T0.translation().z()};

  auto build = [&](ceres::Problem& problem, const Eigen::Matrix3d& R) {
    for (const auto& f : features) {
      const bool full = has_full_covariance(f);
      auto* cost = new ceres::AutoDiffCostFunction<Residual, 2, 3, 3>(
          new Residual{&cam, &f, opt, R, full, full ? feature_whitening(f) : Eigen::Matrix2d::Identity()});
      problem.AddResidualBlock(cost, nullptr, delta, t);
    }
  };
  CirclePnpSolution sol;
  {
    ceres::Problem problem;
    build(problem, R0);
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = opt.max_iterations;
    so.function_tolerance = 1e-14;
    so.parameter_tolerance = 1e-14;
    so.gradient_tolerance = 1e-14;
    so.num_threads = 1;
    so.logging_type = ceres::SILENT;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    sol.converged = summary.termination_type == ceres::CONVERGENCE;
    if (summary.termination_type == ceres::FAILURE) return std::nullopt;
  }
  // Re-linearise at the solution (delta = 0) for the covariance.
  R0 = pose_from_rotvec(Eigen::Vector3d(delta[0], delta[1], delta[2]), Eigen::Vector3d::Zero()).linear() * R0;
  delta[0] = delta[1] = delta[2] = 0.0;
  ceres::Problem problem;
  build(problem, R0);
  double cost = 0.0;
  std::vector<double> res;
  ceres::CRSMatrix jac;
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = {delta, t};
  problem.Evaluate(eo, &cost, &res, nullptr, &jac);
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(jac.num_rows, jac.num_cols);
  for (int r = 0; r < jac.num_rows; ++r)
    for (int k = jac.rows[static_cast<size_t>(r)]; k < jac.rows[static_cast<size_t>(r) + 1]; ++k)
      J(r, jac.cols[static_cast<size_t>(k)]) = jac.values[static_cast<size_t>(k)];
  const Eigen::Matrix<double, 6, 6> JtJ = J.transpose() * J;
  Eigen::FullPivLU<Eigen::Matrix<double, 6, 6>> lu(JtJ);
  if (!lu.isInvertible()) return std::nullopt;
  sol.T_cam_target = make_pose(R0, Eigen::Vector3d(t[0], t[1], t[2]));
  sol.crb = lu.inverse();
  sol.chi2 = 2.0 * cost;
  sol.dof = static_cast<int>(2 * features.size()) - 6;
  const double s2 = sol.dof > 0 ? sol.chi2 / sol.dof : 1.0;
  sol.measurement_covariance = sol.crb * std::max(1.0, s2);
  // Calibration: the optimum x(theta) of sum r(x, theta)^2 moves with the intrinsics by
  // implicit differentiation of the normal equations, dx/dtheta = -(J^T J)^-1 J^T dr/dtheta
  // (J, r whitened); the written intrinsics are off from the real ones by Sigma_theta.
  sol.d_pose_d_intrinsics = -sol.crb * J.transpose() * residual_intrinsics_jacobian(cam, features, sol.T_cam_target, opt);
  sol.calibration_covariance =
      sol.d_pose_d_intrinsics * cam.calibration_sigma.covariance() * sol.d_pose_d_intrinsics.transpose();
  sol.covariance = sol.measurement_covariance + sol.calibration_covariance;
  double ss = 0.0;
  for (size_t i = 0; i < features.size(); ++i) {
    const Eigen::Vector2d w(res[2 * i], res[2 * i + 1]);
    const Eigen::Vector2d r = has_full_covariance(features[i])
                                  ? Eigen::Vector2d(feature_whitening(features[i]).inverse() * w)
                                  : Eigen::Vector2d(w * features[i].sigma_px);
    sol.residuals_px.push_back(r);
    ss += r.squaredNorm();
  }
  sol.rms_px = std::sqrt(ss / static_cast<double>(features.size()));
  return sol;
}

void adopt_pose_solution(PoseEstimate& L, const CirclePnpSolution& s) {
  L.T_cam_target = s.T_cam_target;
  L.covariance = s.covariance;
  L.covariance_measurement = s.measurement_covariance;
  L.covariance_calibration = s.calibration_covariance;
  L.crb = s.crb;
  L.reprojection_rms_px = s.rms_px;
  L.chi2_per_dof = s.dof > 0 ? s.chi2 / s.dof : 0.0;
}

}  // namespace sta
