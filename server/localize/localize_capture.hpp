// "Localize a capture": frames -> preprocessing -> the target's localizer -> sta-result/1.
// The very code the daemon runs after an acquisition, the offline `sta-localize` and
// `sta-eval`: bit_carousel, os_container and the tag boards (os_lid, workbench). Targets
// whose localizer has not landed (rga) answer `failed` and say so.
#pragma once

#include "algorithms/bit_carousel/bit_carousel_localizer.hpp"
#include "algorithms/os_container/os_container_localizer.hpp"
#include "algorithms/preprocess/preprocessor.hpp"
#include "algorithms/tag_board/tag_board_localizer.hpp"
#include "protocol/capture/capture_format.hpp"

#include <opencv2/core.hpp>

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

namespace sta {

struct LocalizeOptions {
  bit_carousel::LocalizerOptions bit_carousel;
  os_container::LocalizerOptions os_container;
  tag_board::LocalizerOptions tag_board;  // os_lid and workbench
};

// The localizer options the ICD implies (arm/viewpoints.yaml prior_error far: the Bit
// Carousel's prior sigma, the OS container's prior bound).
LocalizeOptions localize_options_from_icd(const Icd& icd);

struct PreprocessedCapture {
  preprocess::PreprocessedImage image;  // view 0
  cv::Mat invalid;                      // CV_8U, non-zero where no frame measured the pixel
  double load_ms = 0, preprocess_ms = 0;
  double tables_ms = 0;  // of preprocess_ms: building the per-camera tables (0 when cached)
};

// View 0's images as preprocessing takes them: decoded from the capture's files
// (load_capture_images), or in the daemon the very frames it is archiving (16-bit PNG is
// lossless, so both hold the same values).
struct CaptureImages {
  std::vector<cv::Mat> frames;       // CV_16UC1 DN, the camera model's size, manifest order
  std::vector<double> exposures_us;  // per frame
  cv::Mat flat;                      // the raw flat-field frame; empty: the ICD vignetting
  double load_ms = 0;                // decoding them (0 for frames held in memory)
};

// Preprocessors whose per-camera tables (flat-field map, sensor model, remap) are built once
// per camera configuration and reused. Keyed on everything the tables depend on: every field
// of the camera model and the flat frame's pixels (compared exactly, a copy is kept); a lease
// for another configuration builds anew and drops the idle preprocessors of the old one.
// Thread safe: a preprocessor reuses its buffers, so each is lent to one caller at a time
// (callers that overlap get one each).
class PreprocessorCache {
  struct Entry;

 public:
  class Lease {
   public:
    Lease(Lease&&) noexcept;
    Lease& operator=(Lease&&) = delete;
    Lease(const Lease&) = delete;
    ~Lease();
    [[nodiscard]] preprocess::Preprocessor& operator*() const;
    [[nodiscard]] preprocess::Preprocessor* operator->() const { return &**this; }
    [[nodiscard]] bool reused() const { return reused_; }

   private:
    friend class PreprocessorCache;
    Lease(PreprocessorCache* cache, std::unique_ptr<Entry> entry, bool reused);
    PreprocessorCache* cache_;
    std::unique_ptr<Entry> entry_;
    bool reused_;
  };

  // idle_capacity: idle preprocessors kept (one per caller that overlaps another).
  explicit PreprocessorCache(size_t idle_capacity = 2);
  ~PreprocessorCache();
  PreprocessorCache(const PreprocessorCache&) = delete;
  PreprocessorCache& operator=(const PreprocessorCache&) = delete;

  // Throws preprocess::PreprocessError when the flat frame does not fit the camera.
  // tonemap_depth: the tonemapped output's (tonemap_depth_for the target).
  Lease lease(const CameraModel& camera, const cv::Mat& flat_dn, int tonemap_depth = CV_32F);

  struct Stats {
    size_t built = 0, reused = 0, idle = 0;
  };
  [[nodiscard]] Stats stats() const;

 private:
  void give_back(std::unique_ptr<Entry> entry);

  size_t idle_capacity_;
  mutable std::mutex mutex_;
  std::vector<std::unique_ptr<Entry>> idle_;  // oldest first
  size_t built_ = 0, reused_ = 0;
};

// Capture folders (holding capture.json) at or below `root`, sorted: a dataset. Throws
// CaptureError naming `root` when it is not a folder or holds no capture.
std::vector<std::filesystem::path> find_capture_dirs(const std::filesystem::path& root);

// Decodes view 0's frames and the flat field. Throws CaptureError naming the file when a
// frame cannot be decoded or does not fit the camera model.
CaptureImages load_capture_images(const Capture& capture);

// Preprocesses view 0's images; with a cache the preprocessor's tables are built once per
// camera configuration. Throws CaptureError naming the key when the images do not match the
// manifest or the camera model.
// The tonemapped image's depth a target's localizer takes: CV_8U for the tag boards
// (libapriltag reads 8 bits: the tonemapper's own 8-bit levels spare the chain a conversion of
// the whole frame), CV_32F for the others.
int tonemap_depth_for(const std::string& target);

PreprocessedCapture preprocess_images(const Capture& capture, const CaptureImages& images,
                                      PreprocessorCache* cache = nullptr);

// Both steps: what the offline tools run on a capture folder.
PreprocessedCapture preprocess_capture(const Capture& capture, PreprocessorCache* cache = nullptr);

struct LocalizeDetail {
  std::optional<bit_carousel::Localization> bit_carousel;
  std::optional<os_container::Localization> os_container;
  std::optional<tag_board::Localization> tag_board;  // os_lid or workbench
  double localize_ms = 0;
};

// Whether localize_preprocessed has a localizer for `target` (the others answer failed,
// without preprocessing).
bool has_localizer(const std::string& target);

// What the localizers know of an OS capture besides its image: the served slot and the
// occupancy from the manifest, the held tube from the ICD hand-eye (a tube is held whenever
// the arm serves a slot).
os_container::ViewContext os_view_context(const Capture& capture, const Icd& icd);

// Why the prior cannot be an OS container view (empty when it can): the face behind the
// camera or turned away from it, further from the camera than twice the prior's bound beyond
// every OS viewpoint (arm/viewpoints.yaml with the held tube's tip), or out of the frame by
// more than the bound allows. The localizer is built for errors up to the bound; such a
// prior is not an error of the arm but of the request.
std::string os_prior_problem(const Icd& icd, const CameraModel& cam, const Pose& prior,
                             const os_container::PriorBound& bound);

// Whether `target` is a tag board (os_lid, workbench), and its layout in the ICD.
bool is_tag_board(const std::string& target);
const TagBoardModel& tag_board_model(const Icd& icd, const std::string& target);
// A layout tag's four corners in the image for T_cam_target (distorted pixels, OpenCV
// convention, tag_corners_target's order); nullopt when one lies behind the camera. What the
// overlay draws for the estimate and what sta-eval and bench-localize compare corners with
// for the truth.
std::optional<std::array<Eigen::Vector2d, 4>> tag_corners_image(const CameraModel& cam, const TagMarker& tag, const Pose& T_cam_target);

// Dispatches to the target's localizer. Never reads the capture's truth.
LocalizationResult localize_preprocessed(const Capture& capture, const Icd& icd, const PreprocessedCapture& pre,
                                         const LocalizeOptions& opt, LocalizeDetail* detail = nullptr);

// Preprocessing and localization of view 0's images: what the daemon runs on the frames it
// holds, and localize_capture on the frames it decodes.
LocalizationResult localize_images(const Capture& capture, const CaptureImages& images, const Icd& icd,
                                   const LocalizeOptions& opt, PreprocessorCache* cache, LocalizeDetail* detail = nullptr,
                                   PreprocessedCapture* pre_out = nullptr);

// A capture folder: load_capture_images, then localize_images.
LocalizationResult localize_capture(const Capture& capture, const Icd& icd, const LocalizeOptions& opt,
                                    LocalizeDetail* detail = nullptr, PreprocessedCapture* pre_out = nullptr,
                                    PreprocessorCache* cache = nullptr);

// How far the reported uncertainty is above the measurement-only bound: the largest ratio,
// over the six pose components, of the reported sigma to the Cramer-Rao sigma this file's
// localizers put in the diagnostics. nullopt without a covariance or a CRB.
std::optional<double> worst_sigma_over_crb(const LocalizationResult& r);

// Operator overlay (BGR, 8 bit): detections, the instantiated ring model and its matches,
// the reprojected static ring for the estimated pose, the glove marks.
cv::Mat bit_carousel_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const BitCarouselModel& model,
                             const bit_carousel::Localization& loc);

// Operator overlay of an OS localization: the held tube's outline, every detection (rough
// circle; measured centres crossed), the matches, the model reprojected for the estimated
// pose and the expected slots left unexplained.
cv::Mat os_container_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const OsContainerModel& model,
                             const os_container::ViewContext& view, const os_container::Localization& loc);

// Operator overlay of a tag-board localization: every detection's outline and corners with
// its id (green: used; orange: ignored, with the reason), the layout reprojected for the
// estimated pose (red, with the ids), the status.
cv::Mat tag_board_overlay(const PreprocessedCapture& pre, const CameraModel& cam, const TagBoardModel& model,
                          const tag_board::Localization& loc);

// The overlay of whichever target `detail` holds (empty when it holds none): what
// sta-localize --overlay writes and the daemon archives.
cv::Mat localization_overlay(const PreprocessedCapture& pre, const Capture& capture, const Icd& icd,
                             const LocalizeDetail& detail);

}  // namespace sta
