#include "protocol/capture/capture_format.hpp"

#include "algorithms/geometry/pose.hpp"
#include "protocol/icd/icd_loader.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

namespace sta {

namespace {

using json = nlohmann::json;

[[noreturn]] void bad(const std::string& source, const std::string& key, const std::string& what) {
  throw CaptureError(source + ": " + key + ": " + what);
}

const json& require(const json& obj, const std::string& key, const std::string& source, const std::string& path) {
  if (!obj.is_object() || !obj.contains(key)) bad(source, path.empty() ? key : path + "." + key, "missing required key");
  return obj.at(key);
}

// A capture depends on nothing outside its folder (capture-format.md): a file it names is a
// relative path with no `..` step, so that a manifest cannot make a reader open /etc/passwd
// or a sibling capture's frames. read_capture also resolves symbolic links (contained_file).
std::string relative_file(const json& v, const std::string& source, const std::string& key) {
  if (!v.is_string() || v.get<std::string>().empty()) bad(source, key, "expected a file name relative to the capture folder");
  const std::string name = v.get<std::string>();
  if (name.find('\0') != std::string::npos) bad(source, key, "file name holds a NUL byte");
  const std::filesystem::path p(name);
  if (p.is_absolute()) bad(source, key, "'" + name + "' is an absolute path: a capture names its files relative to its folder");
  for (const auto& part : p)
    if (part == "..") bad(source, key, "'" + name + "' leaves the capture folder ('..'): a capture depends on nothing outside it");
  return name;
}

// dir / name, after checking that it resolves (symbolic links followed) inside dir.
std::filesystem::path contained_file(const std::filesystem::path& dir, const std::string& name, const std::string& source,
                                     const std::string& key) {
  const auto p = dir / name;
  std::error_code ec;
  const auto root = std::filesystem::weakly_canonical(dir, ec);
  const auto real = ec ? p : std::filesystem::weakly_canonical(p, ec);
  if (ec) bad(source, key, "cannot resolve '" + p.string() + "': " + ec.message());
  const auto rel = real.lexically_relative(root);
  if (rel.empty() || *rel.begin() == "..")
    bad(source, key, "'" + name + "' resolves to '" + real.string() + "', outside the capture folder");
  return p;
}

const std::set<std::string> kKnownKeys = {"format", "target", "camera_file", "camera", "flat_field_file", "views",
                                          "prior", "slot", "occupied_slots", "truth"};

}  // namespace

json camera_model_to_json(const CameraModel& c) {
  json j;
  j["name"] = c.name;
  j["model"] = "pinhole_brown_conrady";
  j["resolution"] = {{"width", c.width}, {"height", c.height}};
  j["pixel_pitch_um"] = c.pixel_pitch_um;
  j["intrinsics"] = {{"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx}, {"cy", c.cy}};
  j["distortion"] = {{"k1", c.k1}, {"k2", c.k2}, {"p1", c.p1}, {"p2", c.p2}, {"k3", c.k3}};
  if (const auto& u = c.calibration_sigma; u.any())
    j["calibration_uncertainty"] = {{"fx", u.fx}, {"fy", u.fy}, {"cx", u.cx}, {"cy", u.cy}, {"k1", u.k1}, {"k2", u.k2}};
  j["optics"] = {{"focal_length_mm", c.focal_length_mm}, {"f_number", c.f_number}, {"focus_distance_m", c.focus_distance_m},
                 {"diffraction_psf_sigma_px", c.diffraction_psf_sigma_px}};
  j["sensor"] = {{"bit_depth", c.bit_depth},
                 {"black_level_dn", c.black_level_dn},
                 {"full_well_e", c.full_well_e},
                 {"gain_e_per_dn", c.gain_e_per_dn},
                 {"read_noise_e", c.read_noise_e},
                 {"dark_current_e_per_s", c.dark_current_e_per_s},
                 {"prnu_rms", c.prnu_rms},
                 {"exposure_us", {{"min", c.exposure_min_us}, {"max", c.exposure_max_us}}}};
  j["vignetting"] = {{"a1", c.vignetting_a1}, {"a2", c.vignetting_a2}};
  j["photometry"] = {{"sun_albedo1_e_per_s", c.sun_albedo1_e_per_s}, {"sky_fraction", c.sky_fraction}};
  return j;
}

json pose_to_json(const Pose& T) {
  json rows = json::array();
  const Eigen::Matrix4d M = T.matrix();
  for (int r = 0; r < 4; ++r) rows.push_back({M(r, 0), M(r, 1), M(r, 2), M(r, 3)});
  return rows;
}

Pose pose_from_json(const json& j, const std::string& key) {
  if (!j.is_array() || j.size() != 4) throw CaptureError(key + ": expected a 4x4 matrix (4 rows of 4 numbers)");
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    const json& row = j[static_cast<size_t>(r)];
    if (!row.is_array() || row.size() != 4) throw CaptureError(key + ": row " + std::to_string(r) + " must hold 4 numbers");
    for (int c = 0; c < 4; ++c) {
      if (!row[static_cast<size_t>(c)].is_number()) throw CaptureError(key + ": entries must be numbers");
      M(r, c) = row[static_cast<size_t>(c)].get<double>();
    }
  }
  if (!M.allFinite()) throw CaptureError(key + ": entries must be finite");
  if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-12)
    throw CaptureError(key + ": last row must be [0,0,0,1]");
  if (orthonormality_error(M.topLeftCorner<3, 3>()) > 1e-6)
    throw CaptureError(key + ": rotation block is not orthonormal to 1e-6");
  return make_pose(M.topLeftCorner<3, 3>(), M.topRightCorner<3, 1>());
}

CaptureManifest parse_capture_manifest(const std::string& text, const std::string& source) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number past double (found by fuzzing)
    throw CaptureError(source + ": malformed JSON: " + e.what());
  }
  if (!j.is_object()) throw CaptureError(source + ": expected a JSON object");
  CaptureManifest m;
  const json& fmt = require(j, "format", source, "");
  if (!fmt.is_string() || fmt.get<std::string>() != "sta-capture/1") bad(source, "format", "expected \"sta-capture/1\"");
  const json& target = require(j, "target", source, "");
  if (!target.is_string()) bad(source, "target", "expected a string");
  m.target = target.get<std::string>();
  bool known = false;
  for (const char* t : kTargetNames) known |= (m.target == t);
  if (!known) bad(source, "target", "unknown target '" + m.target + "'");

  if (j.contains("camera_file")) {
    m.camera_file = relative_file(j["camera_file"], source, "camera_file");
  } else if (j.contains("camera")) {
    try {
      m.camera_inline = parse_camera_model(YamlNode::load_string(j["camera"].dump(), source + ": camera"));
    } catch (const ConfigError& e) {
      throw CaptureError(e.what());
    }
  } else {
    bad(source, "camera_file", "missing required key (or an inline 'camera')");
  }
  if (j.contains("flat_field_file")) {
    m.flat_field_file = relative_file(j["flat_field_file"], source, "flat_field_file");
  }

  const json& views = require(j, "views", source, "");
  if (!views.is_array() || views.empty()) bad(source, "views", "expected a non-empty list");
  if (m.target == "rga" && views.size() < 2) bad(source, "views", "rga takes two or more views");
  if (m.target != "rga" && views.size() != 1) bad(source, "views", "target '" + m.target + "' takes exactly one view");
  for (size_t v = 0; v < views.size(); ++v) {
    const std::string vkey = "views[" + std::to_string(v) + "]";
    const json& jv = views[v];
    if (!jv.is_object()) bad(source, vkey, "expected an object");
    CaptureView view;
    if (jv.contains("T_base_flange")) {
      try {
        view.T_base_flange = pose_from_json(jv["T_base_flange"], vkey + ".T_base_flange");
      } catch (const CaptureError& e) {
        throw CaptureError(source + ": " + e.what());
      }
    } else if (m.target == "rga") {
      bad(source, vkey + ".T_base_flange", "missing required key (rga views need arm telemetry)");
    }
    const json& frames = require(jv, "frames", source, vkey);
    if (!frames.is_array() || frames.empty()) bad(source, vkey + ".frames", "expected a non-empty list");
    for (size_t f = 0; f < frames.size(); ++f) {
      const std::string fkey = vkey + ".frames[" + std::to_string(f) + "]";
      const json& jf = frames[f];
      const json& file = require(jf, "file", source, fkey);
      const json& exp = require(jf, "exposure_us", source, fkey);
      std::string name = relative_file(file, source, fkey + ".file");
      if (!exp.is_number() || !(exp.get<double>() > 0.0)) bad(source, fkey + ".exposure_us", "must be a number > 0");
      view.frames.push_back({std::move(name), exp.get<double>()});
    }
    m.views.push_back(std::move(view));
  }

  const json& prior = require(j, "prior", source, "");
  try {
    if (m.target == "rga") {
      m.prior_T_base_target = pose_from_json(require(prior, "T_base_target", source, "prior"), "prior.T_base_target");
    } else {
      m.prior_T_cam_target = pose_from_json(require(prior, "T_cam_target", source, "prior"), "prior.T_cam_target");
    }
  } catch (const CaptureError& e) {
    const std::string msg = e.what();
    throw CaptureError(msg.rfind(source, 0) == 0 ? msg : source + ": " + msg);
  }

  if (j.contains("slot")) {
    if (!j["slot"].is_number_integer() || j["slot"].get<int>() < 0 || j["slot"].get<int>() > 29)
      bad(source, "slot", "expected an integer 0-29");
    m.slot = j["slot"].get<int>();
  } else if (m.target == "os_container") {
    bad(source, "slot", "missing required key (os_container captures name the slot served)");
  }
  if (j.contains("occupied_slots")) {
    if (!j["occupied_slots"].is_array()) bad(source, "occupied_slots", "expected a list of slot indices");
    std::vector<int> occ;
    for (const auto& s : j["occupied_slots"]) {
      if (!s.is_number_integer() || s.get<int>() < 0 || s.get<int>() > 29)
        bad(source, "occupied_slots", "expected integers 0-29");
      occ.push_back(s.get<int>());
    }
    m.occupied_slots = occ;
  }
  if (j.contains("truth")) {
    m.truth = j["truth"];
    if (m.truth.contains("views") && m.truth["views"].is_array()) {
      for (size_t v = 0; v < m.truth["views"].size() && v < m.views.size(); ++v) {
        const json& tv = m.truth["views"][v];
        if (tv.is_object() && tv.contains("T_cam_target")) try {
            m.views[v].truth_T_cam_target = pose_from_json(tv["T_cam_target"], "truth.views[" + std::to_string(v) + "].T_cam_target");
          } catch (const CaptureError& e) {
            throw CaptureError(source + ": " + e.what());  // name the file, as every other error does (fuzzing)
          }
      }
    }
  }
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!kKnownKeys.count(it.key())) m.extra[it.key()] = it.value();
  return m;
}

json capture_manifest_to_json(const CaptureManifest& m) {
  json j = m.extra.is_object() ? m.extra : json::object();
  j["format"] = "sta-capture/1";
  j["target"] = m.target;
  if (m.camera_file) j["camera_file"] = *m.camera_file;
  else if (m.camera_inline) j["camera"] = camera_model_to_json(*m.camera_inline);
  if (m.flat_field_file) j["flat_field_file"] = *m.flat_field_file;
  json views = json::array();
  for (const auto& v : m.views) {
    json jv;
    if (v.T_base_flange) jv["T_base_flange"] = pose_to_json(*v.T_base_flange);
    json frames = json::array();
    for (const auto& f : v.frames) frames.push_back({{"file", f.file}, {"exposure_us", f.exposure_us}});
    jv["frames"] = frames;
    views.push_back(jv);
  }
  j["views"] = views;
  json prior = json::object();
  if (m.prior_T_cam_target) prior["T_cam_target"] = pose_to_json(*m.prior_T_cam_target);
  if (m.prior_T_base_target) prior["T_base_target"] = pose_to_json(*m.prior_T_base_target);
  j["prior"] = prior;
  if (m.slot) j["slot"] = *m.slot;
  if (m.occupied_slots) j["occupied_slots"] = *m.occupied_slots;
  if (!m.truth.is_null()) j["truth"] = m.truth;
  return j;
}

Capture read_capture(const std::filesystem::path& dir) {
  const auto manifest_path = dir / "capture.json";
  std::ifstream in(manifest_path);
  if (!in) throw CaptureError(manifest_path.string() + ": cannot open the capture manifest");
  std::stringstream ss;
  ss << in.rdbuf();
  Capture c;
  c.dir = dir;
  c.manifest = parse_capture_manifest(ss.str(), manifest_path.string());
  const std::string& source = manifest_path.string();
  if (c.manifest.camera_file) {
    const auto cam_path = contained_file(dir, *c.manifest.camera_file, source, "camera_file");
    if (!std::filesystem::exists(cam_path))
      throw CaptureError(manifest_path.string() + ": camera_file: file '" + cam_path.string() + "' does not exist");
    try {
      c.camera = load_camera_model(cam_path, cam_path.string());
    } catch (const ConfigError& e) {
      throw CaptureError(e.what());
    }
  } else {
    c.camera = *c.manifest.camera_inline;
  }
  for (size_t v = 0; v < c.manifest.views.size(); ++v)
    for (size_t f = 0; f < c.manifest.views[v].frames.size(); ++f) {
      const std::string key = "views[" + std::to_string(v) + "].frames[" + std::to_string(f) + "].file";
      const auto p = contained_file(dir, c.manifest.views[v].frames[f].file, source, key);
      if (!std::filesystem::is_regular_file(p)) bad(source, key, "frame file '" + p.string() + "' does not exist");
    }
  if (c.manifest.flat_field_file) {
    const auto p = contained_file(dir, *c.manifest.flat_field_file, source, "flat_field_file");
    if (!std::filesystem::is_regular_file(p)) bad(source, "flat_field_file", "file '" + p.string() + "' does not exist");
  }
  return c;
}

json result_to_json(const LocalizationResult& r) {
  json j;
  j["format"] = "sta-result/1";
  j["target"] = r.target;
  j["status"] = r.status;
  if (r.status != "ok" || !r.error.empty()) j["error"] = r.error;
  if (r.T_cam_target) j["T_cam_target"] = pose_to_json(*r.T_cam_target);
  if (r.covariance_6x6) {
    json rows = json::array();
    for (int i = 0; i < 6; ++i) {
      json row = json::array();
      for (int k = 0; k < 6; ++k) row.push_back((*r.covariance_6x6)(i, k));
      rows.push_back(row);
    }
    j["covariance_6x6"] = rows;
  }
  if (r.glove_offset_mm) j["glove_offset_mm"] = {r.glove_offset_mm->x(), r.glove_offset_mm->y()};
  if (r.T_base_target) j["T_base_target"] = pose_to_json(*r.T_base_target);
  if (r.grasp_point_base_m) j["grasp_point_base_m"] = {r.grasp_point_base_m->x(), r.grasp_point_base_m->y(), r.grasp_point_base_m->z()};
  if (r.axis_base) j["axis_base"] = {r.axis_base->x(), r.axis_base->y(), r.axis_base->z()};
  if (!r.views.is_null()) j["views"] = r.views;
  j["diagnostics"] = r.diagnostics;
  return j;
}

LocalizationResult parse_result(const json& j, const std::string& source) {
  if (!j.is_object() || j.value("format", "") != "sta-result/1") throw CaptureError(source + ": format: expected \"sta-result/1\"");
  LocalizationResult r;
  r.target = j.value("target", "");
  r.status = j.value("status", "");
  if (r.status != "ok" && r.status != "failed" && r.status != "alarm") throw CaptureError(source + ": status: expected ok, failed or alarm");
  r.error = j.value("error", "");
  if (j.contains("T_cam_target")) r.T_cam_target = pose_from_json(j["T_cam_target"], source + ": T_cam_target");
  if (j.contains("T_base_target")) r.T_base_target = pose_from_json(j["T_base_target"], source + ": T_base_target");
  if (j.contains("covariance_6x6")) {
    Eigen::Matrix<double, 6, 6> C;
    for (int i = 0; i < 6; ++i)
      for (int k = 0; k < 6; ++k) C(i, k) = j["covariance_6x6"].at(static_cast<size_t>(i)).at(static_cast<size_t>(k)).get<double>();
    r.covariance_6x6 = C;
  }
  if (j.contains("glove_offset_mm")) r.glove_offset_mm = Eigen::Vector2d(j["glove_offset_mm"][0].get<double>(), j["glove_offset_mm"][1].get<double>());
  if (j.contains("grasp_point_base_m")) {
    const auto& g = j["grasp_point_base_m"];
    r.grasp_point_base_m = Eigen::Vector3d(g[0].get<double>(), g[1].get<double>(), g[2].get<double>());
  }
  if (j.contains("axis_base")) {
    const auto& a = j["axis_base"];
    r.axis_base = Eigen::Vector3d(a[0].get<double>(), a[1].get<double>(), a[2].get<double>());
  }
  if (j.contains("views")) r.views = j["views"];
  if (j.contains("diagnostics")) r.diagnostics = j["diagnostics"];
  return r;
}

void write_file_atomic(const std::filesystem::path& path, const std::string& text) {
  const auto dir = path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  const auto tmp = dir / ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot create '" + tmp.string() + "': " + std::strerror(errno));
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw std::runtime_error("cannot write '" + tmp.string() + "': " + std::strerror(err));
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot flush '" + tmp.string() + "': " + std::strerror(errno));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot rename '" + tmp.string() + "' to '" + path.string() + "': " + std::strerror(err));
  }
  if (const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace sta
