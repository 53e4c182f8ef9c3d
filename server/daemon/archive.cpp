#include "server/daemon/archive.hpp"

#include "protocol/icd/icd_loader.hpp"
#include "server/daemon/png_writer.hpp"

#include <fcntl.h>
#include <libdeflate.h>
#include <unistd.h>

#include <fmt/core.h>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <fstream>
#include <set>

namespace sta::daemon {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

constexpr const char* kTmpPrefix = ".tmp-";
constexpr const char* kIndex = "index.jsonl";
constexpr const char* kQuarantine = "index.quarantine.jsonl";

void fsync_path(const fs::path& p, int flags) {
  const int fd = ::open(p.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error("cannot open '" + p.string() + "' to sync: " + std::strerror(errno));
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw std::runtime_error("cannot fsync '" + p.string() + "': " + std::strerror(errno));
}

std::string utc_stamp() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
  return buf;
}

std::string safe(std::string s) {
  for (auto& ch : s)
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '-' || ch == '_')) ch = '_';
  return s;
}

}  // namespace

namespace {

// Opens `path` with `flags`, writes all of it, fsyncs, closes; throws naming the path.
void write_synced(const fs::path& path, int flags, const void* data, size_t size) {
  const int fd = ::open(path.c_str(), flags | O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot open '" + path.string() + "' to write: " + std::strerror(errno));
  // An append that fails part way (a full disk) is cut back to the length before it: a torn
  // line would otherwise join the next line appended, and both would be lost.
  const off_t before = (flags & O_APPEND) ? ::lseek(fd, 0, SEEK_END) : 0;
  const auto fail = [&](const char* what) {
    const int err = errno;
    if (flags & O_APPEND) (void)::ftruncate(fd, before);
    ::close(fd);
    throw std::runtime_error(std::string("cannot ") + what + " '" + path.string() + "': " + std::strerror(err));
  };
  const auto* bytes = static_cast<const uint8_t*>(data);
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, bytes + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail("write");
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) fail("fsync");
  ::close(fd);
}

}  // namespace

void write_file_synced(const fs::path& path, const std::vector<uint8_t>& bytes) {
  write_synced(path, O_TRUNC, bytes.data(), bytes.size());
}

void append_file_synced(const fs::path& path, const std::string& text) { write_synced(path, O_APPEND, text.data(), text.size()); }

std::string camera_model_yaml(const CameraModel& c) {
  // The capture format's one camera writer (calibration_uncertainty included, so a replay
  // reports the live covariance); JSON is YAML, and its shortest round-trip numbers read back
  // bit-identical.
  return "# The camera model these frames were taken with (written by sta-egsed).\n" + camera_model_to_json(c).dump(2) + "\n";
}

Archive::Archive(fs::path dir, std::function<void(const std::string&)> notify)
    : dir_(std::move(dir)), notify_(std::move(notify)) {
  std::error_code ec;
  recovery_.created = !fs::exists(dir_, ec);
  fs::create_directories(dir_, ec);
  if (ec || !fs::is_directory(dir_))
    throw std::runtime_error("archive folder '" + dir_.string() + "': cannot create it: " +
                             (ec ? ec.message() : std::string("not a folder")));
  if (recovery_.created) notice_ = "archive folder " + dir_.string() + " did not exist at start: created with an empty index";
  recover();
}

namespace {

// Why an index line cannot stay in the index ("" when it can); `name` is its capture folder.
std::string index_line_problem(const json& j, const fs::path& dir, std::string& name) {
  if (j.is_discarded()) return "not JSON (a torn or corrupt line)";
  if (!j.is_object()) return "not a JSON object";
  if (!j.contains("capture") || !j["capture"].is_string()) return "capture: expected the capture folder's name (a string)";
  name = j["capture"].get<std::string>();
  if (name.empty() || name[0] == '.' || name.find('/') != std::string::npos)
    return "capture: '" + name + "' is not the name of a capture folder of the archive";
  if (!fs::exists(dir / name / "capture.json")) return "capture folder '" + name + "' is gone";
  return "";
}

}  // namespace

void Archive::recover() {
  std::lock_guard lock(mutex_);
  // 1. Interrupted captures never got their final name: delete them.
  for (const auto& e : fs::directory_iterator(dir_)) {
    if (e.is_directory() && e.path().filename().string().rfind(kTmpPrefix, 0) == 0) {
      fs::remove_all(e.path());
      ++recovery_.removed_partial;
    }
  }
  // 2. The index keeps only lines that name a whole capture; every other line (torn, corrupt,
  // of a folder that is gone) is kept verbatim in the quarantine file, never lost.
  std::vector<json> kept;
  std::set<std::string> indexed;
  std::string quarantine;
  if (std::ifstream in(dir_ / kIndex); in) {
    std::string line;
    for (size_t number = 1; std::getline(in, line); ++number) {
      if (line.empty()) continue;
      json j = json::parse(line, nullptr, false);
      std::string name;
      if (const std::string why = index_line_problem(j, dir_, name); !why.empty()) {
        ++recovery_.dropped_stale;
        recovery_.notes.push_back(fmt::format("{} line {}: {}", kIndex, number, why));
        quarantine += json({{"file", kIndex}, {"line", number}, {"reason", why}, {"text", line}, {"quarantined", utc_stamp()}})
                          .dump(-1, ' ', false, json::error_handler_t::replace) +
                      "\n";
        continue;
      }
      indexed.insert(name);
      kept.push_back(std::move(j));
    }
  }
  bool changed = !quarantine.empty();
  if (changed) {
    // Appended and fsynced before the index is rewritten: a crash between the two leaves the
    // line in both, never in neither.
    append_file_synced(dir_ / kQuarantine, quarantine);
  }
  // 3. A whole capture renamed just before a crash may lack its index line.
  std::vector<fs::path> unindexed;
  for (const auto& e : fs::directory_iterator(dir_)) {
    const auto name = e.path().filename().string();
    if (e.is_directory() && name[0] != '.' && fs::exists(e.path() / "capture.json") && !indexed.count(name))
      unindexed.push_back(e.path());
  }
  std::sort(unindexed.begin(), unindexed.end());
  for (const auto& p : unindexed) {
    json line = {{"capture", p.filename().string()}, {"recovered", true}};
    try {
      const auto cap = read_capture(p);
      line["target"] = cap.manifest.target;
      line["command_id"] = cap.manifest.extra.value("command_id", "");
    } catch (const std::exception& e) {
      line["error"] = e.what();
    }
    kept.push_back(line);
    ++recovery_.indexed_missing;
    changed = true;
  }
  if (changed) {
    std::string text;
    for (const auto& j : kept) text += j.dump() + "\n";
    write_file_atomic(dir_ / kIndex, text);
  }
  has_index_ = fs::exists(dir_ / kIndex);
  sequence_ = kept.size();
}

std::string Archive::health() const {
  std::lock_guard lock(health_mutex_);
  return !last_error_.empty() ? last_error_ : (!notice_.empty() ? notice_ : "ok");
}

void Archive::set_error(const std::string& e) {
  std::lock_guard lock(health_mutex_);
  last_error_ = e;
}

template <class F>
auto Archive::recorded(const char* what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::exception& e) {
    set_error(std::string(what) + " failed: " + e.what());
    throw;
  }
}

void Archive::ensure_folder() {
  std::error_code ec;
  if (has_index_ ? fs::exists(dir_ / kIndex, ec) : fs::is_directory(dir_, ec)) return;
  // The folder (or its index) went away under the running server: a fresh one is made, and
  // the operator is told, since the captures before it are no longer where Status says.
  fs::create_directories(dir_);
  has_index_ = false;
  const std::string text = "archive folder " + dir_.string() + " (or its index) was deleted while the server ran: " +
                           "recreated with an empty index at " + utc_stamp();
  {
    std::lock_guard lock(health_mutex_);
    notice_ = text;
  }
  if (notify_) notify_(text);
}

StagedCapture Archive::stage(const CaptureToArchive& c) {
  return recorded("archive", [&] { ensure_folder(); return stage_unrecorded(c); });
}

StagedCapture Archive::stage_unrecorded(const CaptureToArchive& c) {
  StagedCapture s;
  PendingCapture& p = s.pending;
  {
    std::lock_guard lock(mutex_);
    p.name = fmt::format("{}-{:05d}-{}-{}", utc_stamp(), ++sequence_, safe(c.target), safe(c.label));
  }
  p.target = c.target;
  p.command_id = c.command_id;
  p.tmp_dir = dir_ / (kTmpPrefix + p.name);
  CaptureManifest m;
  m.target = c.target;
  m.camera_file = "camera.yaml";
  s.camera_text = camera_model_yaml(c.camera);
  if (c.flat_field) {
    s.flat = *c.flat_field;
    m.flat_field_file = "flat.png";
  }
  CaptureView view;
  view.T_base_flange = c.T_base_flange;
  for (size_t i = 0; i < c.frames.size(); ++i) {
    if (c.frames[i].image.type() != CV_16UC1) throw std::runtime_error("archive: frames must be 16-bit (CV_16UC1)");
    view.frames.push_back({fmt::format("v0_f{}.png", i), c.frames[i].exposure_us});
    s.frames.push_back(c.frames[i].image);
  }
  m.views.push_back(view);
  m.prior_T_cam_target = c.prior_T_cam_target;
  m.slot = c.slot;
  m.truth = c.truth;
  m.extra = json::object();
  m.extra["command_id"] = c.command_id;
  s.manifest_text = capture_manifest_to_json(m).dump(2);
  // Read back from the text, as read_capture will: the live localization then sees exactly
  // what sta-localize sees on the archived folder.
  s.capture.dir = p.tmp_dir;
  s.capture.manifest = parse_capture_manifest(s.manifest_text, (p.tmp_dir / "capture.json").string());
  s.capture.camera = parse_camera_model(YamlNode::load_string(s.camera_text, (p.tmp_dir / "camera.yaml").string()));
  fs::create_directories(p.tmp_dir);
  return s;
}

void Archive::write(const StagedCapture& s) {
  recorded("archive write", [&] { write_unrecorded(s); });
}

json file_record(const std::vector<uint8_t>& bytes) {
  return {{"bytes", bytes.size()}, {"crc32", fmt::format("{:08x}", libdeflate_crc32(0, bytes.data(), bytes.size()))}};
}

void Archive::write_unrecorded(const StagedCapture& s) {
  const fs::path& dir = s.pending.tmp_dir;
  try {
    // Every file's size and CRC-32 go into the manifest (`files`), written last: `sta archive
    // verify` proves each capture whole against them.
    json files = json::object();
    const std::vector<uint8_t> camera(s.camera_text.begin(), s.camera_text.end());
    write_file_synced(dir / "camera.yaml", camera);
    files["camera.yaml"] = file_record(camera);
    if (!s.flat.empty()) {
      const auto png = flat_png(s.flat);
      write_file_synced(dir / "flat.png", *png);
      files["flat.png"] = file_record(*png);
    }
    // One task per frame, encoded and fsynced side by side: the encoding is most of the
    // time, and a thread that finished localizing lends its core to it.
    const auto& frames = s.capture.manifest.views.at(0).frames;
    std::mutex error_mutex;
    std::exception_ptr error;
    std::vector<json> frame_files(s.frames.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(s.frames.size())), [&](const cv::Range& r) {
      for (int i = r.start; i < r.end; ++i) {
        try {
          const auto png = encode_png(s.frames[static_cast<size_t>(i)]);
          write_file_synced(dir / frames[static_cast<size_t>(i)].file, png);
          frame_files[static_cast<size_t>(i)] = file_record(png);
        } catch (...) {
          std::lock_guard lock(error_mutex);
          if (!error) error = std::current_exception();
        }
      }
    }, static_cast<double>(s.frames.size()));
    if (error) std::rethrow_exception(error);
    for (size_t i = 0; i < frames.size(); ++i) files[frames[i].file] = frame_files[i];
    const int write = ++writes_;
    if (hooks_.frames_written) hooks_.frames_written(write);
    json manifest = json::parse(s.manifest_text);
    manifest["files"] = std::move(files);
    const std::string text = manifest.dump(2);
    write_file_synced(dir / "capture.json", std::vector<uint8_t>(text.begin(), text.end()));
    fsync_path(dir, O_RDONLY | O_DIRECTORY);
  } catch (...) {
    fs::remove_all(dir);
    throw;
  }
}

std::shared_ptr<const std::vector<uint8_t>> Archive::flat_png(const cv::Mat& flat) {
  uint32_t crc = 0;
  for (int r = 0; r < flat.rows; ++r) crc = libdeflate_crc32(crc, flat.ptr(r), flat.cols * flat.elemSize());
  {
    std::lock_guard lock(flat_mutex_);
    if (flat_png_.png && flat_png_.size == flat.size() && flat_png_.type == flat.type() && flat_png_.crc == crc)
      return flat_png_.png;
  }
  auto png = std::make_shared<const std::vector<uint8_t>>(encode_png(flat));
  std::lock_guard lock(flat_mutex_);
  flat_png_ = {flat.size(), flat.type(), crc, png};
  return png;
}

PendingCapture Archive::begin(const CaptureToArchive& c) {
  StagedCapture s = stage(c);
  write(s);
  return s.pending;
}

void Archive::add_result(const PendingCapture& p, const LocalizationResult& result, const cv::Mat& overlay) {
  recorded("archive result write", [&] { add_result_unrecorded(p, result, overlay); });
}

void Archive::add_result_unrecorded(const PendingCapture& p, const LocalizationResult& result, const cv::Mat& overlay) {
  try {
    const auto text = result_to_json(result).dump(2);
    write_file_synced(p.tmp_dir / "result.json", std::vector<uint8_t>(text.begin(), text.end()));
    if (!overlay.empty()) write_file_synced(p.tmp_dir / "overlay.png", encode_overlay_png(overlay));
  } catch (...) {
    // A capture committed after this holds no torn result.
    std::error_code ec;
    fs::remove(p.tmp_dir / "result.json", ec);
    fs::remove(p.tmp_dir / "overlay.png", ec);
    throw;
  }
}

fs::path Archive::commit(const PendingCapture& p, const std::optional<std::string>& status) {
  auto path = recorded("archive commit", [&] { return commit_unrecorded(p, status); });
  set_error("");  // a capture went in whole: the disk takes writes again
  return path;
}

fs::path Archive::commit_unrecorded(const PendingCapture& p, const std::optional<std::string>& status) {
  fsync_path(p.tmp_dir, O_RDONLY | O_DIRECTORY);
  const auto final_dir = dir_ / p.name;
  std::lock_guard lock(mutex_);
  if (::rename(p.tmp_dir.c_str(), final_dir.c_str()) != 0)
    throw std::runtime_error("cannot rename '" + p.tmp_dir.string() + "' into the archive: " + std::strerror(errno));
  fsync_path(dir_, O_RDONLY | O_DIRECTORY);
  json line = {{"capture", p.name}, {"target", p.target}, {"command_id", p.command_id}};
  if (status) line["status"] = *status;
  append_index(line);
  has_index_ = true;
  return final_dir;
}

fs::path Archive::commit(const PendingCapture& p, const std::optional<LocalizationResult>& result, const cv::Mat& overlay) {
  if (!result) return commit(p);
  add_result(p, *result, overlay);
  return commit(p, result->status);
}

void Archive::discard(const PendingCapture& p) { fs::remove_all(p.tmp_dir); }

void Archive::append_index(const json& line) { append_file_synced(dir_ / kIndex, line.dump() + "\n"); }

std::vector<json> Archive::index() const {
  std::vector<json> out;
  std::ifstream in(dir_ / kIndex);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) out.push_back(json::parse(line, nullptr, false));
  return out;
}

}  // namespace sta::daemon
