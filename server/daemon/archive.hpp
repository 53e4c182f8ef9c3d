// The capture archive: every acquisition becomes a capture folder in the ICD format
// (sta-capture/1 manifest, 16-bit PNG frames, result.json, overlay.png), written under a
// temporary hidden name with every file fsynced, then renamed into place, so that a crash
// never leaves a half capture under a name that looks whole. index.jsonl (append-only,
// one line per capture, fsynced) lists the archive; opening an archive removes leftover
// temporary folders and reconciles the index with the folders on disk; an index line it cannot
// use is moved, verbatim, to index.quarantine.jsonl (never lost) and named in the recovery.
#pragma once

#include "algorithms/model/icd_types.hpp"
#include "protocol/capture/capture_format.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace sta::daemon {

struct FrameToArchive {
  cv::Mat image;  // CV_16UC1 DN values, written unchanged
  double exposure_us = 0.0;
};

struct CaptureToArchive {
  std::string target;
  std::optional<int> slot;  // os_container: the slot served (manifest `slot`)
  std::string label;       // folder name part: viewpoint or command kind
  std::string command_id;
  CameraModel camera;      // written as camera.yaml (the model the frames were taken with)
  std::optional<cv::Mat> flat_field;  // 16-bit flat.png
  std::vector<FrameToArchive> frames;
  std::optional<Pose> T_base_flange;  // arm telemetry during the view
  Pose prior_T_cam_target = Pose::Identity();
  nlohmann::json truth;    // simulation only, null otherwise
};

// A capture written under its temporary name, not yet in the archive.
struct PendingCapture {
  std::filesystem::path tmp_dir;
  std::string name;
  std::string target, command_id;
};

// A capture named and serialised but not yet written: the capture as read_capture will read
// it back from the archive (the manifest and the camera model parsed from the very text that
// is written; dir is the temporary folder), and the images its PNG files will hold (16-bit PNG
// is lossless). What the daemon localizes while the files are being written.
struct StagedCapture {
  PendingCapture pending;
  Capture capture;
  std::vector<cv::Mat> frames;  // view 0, manifest order
  cv::Mat flat;                 // empty when none
  std::string manifest_text, camera_text;
};

struct ArchiveRecovery {
  int removed_partial = 0;   // temporary folders of interrupted captures
  int indexed_missing = 0;   // whole captures that the index lacked (crash between rename and index)
  int dropped_stale = 0;     // index lines whose folder is gone, torn or malformed: quarantined
  bool created = false;      // the folder did not exist (first start, or deleted): a fresh index
  // One line per quarantined index line: "index.jsonl line N: why" (for the log).
  std::vector<std::string> notes;
};

// Fault injection points of the archive writer (empty: none). The production code only calls
// them; what they do (stop the process so that a kill -9 lands there) is the fault test's,
// configured by `sta egsed --fault stop-in-archive-write:N` (server/daemon/egsed_tool.cpp).
struct ArchiveFaultHooks {
  // In every capture write, with its number (1 = the first), once the frames are on disk and
  // before the manifest is.
  std::function<void(int capture_write)> frames_written;
};

class Archive {
 public:
  // `notify` (may be empty) hears what the operator must be told when it happens: the archive
  // folder deleted under a running server and recreated. Called without the archive's lock.
  explicit Archive(std::filesystem::path dir, std::function<void(const std::string&)> notify = {});

  [[nodiscard]] const std::filesystem::path& dir() const { return dir_; }
  [[nodiscard]] const ArchiveRecovery& recovery() const { return recovery_; }

  // Names the capture, creates its temporary folder and serialises it; writes no file.
  StagedCapture stage(const CaptureToArchive& c);
  // Writes and fsyncs every file of a staged capture into its temporary folder (the slow
  // part: the frames' PNG encoding, in parallel, and fsync). Any thread; on failure the
  // folder is removed and it throws.
  void write(const StagedCapture& s);
  // stage, then write.
  PendingCapture begin(const CaptureToArchive& c);
  // Adds result.json (sta-result/1) and an optional overlay.png, fsynced, to a pending
  // capture; may run while write() is still writing the frames. On failure neither file is
  // left behind and it throws.
  void add_result(const PendingCapture& p, const LocalizationResult& result, const cv::Mat& overlay);
  // Renames a written capture into place and indexes it (`status`: its result's, if any).
  std::filesystem::path commit(const PendingCapture& p, const std::optional<std::string>& status = std::nullopt);
  // add_result (when a result is given), then commit.
  std::filesystem::path commit(const PendingCapture& p, const std::optional<LocalizationResult>& result,
                               const cv::Mat& overlay);
  void discard(const PendingCapture& p);

  [[nodiscard]] std::vector<nlohmann::json> index() const;

  // "ok", or what is wrong, for Status: the last write that failed (a full disk: cleared by
  // the next capture committed), else the folder recreated under the running server.
  [[nodiscard]] std::string health() const;

  // Fault injection (set before the first capture; tests only, through `sta egsed --fault`).
  void set_fault_hooks(ArchiveFaultHooks hooks) { hooks_ = std::move(hooks); }

 private:
  // Runs `f`; a failure is recorded for health() and rethrown.
  template <class F>
  auto recorded(const char* what, F&& f) -> decltype(f());
  void set_error(const std::string& e);
  // Before a capture is staged: recreates a folder deleted under the running server, says so.
  void ensure_folder();
  StagedCapture stage_unrecorded(const CaptureToArchive& c);
  void write_unrecorded(const StagedCapture& s);
  void add_result_unrecorded(const PendingCapture& p, const LocalizationResult& result, const cv::Mat& overlay);
  std::filesystem::path commit_unrecorded(const PendingCapture& p, const std::optional<std::string>& status);
  void recover();
  void append_index(const nlohmann::json& line);
  // The flat field is the same image for every capture of one camera configuration: its PNG
  // is encoded once and written again while the image is unchanged (same size, type, CRC-32).
  std::shared_ptr<const std::vector<uint8_t>> flat_png(const cv::Mat& flat);

  std::filesystem::path dir_;
  std::function<void(const std::string&)> notify_;
  std::mutex mutex_;
  mutable std::mutex health_mutex_;
  std::string last_error_, notice_;
  std::atomic<bool> has_index_{false};  // index.jsonl exists (a missing one then means deleted)
  uint64_t sequence_ = 0;
  ArchiveRecovery recovery_;
  struct FlatPng {
    cv::Size size;
    int type = -1;
    uint32_t crc = 0;
    std::shared_ptr<const std::vector<uint8_t>> png;
  };
  std::mutex flat_mutex_;
  FlatPng flat_png_;
  ArchiveFaultHooks hooks_;
  std::atomic<int> writes_{0};  // capture writes begun, for the hooks
};


// The camera model in the ICD's camera YAML layout (read back by load_camera_model).
std::string camera_model_yaml(const CameraModel& c);

// A file's entry in a manifest's `files`: {"bytes": N, "crc32": "8 hex digits"} (the writer's
// and `sta archive verify`'s one definition).
nlohmann::json file_record(const std::vector<uint8_t>& bytes);

// Writes bytes to a new file and fsyncs it (inside a temporary capture folder).
void write_file_synced(const std::filesystem::path& path, const std::vector<uint8_t>& bytes);
// Appends text to a file (created if missing) and fsyncs it: the archive's JSON-lines files.
void append_file_synced(const std::filesystem::path& path, const std::string& text);

}  // namespace sta::daemon
