// Typed form of the interface control data (../shared/icd). Pure data: no I/O.
// Loading and validation live in protocol/icd; everything here is plain values
// so that algorithms, simulators and the daemon share one definition.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sta {

using Pose = Eigen::Isometry3d;  // T_a_b maps coordinates in frame b into frame a

struct Material {
  double albedo = 0.0;
  double specular = 0.0;
  double roughness = 1.0;
};

// camera/sta_reference_camera.yaml calibration_uncertainty: the 1-sigma error of the bench
// calibration. The written intrinsics differ from the real camera's by about this much, an
// error no localizer can measure; it only propagates into the pose covariance. All zero
// when the file states none.
struct CalibrationUncertainty {
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels
  double k1 = 0, k2 = 0;
  [[nodiscard]] bool any() const { return fx > 0 || fy > 0 || cx > 0 || cy > 0 || k1 > 0 || k2 > 0; }
  // Covariance of (fx, fy, cx, cy, k1, k2): fx and fy err together (one focal length,
  // correlation 1, as the ICD says), the rest independently.
  [[nodiscard]] Eigen::Matrix<double, 6, 6> covariance() const;
};

// camera/sta_reference_camera.yaml
struct CameraModel {
  std::string name;
  int width = 0;
  int height = 0;
  double pixel_pitch_um = 0.0;
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels, (0,0) = centre of the top-left pixel
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;  // OpenCV order on normalised coordinates
  CalibrationUncertainty calibration_sigma;
  // optics
  double focal_length_mm = 0.0;
  double f_number = 0.0;
  double focus_distance_m = 0.0;
  double diffraction_psf_sigma_px = 0.0;
  // sensor
  int bit_depth = 12;
  double black_level_dn = 0.0;
  double full_well_e = 0.0;
  double gain_e_per_dn = 1.0;
  double read_noise_e = 0.0;
  double dark_current_e_per_s = 0.0;
  double prnu_rms = 0.0;
  double exposure_min_us = 0.0;
  double exposure_max_us = 0.0;
  // vignetting V(r) = 1 + a1 r^2 + a2 r^4, r normalised by the half-diagonal
  double vignetting_a1 = 0.0;
  double vignetting_a2 = 0.0;
  // photometry
  double sun_albedo1_e_per_s = 0.0;
  double sky_fraction = 0.0;

  [[nodiscard]] int max_dn() const { return (1 << bit_depth) - 1; }
  [[nodiscard]] double half_diagonal_px() const;
  [[nodiscard]] double vignetting_at(double x_px, double y_px) const;
  // Defocus blur-circle diameter on the sensor (pixels) for a point at depth z (m).
  [[nodiscard]] double defocus_blur_px(double z_m) const;
};

struct Tool {
  Pose T_flange_tool = Pose::Identity();
};

// arm/hand_eye.yaml
struct HandEye {
  Pose T_flange_cam = Pose::Identity();
  std::map<std::string, Tool> tools;
  Eigen::Vector3d grasped_tube_axis_from = Eigen::Vector3d::Zero();
  Eigen::Vector3d grasped_tube_axis_to = Eigen::Vector3d::Zero();
  double grasped_tube_radius_m = 0.0;
};

struct Viewpoint {
  double distance_m = 0.0;
  double roll_deg = 0.0;
};

struct PriorError {
  double translation_m = 0.0;
  double rotation_deg = 0.0;  // for rga: axis_deg
};

// One target's entry in arm/viewpoints.yaml.
struct TargetViewpoints {
  std::string tool;
  std::string aim;  // "" = target origin; "glove" or "slot" otherwise
  std::map<std::string, Viewpoint> named;  // far / intermediate / close
  std::map<std::string, PriorError> prior_error;  // by viewpoint name ("far"), or "" for rga
  // rga multi-view
  double camera_distance_m = 0.0;
  std::vector<double> views_deg;
};

struct ViewpointSet {
  std::map<std::string, TargetViewpoints> targets;
};

// targets/bit_carousel.yaml
struct BoltRing {
  double ring_radius_m = 0.0;
  double z_m = 0.0;
  std::vector<double> angles_deg;
};

struct BitCarouselModel {
  std::map<std::string, Material> materials;
  double face_radius_m = 0, face_z_m = 0;
  double hub_radius_m = 0, hub_z_m = 0;
  double hub_rotation_nominal_deg = 0, hub_rotation_tolerance_deg = 0;
  double bolt_head_radius_m = 0, bolt_socket_radius_m = 0, bolt_head_height_m = 0;
  BoltRing static_bolts;
  BoltRing dynamic_bolts;
  double station_radius_m = 0;
  BoltRing stations;
  Eigen::Vector3d glove_nominal_center_m = Eigen::Vector3d::Zero();
  double glove_face_radius_m = 0;
  double glove_mechanical_error_m = 0;
  double glove_mark_radius_m = 0;
  std::vector<Eigen::Vector2d> glove_mark_offsets_m;

  // Bolt centres (head top plane) in the target frame.
  [[nodiscard]] std::vector<Eigen::Vector3d> static_bolt_centers() const;
  [[nodiscard]] std::vector<Eigen::Vector3d> dynamic_bolt_centers(double hub_rotation_deg) const;
};

// targets/os_container.yaml
struct SlotRing {
  double ring_radius_m = 0.0;
  std::vector<double> angles_deg;
};

struct OsPlate {
  Eigen::Vector2d center_m = Eigen::Vector2d::Zero();
  Eigen::Vector2d size_m = Eigen::Vector2d::Zero();
  double angle_deg = 0.0;
};

struct OsContainerModel {
  std::map<std::string, Material> materials;
  double face_radius_m = 0, curvature_radius_m = 0;
  double hole_radius_m = 0, chamfer_radius_m = 0, top_above_dome_m = 0;
  std::vector<SlotRing> slot_rings;
  double tube_cap_radius_m = 0, tube_core_radius_m = 0, tube_protrusion_m = 0;
  double distractor_head_radius_m = 0, distractor_socket_radius_m = 0, distractor_head_height_m = 0;
  BoltRing distractor_bolts;
  std::vector<OsPlate> plates;

  [[nodiscard]] double dome_z(double r_m) const { return -r_m * r_m / (2.0 * curvature_radius_m); }
  [[nodiscard]] int slot_count() const;
  // Centre of slot i's boss top in the target frame.
  [[nodiscard]] Eigen::Vector3d slot_center(int index) const;
};

// targets/rga.yaml
struct RgaModel {
  std::map<std::string, Material> materials;
  double tube_radius_m = 0, tube_from_x_m = 0, tube_to_x_m = 0;
  std::string tube_end_cap;
  double glove_radius_m = 0, glove_from_x_m = 0, glove_to_x_m = 0;
  Eigen::Vector3d grasp_point_m = Eigen::Vector3d::Zero();
  double max_axis_inclination_deg = 0;
  double max_partially_buried_m = 0;
};

// targets/os_lid.yaml and targets/workbench.yaml
struct TagMarker {
  int id = 0;
  Eigen::Vector3d center_m = Eigen::Vector3d::Zero();
  double size_m = 0.0;
};

struct TagBoardModel {
  std::string name;
  std::string family;
  std::vector<TagMarker> tags;
  double background_albedo = 0.0;
  std::optional<Eigen::Vector3d> tube_rest_center_m;  // workbench only
};

// The whole ICD folder.
struct Icd {
  CameraModel camera;
  HandEye hand_eye;
  ViewpointSet viewpoints;
  BitCarouselModel bit_carousel;
  OsContainerModel os_container;
  RgaModel rga;
  TagBoardModel os_lid;
  TagBoardModel workbench;
};

inline constexpr std::array<const char*, 5> kTargetNames = {"bit_carousel", "os_container", "rga",
                                                            "os_lid", "workbench"};

}  // namespace sta
