// Ray tracer for the analytic scenes of scene.hpp, seen through the ICD camera model
// (every pixel's ray goes through the inverse of the lens distortion), with adaptive
// supersampling, soft sun shadows (arm and camera housing included), Lambert + normalised
// Blinn-Phong materials, sky light, depth-dependent defocus and vignetting.
// Output is the noise-free sensor irradiance in electrons per second; sensor.hpp exposes it.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "simulators/render/scene.hpp"

#include <opencv2/core.hpp>

#include <memory>
#include <optional>

namespace sta::render {

// Undistorted normalised coordinates of every pixel corner (pixel (x, y) spans the corners
// (x, y)..(x + 1, y + 1), corner (i, j) at pixel coordinates (i - 0.5, j - 0.5)). Built once
// per camera model: it is the costly part of the inverse distortion.
struct RayTable {
  int width = 0, height = 0;
  std::vector<float> nxy;  // (width + 1) * (height + 1) * 2
  [[nodiscard]] const float* corner(int i, int j) const {
    return &nxy[(static_cast<size_t>(j) * static_cast<size_t>(width + 1) + static_cast<size_t>(i)) * 2];
  }
};
std::shared_ptr<const RayTable> make_ray_table(const CameraModel& cam, int threads = 1);

// The ray table of `cam` from that of a nearby camera `base` (same size; intrinsics and
// distortion off by calibration-residual sizes): the difference of the two tables is smooth,
// so it is solved exactly on a grid every 8 corners and interpolated bilinearly (1.5e-4 px
// from make_ray_table(cam) at 3 sigma, about the float storage's own rounding; tested), at a
// small fraction of a full table's cost.
std::shared_ptr<const RayTable> derive_ray_table(const RayTable& base_rays, const CameraModel& base,
                                                 const CameraModel& cam, int threads = 1);

// The arm as a shadow caster (never seen by the camera): a box around the camera and a
// cylinder for the tool and wrist from the flange back past the camera.
struct ArmOccluders {
  bool enabled = true;
  Pose T_cam_flange = Pose::Identity();  // from the hand-eye model
  double housing_half_m[3] = {0.045, 0.040, 0.060};  // camera frame x, y, z half extents
  double housing_offset_z_m = -0.040;                // housing centre behind the camera
  double link_radius_m = 0.035;
  double link_length_m = 0.60;                       // from the flange along -flange z
};

// The arm's shadow casters for a camera at T_scene_cam: the housing box, then the link
// cylinder (both invisible to the camera).
std::vector<Prim> arm_occluder_prims(const ArmOccluders& arm, const Pose& T_scene_cam);

// The sample tube held in the gripper during an OS insertion (arm/hand_eye.yaml grasped_tube):
// fixed to the flange like the arm (placed through ArmOccluders::T_cam_flange), but seen by
// the camera as well as casting shadows. A cylinder closed at both ends: the tip in `cap`, the
// wall and the gripper end in `side`.
struct HeldTube {
  bool enabled = false;
  Vec3 axis_from_flange_m = Vec3::Zero();  // gripper end, flange frame
  Vec3 axis_to_flange_m = Vec3::Zero();    // tip
  double radius_m = 0.0;
  Material cap, side;
};

// The simulator's tube wall: brushed metal (the ICD gives the tube no material of its own).
inline constexpr Material kHeldTubeSideMaterial{0.40, 0.50, 0.35};

// The held tube of the ICD, enabled: hand_eye.grasped_tube's axis and radius, the tip in the
// OS target's tube_cap material, the wall in `side`. Throws std::invalid_argument when the ICD
// gives no tube (zero radius or length) or the OS model no tube_cap material.
HeldTube held_tube_from_icd(const Icd& icd, const Material& side = kHeldTubeSideMaterial);

struct RenderOptions {
  bool blur = true;            // defocus + diffraction
  bool vignetting = true;
  int supersample = 8;         // n x n stratified samples in pixels whose corners disagree
  int threads = 1;
  cv::Rect roi;                // empty = the full sensor
  ArmOccluders arm;
  HeldTube held_tube;          // os_container captures only (the other tools hold no tube)
  // Uniform sky radiance (relative to an albedo-1 Lambertian facing the sun) where a ray
  // leaves the scene; 0 = black background.
  double background = 0.0;
  // One-bounce indirect light between the scene's discs and cylinder walls (effects: indirect).
  bool indirect = false;
};

struct RenderStats {
  double trace_ms = 0, blur_ms = 0, total_ms = 0;
  double indirect_ms = 0;   // building the indirect-light grids (part of trace_ms)
  int indirect_nodes = 0;
  long supersampled_pixels = 0;
};

struct Irradiance {
  cv::Mat e_per_s;  // CV_32F, noise-free electrons per second per pixel (no PRNU)
  cv::Mat depth_m;  // CV_32F, camera-frame z of the surface each pixel sees
  cv::Rect roi;     // where this image sits on the sensor
  RenderStats stats;
};

// Renders the scene seen from T_cam_scene (maps scene coordinates into the camera frame).
// Throws std::invalid_argument when the scene is entirely behind the camera.
Irradiance render_irradiance(const Scene& scene, const CameraModel& cam, const RayTable& rays,
                             const Pose& T_cam_scene, const RenderOptions& options);

// Whether the segment from `from` to `to` meets one of `prims` strictly between its ends
// (the renderer's own intersection code; `scene` supplies textures). For ground truth: a sight
// line from the camera, or a ray toward the sun.
bool segment_hits(const std::vector<Prim>& prims, const Scene& scene, const Vec3& from, const Vec3& to);

// Uniform Lambertian radiance filling the view: what a flat-field frame sees (vignetting only;
// the sensor adds PRNU).
Irradiance render_flat_irradiance(const CameraModel& cam, double relative_radiance, cv::Rect roi = {});

}  // namespace sta::render
