// sta-eval DATASET_DIR: every capture through the same code as sta-localize (or, with
// --results, the result.json each capture holds), compared with its truth; the published
// table layout per viewpoint (Table 1 for the Bit Carousel, Table 2 for the OS container:
// mean absolute error per axis and magnitude, ICD error definitions), 95th percentiles, the
// ratio to the published means, success rate, error against the reported sigma (Mahalanobis
// distances, per-component ratios) and the Cramer-Rao bound, confident-wrong count, feature
// recall, glove error, plots; for the OS container the success rate against the prior's
// error; for the tag boards (os_lid, workbench, one or both in a dataset) the table per
// target and viewpoint, the goal lines of issue 14, tag recall and corner error against the
// truth, and accuracy against the viewing angle and against the number of tags visible. It says whether the data is development or held-out, from the seeds in the
// captures' truth (and reports each set apart), and which simulated effects it holds. Errors
// are computed here from the estimate and the truth, never from what a localizer reports.
#include "server/localize/localize_capture.hpp"
#include "server/shard.hpp"
#include "server/tools.hpp"

#include "algorithms/common/parallel.hpp"
#include "algorithms/geometry/camera_projection.hpp"
#include "algorithms/geometry/pose.hpp"
#include "algorithms/os_container/stages.hpp"
#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <set>

namespace sta {

namespace {

using json = nlohmann::json;

struct Variant {
  CenterModel center;
  DistortionHandling distortion;
  [[nodiscard]] std::string name() const { return to_string(center) + " / " + to_string(distortion); }
};

// Seeds of the held-out data: never used while tuning the localizer; figures on them are
// reported beside the development figures. Bit Carousel (docs/bit-carousel.md): 900-999 held
// out, every other seed development. OS container (docs/os-container.md): 1-99 development,
// 1001 and up held out, the rest (e.g. the contrast study's seed 300) neither.
// A dataset of both tag boards is evaluated together (its tables by target and viewpoint).
const std::string kBothBoards = "os_lid, workbench";
bool tag_dataset(const std::string& target) { return is_tag_board(target) || target == kBothBoards; }
// The tag boards (docs/tag-boards.md) follow the OS container's rule.
bool os_seed_rule(const std::string& target) { return target == "os_container" || tag_dataset(target); }
std::string seed_set(const std::string& target, std::optional<std::uint64_t> seed) {
  if (!seed) return "no seed";
  if (os_seed_rule(target)) return *seed >= 1001 ? "held-out" : *seed >= 1 && *seed <= 99 ? "development" : "other";
  return *seed >= 900 && *seed <= 999 ? "held-out" : "development";
}
std::string seed_rule(const std::string& target) {
  return os_seed_rule(target) ? "development seeds are 1-99, held-out seeds 1001 and up (never used while tuning)"
                                  : "held-out seeds are 900-999, never used while tuning; every other seed is development data";
}
const std::vector<std::string> kSetOrder = {"development", "held-out", "other", "no seed"};

struct Outcome {
  std::string capture, target, viewpoint, status, error;
  std::string group;                  // the table's column: the viewpoint (tag boards: target, viewpoint, tilt)
  std::optional<std::uint64_t> seed;  // truth.seed
  std::string set;                    // seed_set
  std::vector<std::string> effects;   // keys of truth.effects
  // Mahalanobis distances of the error under the reported covariance: translation (3 dof),
  // rotation (3 dof), the whole pose (6 dof). NaN without a pose.
  double d_trans = NAN, d_rot = NAN, d_pose = NAN;
  double sun_el = NAN, sun_az = NAN;
  bool has_pose = false;
  Eigen::Vector3d rot_deg = Eigen::Vector3d::Zero(), trans_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d rot_sigma_deg = Eigen::Vector3d::Zero(), trans_sigma_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d rot_crb_deg = Eigen::Vector3d::Zero(), trans_crb_mm = Eigen::Vector3d::Zero();
  bool has_glove = false;
  Eigen::Vector2d glove_err_mm = Eigen::Vector2d::Zero();
  // Static bolts whole in the frame at the true pose; of those, found by the detector (a
  // detection within half the bolt's apparent socket radius of its true centre) and used by PnP.
  int static_in_view = 0, static_detected = 0, static_used = 0;
  std::vector<int> static_missed;  // indices in the ICD's static ring
  // OS slots expected in view at the true pose (in the frame, not behind the held tube); of
  // those, detected with a measured centre (a rough or ray-only find does not count), matched
  // to the right slot with such a centre; and matches to a wrong slot or to no slot at all.
  int slots_in_view = 0, slots_detected = 0, slots_matched = 0, slots_matched_wrong = 0;
  std::vector<int> slots_missed;
  // Tag boards: the angle between the board normal and the line of sight to its origin at the
  // true pose; layout tags visible (all four corners in the image and, where the truth records
  // occluders, none hidden); of those, used by the pose; detections the localizer ignored;
  // the used corners' error against the truth projection (px) and over their reported sigma.
  double view_angle_deg = NAN;
  int tags_visible = 0, tags_visible_used = 0, tags_used = 0, tags_ignored = 0;
  std::vector<int> tags_missed;  // visible layout ids the pose did not use
  double corner_sq_px = 0, corner_sq_norm = 0, corner_max_px = 0;
  int corners = 0;
  // The same corners' squared Mahalanobis distance under their reported 2x2 covariance (the
  // error taken to undistorted px, the covariance's units); corners that have one.
  double corner_d2_full = 0;
  int corners_full = 0;
  // Per used corner: error (undistorted px) and its reported covariance [xx, xy, yy] (zero
  // when isotropic: then sigma^2 on the diagonal), for calibration studies (eval.json).
  std::vector<std::array<double, 5>> corner_records;
  // The prior's error against the truth (ICD definitions): magnitudes, NaN without truth.
  double prior_t_mm = NAN, prior_r_deg = NAN;
  double ms = 0;
  // The largest |error| / reported sigma over the six components.
  [[nodiscard]] double max_sigma_ratio() const {
    double m = 0;
    for (int i = 0; i < 3; ++i) m = std::max({m, std::abs(rot_deg[i]) / rot_sigma_deg[i], std::abs(trans_mm[i]) / trans_sigma_mm[i]});
    return m;
  }
  [[nodiscard]] bool confident_wrong() const { return max_sigma_ratio() > 5; }
  // Success: ok and not confidently wrong.
  [[nodiscard]] bool success() const { return status == "ok" && has_pose && !confident_wrong(); }
};

// Every field of an Outcome, for the outcomes file a sharded evaluation leaves and --merge
// reads back (outcomes.json, "sta-eval-outcomes/1"). A field added to Outcome goes here too,
// or a merged report loses it (the shard-merge test compares merged and unsharded reports).
#define STA_EVAL_OUTCOME_FIELDS(X)                                                                                            \
  X(capture) X(target) X(viewpoint) X(status) X(error) X(group) X(seed) X(set) X(effects) X(d_trans) X(d_rot) X(d_pose)   \
  X(sun_el) X(sun_az) X(has_pose) X(rot_deg) X(trans_mm) X(rot_sigma_deg) X(trans_sigma_mm) X(rot_crb_deg) X(trans_crb_mm) \
  X(has_glove) X(glove_err_mm) X(static_in_view) X(static_detected) X(static_used) X(static_missed) X(slots_in_view)        \
  X(slots_detected) X(slots_matched) X(slots_matched_wrong) X(slots_missed) X(view_angle_deg) X(tags_visible)               \
  X(tags_visible_used) X(tags_used) X(tags_ignored) X(tags_missed) X(corner_sq_px) X(corner_sq_norm) X(corner_max_px)       \
  X(corners) X(corner_d2_full) X(corners_full) X(corner_records) X(prior_t_mm) X(prior_r_deg) X(ms)

// Doubles are written exactly (shortest round-trip form); NaN and infinities as strings.
json exact(double x) { return std::isfinite(x) ? json(x) : json(std::isnan(x) ? "nan" : x > 0 ? "inf" : "-inf"); }
template <class T>
json exact(const T& x) { return x; }
json exact_vector(const double* v, int n) {
  json a = json::array();
  for (int i = 0; i < n; ++i) a.push_back(exact(v[i]));
  return a;
}
json exact(const Eigen::Vector3d& v) { return exact_vector(v.data(), 3); }
json exact(const Eigen::Vector2d& v) { return exact_vector(v.data(), 2); }
json exact(const std::optional<std::uint64_t>& x) { return x ? json(*x) : json(nullptr); }
void read_exact(const json& j, double& x) {
  x = j.is_number() ? j.get<double>() : j == "inf" ? INFINITY : j == "-inf" ? -INFINITY : NAN;
}
template <class T>
void read_exact(const json& j, T& x) { x = j.get<T>(); }
void read_exact_vector(const json& j, double* v, int n) {
  if (!j.is_array() || j.size() != static_cast<size_t>(n)) throw std::invalid_argument("expected " + std::to_string(n) + " numbers");
  for (int i = 0; i < n; ++i) read_exact(j[static_cast<size_t>(i)], v[i]);
}
void read_exact(const json& j, Eigen::Vector3d& v) { read_exact_vector(j, v.data(), 3); }
void read_exact(const json& j, Eigen::Vector2d& v) { read_exact_vector(j, v.data(), 2); }
void read_exact(const json& j, std::optional<std::uint64_t>& x) {
  x = j.is_null() ? std::nullopt : std::optional<std::uint64_t>(j.get<std::uint64_t>());
}

json outcome_json(const Outcome& o) {
  json j;
#define STA_PUT(f) j[#f] = exact(o.f);
  STA_EVAL_OUTCOME_FIELDS(STA_PUT)
#undef STA_PUT
  return j;
}
Outcome outcome_from_json(const json& j) {
  Outcome o;
#define STA_GET(f) read_exact(j.at(#f), o.f);
  STA_EVAL_OUTCOME_FIELDS(STA_GET)
#undef STA_GET
  return o;
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / static_cast<double>(v.size());
}
double p95(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(std::ceil(0.95 * static_cast<double>(v.size()))) - 1)];
}

// The published tables (../shared/icd/README.md), mean errors: trans x y z mag (mm), rot x y
// z mag (deg). Table 1: Bit Carousel; Table 2: OS container.
using Published = std::map<std::string, std::array<double, 8>>;
const std::map<std::string, Published> kPublishedByTarget = {
    {"bit_carousel",
     {{"far", {0.266, 0.412, 0.754, 0.830, 0.234, 0.121, 0.043, 0.414}},
      {"intermediate", {0.065, 0.155, 0.328, 0.331, 0.104, 0.049, 0.024, 0.287}},
      {"close", {0.049, 0.14, 0.412, 0.409, 0.067, 0.189, 0.022, 0.201}}}},
    {"os_container",
     {{"far", {0.234, 0.330, 6.557, 6.501, 2.835, 2.246, 0.173, 4.861}},
      {"intermediate", {0.042, 0.200, 1.261, 1.240, 0.733, 1.547, 0.092, 1.659}},
      {"close", {0.035, 0.089, 0.532, 1.263, 0.690, 0.775, 0.109, 1.164}}}},
};
const Published& published_for(const std::string& target) {
  static const Published none;
  const auto it = kPublishedByTarget.find(target);
  return it == kPublishedByTarget.end() ? none : it->second;
}
std::string target_title(const std::string& target) {
  return target == "bit_carousel"   ? "Bit Carousel"
         : target == "os_container" ? "OS container"
         : target == "os_lid"       ? "OS lid (tag board)"
         : target == "workbench"    ? "Workbench (tag board)"
         : target == kBothBoards    ? "Tag boards (os_lid, workbench)"
                                    : target;
}
std::string table_name(const std::string& target) {
  return target == "bit_carousel" ? "Table 1" : target == "os_container" ? "Table 2" : "table";
}
const std::vector<std::string> kViewOrder = {"far", "intermediate", "close"};
const std::vector<std::string> kComponents = {"Trans X [mm]", "Trans Y [mm]", "Trans Z [mm]", "Trans Mag [mm]",
                                              "Rot X [deg]",  "Rot Y [deg]",  "Rot Z [deg]",  "Rot Mag [deg]"};

struct Summary {
  int n = 0, ok = 0, alarm = 0, failed = 0, confident_wrong = 0, successes = 0;
  int over_3_sigma = 0;  // ok poses with some component beyond 3 reported sigmas (over 5: confident wrong)
  std::array<double, 8> mean_err{}, p95_err{};
  double norm_rms_sigma = NAN, norm_max_sigma = NAN, norm_rms_crb = NAN;
  // Mahalanobis distance (translation, rotation, pose): mean, p95, max; and the mean of the
  // pose's squared distance, 6 when the covariance is right (chi-square, 6 dof).
  std::array<double, 3> d_mean{NAN, NAN, NAN}, d_p95{NAN, NAN, NAN}, d_max{NAN, NAN, NAN};
  double d2_pose_mean = NAN;
  double glove_mean_mm = NAN, glove_p95_mm = NAN;
  int glove_n = 0;
  int static_in_view = 0, static_detected = 0, static_used = 0;
  int slots_in_view = 0, slots_detected = 0, slots_matched = 0, slots_matched_wrong = 0;
  int tags_visible = 0, tags_visible_used = 0, tags_used = 0, tags_ignored = 0, corners = 0;
  double corner_rms_px = NAN, corner_rms_norm = NAN, corner_max_px = NAN;
  double corner_rms_norm_full = NAN;  // sqrt(mean d^2 / 2) under the 2x2 covariances: 1 when they are right
  int corners_full = 0;
  double mean_ms = NAN;
};

Summary summarize(const std::vector<const Outcome*>& os) {
  Summary s;
  s.n = static_cast<int>(os.size());
  std::array<std::vector<double>, 8> comp;
  std::vector<double> ns, nc, glove, ms, d2;
  std::array<std::vector<double>, 3> dist;
  for (const auto* o : os) {
    ms.push_back(o->ms);
    s.static_in_view += o->static_in_view;
    s.static_detected += o->static_detected;
    s.static_used += o->static_used;
    s.slots_in_view += o->slots_in_view;
    s.slots_detected += o->slots_detected;
    s.slots_matched += o->slots_matched;
    s.slots_matched_wrong += o->slots_matched_wrong;
    s.tags_visible += o->tags_visible;
    s.tags_visible_used += o->tags_visible_used;
    s.tags_used += o->tags_used;
    s.tags_ignored += o->tags_ignored;
    if (o->corners) {
      s.corner_rms_px = (std::isnan(s.corner_rms_px) ? 0 : s.corner_rms_px) + o->corner_sq_px;  // sums until the end
      s.corner_rms_norm = (std::isnan(s.corner_rms_norm) ? 0 : s.corner_rms_norm) + o->corner_sq_norm;
      s.corner_max_px = std::max(std::isnan(s.corner_max_px) ? 0 : s.corner_max_px, o->corner_max_px);
      s.corners += o->corners;
      if (o->corners_full) {
        s.corner_rms_norm_full = (std::isnan(s.corner_rms_norm_full) ? 0 : s.corner_rms_norm_full) + o->corner_d2_full;
        s.corners_full += o->corners_full;
      }
    }
    if (o->status == "ok") ++s.ok;
    else if (o->status == "alarm") ++s.alarm;
    else ++s.failed;
    if (o->status != "ok" || !o->has_pose) continue;
    if (o->confident_wrong()) ++s.confident_wrong;
    else ++s.successes;
    if (o->max_sigma_ratio() > 3) ++s.over_3_sigma;
    dist[0].push_back(o->d_trans);
    dist[1].push_back(o->d_rot);
    dist[2].push_back(o->d_pose);
    d2.push_back(o->d_pose * o->d_pose);
    for (int i = 0; i < 3; ++i) {
      comp[static_cast<size_t>(i)].push_back(std::abs(o->trans_mm[i]));
      comp[static_cast<size_t>(4 + i)].push_back(std::abs(o->rot_deg[i]));
      ns.push_back(o->trans_mm[i] / o->trans_sigma_mm[i]);
      ns.push_back(o->rot_deg[i] / o->rot_sigma_deg[i]);
      nc.push_back(o->trans_mm[i] / o->trans_crb_mm[i]);
      nc.push_back(o->rot_deg[i] / o->rot_crb_deg[i]);
    }
    comp[3].push_back(o->trans_mm.norm());
    comp[7].push_back(o->rot_deg.norm());
    if (o->has_glove) glove.push_back(o->glove_err_mm.norm());
  }
  for (size_t k = 0; k < 8; ++k) {
    s.mean_err[k] = mean(comp[k]);
    s.p95_err[k] = p95(comp[k]);
  }
  auto rms = [](const std::vector<double>& v) {
    double q = 0;
    for (double x : v) q += x * x;
    return v.empty() ? NAN : std::sqrt(q / static_cast<double>(v.size()));
  };
  s.norm_rms_sigma = rms(ns);
  s.norm_rms_crb = rms(nc);
  s.norm_max_sigma = 0;
  for (double x : ns) s.norm_max_sigma = std::max(s.norm_max_sigma, std::abs(x));
  for (size_t k = 0; k < 3; ++k) {
    s.d_mean[k] = mean(dist[k]);
    s.d_p95[k] = p95(dist[k]);
    s.d_max[k] = dist[k].empty() ? NAN : *std::max_element(dist[k].begin(), dist[k].end());
  }
  s.d2_pose_mean = mean(d2);
  if (s.corners) {
    s.corner_rms_px = std::sqrt(s.corner_rms_px / s.corners);
    s.corner_rms_norm = std::sqrt(s.corner_rms_norm / s.corners);
  }
  if (s.corners_full) {
    s.corner_rms_norm_full = std::sqrt(s.corner_rms_norm_full / s.corners_full / 2.0);
  }
  s.glove_mean_mm = mean(glove);
  s.glove_p95_mm = p95(glove);
  s.glove_n = static_cast<int>(glove.size());
  s.mean_ms = mean(ms);
  return s;
}

json summary_json(const Summary& s) {
  json j;
  j["captures"] = s.n;
  j["ok"] = s.ok;
  j["alarm"] = s.alarm;
  j["failed"] = s.failed;
  j["success_rate"] = s.n ? static_cast<double>(s.successes) / s.n : 0.0;
  j["confident_wrong"] = s.confident_wrong;
  for (size_t k = 0; k < 8; ++k) {
    j["mean"][kComponents[k]] = s.mean_err[k];
    j["p95"][kComponents[k]] = s.p95_err[k];
  }
  j["normalised_error_rms_vs_reported_sigma"] = s.norm_rms_sigma;
  j["normalised_error_max_vs_reported_sigma"] = s.norm_max_sigma;
  j["normalised_error_rms_vs_crb"] = s.norm_rms_crb;
  j["over_3_sigma"] = s.over_3_sigma;
  const char* names[3] = {"translation", "rotation", "pose"};
  for (size_t k = 0; k < 3; ++k)
    j["mahalanobis"][names[k]] = {{"mean", s.d_mean[k]}, {"p95", s.d_p95[k]}, {"max", s.d_max[k]}};
  j["mahalanobis"]["pose_d2_mean"] = s.d2_pose_mean;
  j["glove_error_mean_mm"] = s.glove_mean_mm;
  j["glove_error_p95_mm"] = s.glove_p95_mm;
  j["glove_measured"] = s.glove_n;
  j["static_bolts_in_view"] = s.static_in_view;
  j["static_bolts_detected"] = s.static_detected;
  j["static_bolts_used"] = s.static_used;
  j["slots_in_view"] = s.slots_in_view;
  j["slots_detected"] = s.slots_detected;
  j["slots_matched"] = s.slots_matched;
  j["slots_matched_wrong"] = s.slots_matched_wrong;
  j["slot_recall"] = s.slots_in_view ? static_cast<double>(s.slots_detected) / s.slots_in_view : NAN;
  j["tags_visible"] = s.tags_visible;
  j["tags_visible_used"] = s.tags_visible_used;
  j["tags_used"] = s.tags_used;
  j["tags_ignored"] = s.tags_ignored;
  j["tag_recall"] = s.tags_visible ? static_cast<double>(s.tags_visible_used) / s.tags_visible : NAN;
  j["corners_compared"] = s.corners;
  j["corner_error_rms_px"] = s.corner_rms_px;
  j["corner_error_max_px"] = s.corner_max_px;
  j["corner_error_rms_vs_sigma"] = s.corner_rms_norm;
  j["corner_error_rms_vs_covariance"] = s.corner_rms_norm_full;
  j["mean_time_ms"] = s.mean_ms;
  return j;
}

std::string fmt3(double v) { return std::isnan(v) ? "-" : fmt::format("{:.3f}", v); }
// Error cells carry one decimal more than the published table: our errors reach 0.1 um.
std::string fmt4(double v) { return std::isnan(v) ? "-" : fmt::format("{:.4f}", v); }

// The groups of a table in reading order: far, intermediate, close (a tag board's group
// "os_lid far tilted": by target, then viewpoint, the nominal view before the tilted one).
template <class Map>
std::vector<std::string> ordered_groups(const Map& by_view) {
  auto key = [](const std::string& g) {
    for (size_t r = 0; r < kViewOrder.size(); ++r) {
      const std::string& v = kViewOrder[r];
      for (size_t at = g.find(v); at != std::string::npos; at = g.find(v, at + 1)) {
        const bool starts = at == 0 || g[at - 1] == ' ', ends = at + v.size() == g.size() || g[at + v.size()] == ' ';
        if (starts && ends) return std::make_tuple(g.substr(0, at), r, g.substr(at + v.size()));
      }
    }
    return std::make_tuple(g, kViewOrder.size(), std::string());
  };
  std::vector<std::string> views;
  for (const auto& [v, s] : by_view) views.push_back(v);
  std::sort(views.begin(), views.end(), [&](const std::string& a, const std::string& b) { return key(a) < key(b); });
  return views;
}

// The published layout: X/Y/Z on one row, magnitude on the next.
std::string table1(const std::map<std::string, Summary>& by_view, bool p95s) {
  std::string md = "| component |";
  const std::vector<std::string> views = ordered_groups(by_view);
  for (const auto& v : views) md += " " + v + " |";
  md += "\n|---|";
  for (size_t i = 0; i < views.size(); ++i) md += "---|";
  md += "\n";
  auto row = [&](const std::string& name, std::initializer_list<size_t> ks) {
    md += "| " + name + " |";
    for (const auto& v : views) {
      const auto& a = p95s ? by_view.at(v).p95_err : by_view.at(v).mean_err;
      std::string cell;
      for (size_t k : ks) cell += (cell.empty() ? "" : " / ") + fmt4(a[k]);
      md += " " + cell + " |";
    }
    md += "\n";
  };
  row("Trans X/Y/Z [mm]", {0, 1, 2});
  row("Trans Mag [mm]", {3});
  row("Rot X/Y/Z [deg]", {4, 5, 6});
  row("Rot Mag [deg]", {7});
  return md;
}

// Ours over the published mean, per cell (below 1: better than published).
std::string ratio_table(const std::map<std::string, Summary>& by_view, const Published& pub) {
  std::map<std::string, Summary> ratio;
  for (const auto& [v, s] : by_view) {
    if (!pub.count(v)) continue;
    Summary r;
    for (size_t k = 0; k < 8; ++k) r.mean_err[k] = s.mean_err[k] / pub.at(v)[k];
    ratio[v] = r;
  }
  return ratio.empty() ? std::string() : table1(ratio, false);
}

void plot_by_viewpoint(const std::map<std::string, Summary>& by_view, const Published& pub, const std::string& path) {
  const int W = 900, H = 500, left = 80, bottom = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double vmax = 0;
  for (const auto& [v, s] : by_view) {
    vmax = std::max({vmax, s.mean_err[3], s.mean_err[7]});
    if (pub.count(v)) vmax = std::max({vmax, pub.at(v)[3], pub.at(v)[7]});
  }
  vmax = vmax > 0 ? vmax * 1.15 : 1.0;
  const int plot_h = H - bottom - 40;
  cv::line(img, {left, H - bottom}, {W - 20, H - bottom}, {0, 0, 0}, 1);
  cv::line(img, {left, H - bottom}, {left, 40}, {0, 0, 0}, 1);
  for (int t = 0; t <= 4; ++t) {
    const int y = H - bottom - t * plot_h / 4;
    cv::putText(img, fmt::format("{:.3f}", vmax * t / 4), {10, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  int slot = 0;
  const std::vector<std::string> groups = ordered_groups(by_view);
  const int group_w = (W - left - 40) / std::max<int>(3, static_cast<int>(groups.size()));
  const int bar_w = std::min(45, (group_w - 20) / 4 - 5);
  for (const auto& v : groups) {
    const auto& s = by_view.at(v);
    const int x0 = left + 20 + slot * group_w;
    const double pt = pub.count(v) ? pub.at(v)[3] : NAN, pr = pub.count(v) ? pub.at(v)[7] : NAN;
    const double vals[4] = {s.mean_err[3], pt, s.mean_err[7], pr};
    const cv::Scalar colors[4] = {{200, 80, 0}, {230, 190, 150}, {0, 100, 220}, {150, 190, 250}};
    for (int b = 0; b < 4; ++b) {
      const int h = std::isnan(vals[b]) ? 0 : static_cast<int>(vals[b] / vmax * plot_h);
      cv::rectangle(img, {x0 + b * (bar_w + 10), H - bottom - h}, {x0 + b * (bar_w + 10) + bar_w, H - bottom}, colors[b], cv::FILLED);
    }
    cv::putText(img, v, {x0, H - bottom + 25 + 15 * (slot % 2)}, cv::FONT_HERSHEY_SIMPLEX, groups.size() > 3 ? 0.4 : 0.6, {0, 0, 0}, 1);
    ++slot;
  }
  cv::putText(img, "mean error by viewpoint: trans mag mm (ours dark blue, published light) / rot mag deg (ours orange, published light)",
              {10, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.42, {0, 0, 0}, 1);
  cv::imwrite(path, img);
}

void plot_vs_sun(const std::vector<Outcome>& outs, const std::string& path) {
  const int W = 900, H = 500, left = 80, bottom = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double vmax = 0;
  for (const auto& o : outs)
    if (o.status == "ok" && o.has_pose) vmax = std::max(vmax, o.trans_mm.norm());
  vmax = vmax > 0 ? vmax * 1.1 : 1.0;
  const int plot_h = H - bottom - 40, plot_w = W - left - 30;
  cv::line(img, {left, H - bottom}, {W - 20, H - bottom}, {0, 0, 0}, 1);
  cv::line(img, {left, H - bottom}, {left, 40}, {0, 0, 0}, 1);
  for (int t = 0; t <= 4; ++t) {
    const int y = H - bottom - t * plot_h / 4;
    cv::putText(img, fmt::format("{:.2f}", vmax * t / 4), {10, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
    const int x = left + t * plot_w / 4;
    cv::putText(img, fmt::format("{}", 90 * t / 4), {x - 8, H - bottom + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  }
  const std::map<std::string, cv::Scalar> col = {{"far", {200, 80, 0}}, {"intermediate", {0, 160, 0}}, {"close", {0, 0, 220}}};
  for (const auto& o : outs) {
    if (std::isnan(o.sun_el)) continue;
    const int x = left + static_cast<int>(o.sun_el / 90.0 * plot_w);
    const cv::Scalar c = col.count(o.viewpoint) ? col.at(o.viewpoint) : cv::Scalar(80, 80, 80);
    if (o.status == "ok" && o.has_pose) {
      const int y = H - bottom - static_cast<int>(o.trans_mm.norm() / vmax * plot_h);
      cv::circle(img, {x, y}, 4, c, cv::FILLED);
    } else {
      cv::drawMarker(img, {x, H - bottom - 8}, c, cv::MARKER_TILTED_CROSS, 10, 2);  // not ok
    }
  }
  cv::putText(img, "translation error magnitude (mm) vs sun elevation (deg); blue far, green intermediate, red close; x = not ok",
              {10, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.42, {0, 0, 0}, 1);
  cv::imwrite(path, img);
}

// Success against the prior's error: captures binned by the larger of |t_prior - t_true| in
// cm and |rotvec(R_prior R_true^T)| in deg, bins 5 wide centred on 0, 5, 10, ... (the
// magnitudes of scripts/os-prior-sweep.sh fall on the centres).
struct PriorBin {
  int centre = 0;  // cm / deg
  int n = 0, successes = 0, ok = 0, alarm = 0, failed = 0, confident_wrong = 0;
  double t_max_mm = 0, r_max_deg = 0;
};
std::map<int, PriorBin> success_vs_prior(const std::vector<const Outcome*>& os) {
  std::map<int, PriorBin> bins;
  for (const auto* o : os) {
    if (std::isnan(o->prior_t_mm) || o->status == "unreadable") continue;
    const double level = std::max(o->prior_t_mm / 10.0, o->prior_r_deg);
    const int c = 5 * static_cast<int>(std::floor(level / 5.0 + 0.5));
    auto& b = bins[c];
    b.centre = c;
    ++b.n;
    b.successes += o->success();
    if (o->status == "ok") ++b.ok;
    else if (o->status == "alarm") ++b.alarm;
    else ++b.failed;
    b.confident_wrong += o->status == "ok" && o->has_pose && o->confident_wrong();
    b.t_max_mm = std::max(b.t_max_mm, o->prior_t_mm);
    b.r_max_deg = std::max(b.r_max_deg, o->prior_r_deg);
  }
  return bins;
}

std::string prior_table(const std::map<int, PriorBin>& bins) {
  std::string md = "| prior error (max of cm, deg) | captures | success rate | ok | alarm | failed | confident wrong | largest |t| mm / |r| deg in bin |\n"
                   "|---|---|---|---|---|---|---|---|\n";
  for (const auto& [c, b] : bins)
    md += fmt::format("| {} ({:.1f}-{:.1f}) | {} | {:.1f} % | {} | {} | {} | {} | {:.1f} / {:.2f} |\n", c, std::max(0.0, c - 2.5), c + 2.5, b.n,
                      b.n ? 100.0 * b.successes / b.n : 0.0, b.ok, b.alarm, b.failed, b.confident_wrong, b.t_max_mm, b.r_max_deg);
  return md;
}

void plot_success_vs_prior(const std::map<int, PriorBin>& bins, double bound_cm, const std::string& path) {
  const int W = 900, H = 500, left = 80, bottom = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  int xmax = 20;
  for (const auto& [c, b] : bins) xmax = std::max(xmax, c);
  const int plot_h = H - bottom - 40, plot_w = W - left - 40;
  auto X = [&](double v) { return left + static_cast<int>(v / xmax * plot_w); };
  auto Y = [&](double rate) { return H - bottom - static_cast<int>(rate * plot_h); };
  cv::line(img, {left, H - bottom}, {W - 20, H - bottom}, {0, 0, 0}, 1);
  cv::line(img, {left, H - bottom}, {left, 40}, {0, 0, 0}, 1);
  for (int t = 0; t <= 4; ++t)
    cv::putText(img, fmt::format("{:.0f} %", 25.0 * t), {10, Y(0.25 * t) + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  for (int c = 0; c <= xmax; c += 5)
    cv::putText(img, std::to_string(c), {X(c) - 8, H - bottom + 22}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 0}, 1);
  // The ICD's bound (arm/viewpoints.yaml): success must hold up to it.
  cv::line(img, {X(bound_cm), H - bottom}, {X(bound_cm), 40}, {150, 150, 150}, 1);
  cv::line(img, {left, Y(0.99)}, {W - 20, Y(0.99)}, {150, 150, 150}, 1);
  cv::Point prev(-1, -1);
  for (const auto& [c, b] : bins) {
    const cv::Point p(X(c), Y(b.n ? static_cast<double>(b.successes) / b.n : 0.0));
    if (prev.x >= 0) cv::line(img, prev, p, {200, 80, 0}, 2);
    cv::circle(img, p, 5, {200, 80, 0}, cv::FILLED);
    cv::putText(img, fmt::format("n={}", b.n), {p.x - 15, p.y - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1);
    prev = p;
  }
  cv::putText(img, fmt::format("success rate vs prior error (max of |t| cm, |r| deg); grey: the ICD bound {:.0f} and 99 %", bound_cm),
              {10, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  cv::imwrite(path, img);
}

// Static bolts whose whole head lies inside the frame at the true pose, with their true image
// centres: what a detector that misses nothing would find (a bolt in shadow still counts: it
// must be found there too).
std::vector<std::pair<int, Eigen::Vector2d>> static_bolts_in_view(const CameraModel& cam, const BitCarouselModel& m, const Pose& truth) {
  std::vector<std::pair<int, Eigen::Vector2d>> in_view;
  const auto centers = m.static_bolt_centers();
  for (size_t i = 0; i < centers.size(); ++i) {
    const Eigen::Vector3d p = truth * centers[i];
    if (p.z() <= 0) continue;
    const double r = cam.fx * m.bolt_head_radius_m / p.z();
    const Eigen::Vector2d q = project_point<double>(cam, p);
    if (q.x() >= r && q.y() >= r && q.x() <= cam.width - 1 - r && q.y() <= cam.height - 1 - r) in_view.emplace_back(static_cast<int>(i), q);
  }
  return in_view;
}

// OS slots expected at the true pose and how the localization found them (Outcome's slot
// counts). A slot is detected when a detection with a measured centre lies within half the
// slot's apparent boss radius of where the truth puts the centre of the circle it measured.
void os_slot_recall(const Capture& c, const Icd& icd, const Pose& truth, const os_container::Localization* loc, Outcome& o) {
  const auto& model = icd.os_container;
  const auto view = os_view_context(c, icd);
  const auto expected = os_container::slots_expected_in_view(c.camera, model, truth, view.held_tube);
  const double f = 0.5 * (c.camera.fx + c.camera.fy);
  auto near_truth = [&](int slot, const os_container::SlotDetection& d) {
    const Eigen::Vector3d centre = model.slot_center(slot);
    const double r_px = f * model.chamfer_radius_m / (truth * centre).z();
    return std::isfinite(d.sigma_px) && (d.center_px - os_container::predicted_feature_px(c.camera, centre, d, truth)).norm() < 0.5 * r_px;
  };
  for (int i = 0; i < model.slot_count(); ++i) {
    if (!expected[static_cast<size_t>(i)]) continue;
    ++o.slots_in_view;
    const bool found = loc && std::any_of(loc->detections.begin(), loc->detections.end(),
                                          [&](const os_container::SlotDetection& d) { return near_truth(i, d); });
    o.slots_detected += found;
    if (!found) o.slots_missed.push_back(i);
  }
  if (!loc) return;
  for (const auto& [slot, j] : loc->matches) {
    const bool right = static_cast<size_t>(j) < loc->detections.size() && near_truth(slot, loc->detections[static_cast<size_t>(j)]);
    o.slots_matched += right;
    o.slots_matched_wrong += !right;
  }
}

// The layout tags a detector that misses nothing would find at the true pose: all four
// corners of the black square inside the image and, where the truth records occluders
// (truth.tags.list, role "layout"), none of them hidden.
std::vector<size_t> tags_visible(const CameraModel& cam, const TagBoardModel& m, const Pose& truth, const json& t) {
  std::set<int> hidden;
  if (t.contains("tags") && t["tags"].is_object() && t["tags"].contains("list") && t["tags"]["list"].is_array())
    for (const auto& e : t["tags"]["list"])
      if (e.is_object() && e.value("role", "") == "layout" && e.contains("unoccluded_corners") && e["id"].is_number_integer() &&
          e["unoccluded_corners"].is_number_integer() && e["unoccluded_corners"].get<int>() < 4)
        hidden.insert(e["id"].get<int>());
  std::vector<size_t> out;
  for (size_t i = 0; i < m.tags.size(); ++i) {
    const auto q = tag_corners_image(cam, m.tags[i], truth);
    if (!q || hidden.count(m.tags[i].id)) continue;
    if (std::all_of(q->begin(), q->end(), [&](const Eigen::Vector2d& p) {
          return p.x() >= -0.5 && p.y() >= -0.5 && p.x() <= cam.width - 0.5 && p.y() <= cam.height - 0.5;
        }))
      out.push_back(i);
  }
  return out;
}

// Angle between the board normal and the line of sight to its origin (deg).
double viewing_angle_deg(const Pose& T_cam_target) {
  const Eigen::Vector3d to_cam = -T_cam_target.translation().normalized();
  return rad2deg(std::acos(std::clamp(T_cam_target.linear().col(2).dot(to_cam), -1.0, 1.0)));
}

// The tag figures of Outcome from the truth and the result's diagnostics (sta-localize's
// "tags" list: id, used, corners_px, corner_sigma_px), so that a result.json read back is
// judged like one localized here.
void tag_recall(const Capture& c, const Icd& icd, const Pose& truth, const LocalizationResult& r, Outcome& o) {
  const TagBoardModel& m = tag_board_model(icd, c.manifest.target);
  o.view_angle_deg = viewing_angle_deg(truth);
  const auto visible = tags_visible(c.camera, m, truth, c.manifest.truth);
  o.tags_visible = static_cast<int>(visible.size());
  std::set<int> used_ids;
  const auto it = r.diagnostics.find("tags");
  if (it != r.diagnostics.end() && it->is_array())
    for (const auto& d : *it) {
      if (!d.is_object() || !d.value("used", false)) {
        ++o.tags_ignored;
        continue;
      }
      const int id = d.value("id", -1);
      const auto tag = std::find_if(m.tags.begin(), m.tags.end(), [&](const TagMarker& k) { return k.id == id; });
      if (tag == m.tags.end()) continue;
      used_ids.insert(id);
      ++o.tags_used;
      const auto q = tag_corners_image(c.camera, *tag, truth);
      if (!q || !d.contains("corners_px") || !d["corners_px"].is_array() || d["corners_px"].size() != 4) continue;
      for (size_t k = 0; k < 4; ++k) {
        const Eigen::Vector2d e = Eigen::Vector2d(d["corners_px"][k][0].get<double>(), d["corners_px"][k][1].get<double>()) - (*q)[k];
        o.corner_sq_px += e.squaredNorm();
        o.corner_max_px = std::max(o.corner_max_px, e.norm());
        const double sigma = d.contains("corner_sigma_px") && d["corner_sigma_px"].size() == 4 ? d["corner_sigma_px"][k].get<double>() : NAN;
        o.corner_sq_norm += sigma > 0 ? e.squaredNorm() / (sigma * sigma) / 2.0 : NAN;  // per axis
        ++o.corners;
        {
          const Eigen::Vector2d eu0 = undistort_pixel(c.camera, Eigen::Vector2d(d["corners_px"][k][0].get<double>(),
                                                                                  d["corners_px"][k][1].get<double>())) -
                                      undistort_pixel(c.camera, (*q)[k]);
          const auto cv2 = d.find("corner_covariance_px2");
          if (cv2 != d.end() && cv2->is_array() && cv2->size() == 4)
            o.corner_records.push_back({eu0.x(), eu0.y(), (*cv2)[k][0].get<double>(), (*cv2)[k][1].get<double>(), (*cv2)[k][2].get<double>()});
          else
            o.corner_records.push_back({eu0.x(), eu0.y(), sigma * sigma, 0.0, sigma * sigma});
        }
        const auto cov = d.find("corner_covariance_px2");
        if (cov != d.end() && cov->is_array() && cov->size() == 4 && (*cov)[k].is_array() && (*cov)[k].size() == 3) {
          Eigen::Matrix2d C;
          C << (*cov)[k][0].get<double>(), (*cov)[k][1].get<double>(), (*cov)[k][1].get<double>(), (*cov)[k][2].get<double>();
          const Eigen::Vector2d eu = undistort_pixel(c.camera, Eigen::Vector2d(d["corners_px"][k][0].get<double>(),
                                                                                 d["corners_px"][k][1].get<double>())) -
                                     undistort_pixel(c.camera, (*q)[k]);
          const Eigen::LDLT<Eigen::Matrix2d> ldlt(C);
          if (ldlt.isPositive() && C.determinant() > 0) {
            o.corner_d2_full += eu.dot(ldlt.solve(eu));
            ++o.corners_full;
          }
        }
      }
    }
  for (size_t i : visible) {
    if (used_ids.count(m.tags[i].id)) ++o.tags_visible_used;
    else o.tags_missed.push_back(m.tags[i].id);
  }
}

// `localized`: r comes from localizing here (detail holds the detections), not from a
// result.json, so that feature recall can be counted.
Outcome evaluate(const Capture& c, const Icd& icd, const LocalizationResult& r, const LocalizeDetail& detail, double ms,
                 bool localized) {
  Outcome o;
  o.capture = c.dir.filename().string();
  o.target = c.manifest.target;
  o.status = r.status;
  o.error = r.error;
  o.ms = ms;
  const json& t = c.manifest.truth;
  o.viewpoint = t.value("viewpoint", "unknown");
  o.group = is_tag_board(o.target) ? o.target + " " + o.viewpoint + (t.contains("view_perturbation") ? " tilted" : "") : o.viewpoint;
  if (t.contains("seed") && t["seed"].is_number_unsigned()) o.seed = t["seed"].get<std::uint64_t>();
  o.set = seed_set(o.target, o.seed);
  if (t.contains("effects") && t["effects"].is_object())
    for (auto it = t["effects"].begin(); it != t["effects"].end(); ++it) o.effects.push_back(it.key());
  if (t.contains("sun_elevation_deg")) o.sun_el = t["sun_elevation_deg"].get<double>();
  if (t.contains("sun_azimuth_deg")) o.sun_az = t["sun_azimuth_deg"].get<double>();
  if (c.manifest.prior_T_cam_target && t.contains("T_cam_target")) {
    const PoseError e = pose_error(*c.manifest.prior_T_cam_target, pose_from_json(t["T_cam_target"], "truth.T_cam_target"));
    o.prior_t_mm = e.translation_m.norm() * 1000.0;
    o.prior_r_deg = rad2deg(e.rotation_rad.norm());
  }
  if (r.T_cam_target && t.contains("T_cam_target")) {
    const Pose truth = pose_from_json(t["T_cam_target"], "truth.T_cam_target");
    const PoseError e = pose_error(*r.T_cam_target, truth);
    o.has_pose = true;
    o.rot_deg = e.rotation_rad * 180.0 / M_PI;
    o.trans_mm = e.translation_m * 1000.0;
    // Without a covariance (or a CRB) the ratios are NaN: such a pose is never counted as
    // confidently wrong, and the tables show "-".
    const Eigen::Matrix<double, 6, 6> C = r.covariance_6x6 ? *r.covariance_6x6 : Eigen::Matrix<double, 6, 6>::Constant(NAN);
    const auto crb_it = r.diagnostics.find("crb_sigma_rotvec_rad_t_m");
    const bool has_crb = crb_it != r.diagnostics.end() && crb_it->is_array() && crb_it->size() == 6;
    for (int i = 0; i < 3; ++i) {
      o.rot_sigma_deg[i] = std::sqrt(C(i, i)) * 180.0 / M_PI;
      o.trans_sigma_mm[i] = std::sqrt(C(3 + i, 3 + i)) * 1000.0;
      o.rot_crb_deg[i] = has_crb ? (*crb_it)[static_cast<size_t>(i)].get<double>() * 180.0 / M_PI : NAN;
      o.trans_crb_mm[i] = has_crb ? (*crb_it)[static_cast<size_t>(3 + i)].get<double>() * 1000.0 : NAN;
    }
    Eigen::Matrix<double, 6, 1> ev;
    ev << e.rotation_rad, e.translation_m;
    auto dist = [](const auto& v, const auto& M) {
      if (!M.allFinite()) return static_cast<double>(NAN);
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(M);
      return ldlt.info() == Eigen::Success ? std::sqrt(std::max(0.0, v.dot(ldlt.solve(v)))) : NAN;
    };
    o.d_rot = dist(Eigen::VectorXd(ev.head<3>()), Eigen::MatrixXd(C.topLeftCorner<3, 3>()));
    o.d_trans = dist(Eigen::VectorXd(ev.tail<3>()), Eigen::MatrixXd(C.bottomRightCorner<3, 3>()));
    o.d_pose = dist(Eigen::VectorXd(ev), Eigen::MatrixXd(C));
  }
  if (localized && t.contains("T_cam_target") && c.manifest.target == "os_container")
    os_slot_recall(c, icd, pose_from_json(t["T_cam_target"], "truth.T_cam_target"),
                   detail.os_container ? &*detail.os_container : nullptr, o);
  if (t.contains("T_cam_target") && is_tag_board(c.manifest.target))
    tag_recall(c, icd, pose_from_json(t["T_cam_target"], "truth.T_cam_target"), r, o);
  if (localized && t.contains("T_cam_target") && c.manifest.target == "bit_carousel") {
    const auto in_view = static_bolts_in_view(c.camera, icd.bit_carousel, pose_from_json(t["T_cam_target"], "truth.T_cam_target"));
    o.static_in_view = static_cast<int>(in_view.size());
    if (const auto& loc = detail.bit_carousel) {
      const Pose truth = pose_from_json(t["T_cam_target"], "truth.T_cam_target");
      const auto centers = icd.bit_carousel.static_bolt_centers();
      for (const auto& [i, q] : in_view) {
        const double r_socket = c.camera.fx * icd.bit_carousel.bolt_socket_radius_m / (truth * centers[static_cast<size_t>(i)]).z();
        const bool found = std::any_of(loc->detections.begin(), loc->detections.end(), [&](const bit_carousel::BoltDetection& d) {
          return (d.center_px - q).norm() < 0.5 * r_socket;
        });
        const bool used = std::any_of(loc->static_matches.begin(), loc->static_matches.end(),
                                      [&](const std::pair<int, int>& mj) { return mj.first == i; });
        o.static_detected += found;
        o.static_used += used;
        if (!found) o.static_missed.push_back(i);
      }
    } else {
      for (const auto& [i, q] : in_view) o.static_missed.push_back(i);
    }
  }
  if (r.glove_offset_mm && t.contains("glove_offset_mm")) {
    o.has_glove = true;
    o.glove_err_mm = *r.glove_offset_mm - Eigen::Vector2d(t["glove_offset_mm"][0].get<double>(), t["glove_offset_mm"][1].get<double>());
  }
  return o;
}

// The tables of one group of captures by viewpoint: mean (and, with `published`, the
// published means and our ratio to them), p95, status and feature recall, Mahalanobis.
std::string report_tables(const std::map<std::string, Summary>& sums, const std::string& target, bool published) {
  const Published& pub = published_for(target);
  std::string md = "Mean absolute error (ICD definitions):\n\n" + table1(sums, false) + "\n";
  if (published && !pub.empty()) {
    std::map<std::string, Summary> p;
    for (const auto& [name, s] : sums)
      if (pub.count(name)) p[name].mean_err = pub.at(name);
    if (!p.empty())
      md += "Published " + table_name(target) + " (mean) for comparison:\n\n" + table1(p, false) + "\nOurs over published (below 1: better; the goal is 0.25 or less):\n\n" +
            ratio_table(sums, pub) + "\n";
  }
  md += "95th percentile:\n\n" + table1(sums, true) + "\n";
  const bool os = target == "os_container", tag = tag_dataset(target);
  md += std::string("| viewpoint | captures | ok | alarm | failed | success rate | confident wrong (>5 sigma) | RMS err/sigma | max err/sigma | RMS err/CRB | ") +
        (os    ? "slots in view / detected (measured centre) / matched right (any slot, partly hidden ones too) / matched wrong | slot recall (detected / in view)"
         : tag ? "layout tags visible / used of those / used in all / detections ignored | corner error vs truth RMS / max [px], RMS err/sigma (isotropic; under the 2x2 covariance)"
               : "glove err mean / p95 [mm] | static bolts in view / detected / used by PnP") +
        " | mean time ms |\n|---|---|---|---|---|---|---|---|---|---|---|---|" + (os || tag ? "---|" : "") + "\n";
  for (const auto& name : ordered_groups(sums)) {
    const Summary& s = sums.at(name);
    const std::string features =
        os    ? fmt::format("{} / {} / {} / {} | {}", s.slots_in_view, s.slots_detected, s.slots_matched, s.slots_matched_wrong,
                            s.slots_in_view ? fmt::format("{:.1f} %", 100.0 * s.slots_detected / s.slots_in_view) : "-")
        : tag ? fmt::format("{} / {} / {} / {} | {} / {}, {}; {}", s.tags_visible, s.tags_visible_used, s.tags_used, s.tags_ignored,
                            fmt4(s.corner_rms_px), fmt4(s.corner_max_px), fmt3(s.corner_rms_norm), fmt3(s.corner_rms_norm_full))
              : fmt::format("{} / {} | {} / {} / {}", fmt3(s.glove_mean_mm), fmt3(s.glove_p95_mm), s.static_in_view, s.static_detected, s.static_used);
    md += fmt::format("| {} | {} | {} | {} | {} | {:.1f} % | {} | {} | {} | {} | {} | {} |\n", name, s.n, s.ok, s.alarm, s.failed,
                      s.n ? 100.0 * s.successes / s.n : 0.0, s.confident_wrong, fmt3(s.norm_rms_sigma), fmt3(s.norm_max_sigma),
                      fmt3(s.norm_rms_crb), features, std::isnan(s.mean_ms) ? std::string("-") : fmt::format("{:.0f}", s.mean_ms));
  }
  md += "\nError against the reported covariance (ok poses; Mahalanobis distance d: under the right covariance d^2 is "
        "chi-square, mean 3 for translation or rotation, 6 for the pose; 3 sigma per component leaves 1 % of poses out):\n\n"
        "| viewpoint | d translation mean / p95 / max | d rotation mean / p95 / max | d pose mean / p95 / max | mean d^2 pose | "
        "RMS err/sigma | > 3 sigma | > 5 sigma (confident wrong) |\n|---|---|---|---|---|---|---|---|\n";
  for (const auto& name : ordered_groups(sums)) {
    const Summary& s = sums.at(name);
    auto cell = [&](size_t k) { return fmt3(s.d_mean[k]) + " / " + fmt3(s.d_p95[k]) + " / " + fmt3(s.d_max[k]); };
    md += fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} |\n", name, cell(0), cell(1), cell(2), fmt3(s.d2_pose_mean),
                      fmt3(s.norm_rms_sigma), s.over_3_sigma, s.confident_wrong);
  }
  return md + "\n";
}

// Issue 14's goals, per group: success >= 99 % at every ICD viewpoint, no confident wrong
// pose, and at the close viewpoints mean translation < 0.1 mm and rotation < 0.05 deg. A
// tilted group (scripts/tag-dataset.sh's steep set) is not an ICD viewpoint: reported, not
// judged. Sets `all_met` false when an ICD viewpoint misses a goal.
constexpr double kGoalSuccess = 0.99, kGoalCloseTransMm = 0.1, kGoalCloseRotDeg = 0.05;
std::string tag_goal_lines(const std::map<std::string, Summary>& sums, json& out, bool& all_met) {
  std::string md = fmt::format("Goals (issue 14): success >= {:.0f} % at every ICD viewpoint, no confident wrong pose; at the close "
                               "viewpoints mean translation < {} mm and rotation < {} deg (magnitudes).\n\n",
                               100 * kGoalSuccess, kGoalCloseTransMm, kGoalCloseRotDeg);
  all_met = true;
  for (const auto& name : ordered_groups(sums)) {
    const Summary& s = sums.at(name);
    const bool tilted = name.find("tilted") != std::string::npos;
    const bool close = name.find("close") != std::string::npos;
    const double rate = s.n ? static_cast<double>(s.successes) / s.n : 0.0;
    auto verdict = [](bool met) { return met ? "met" : "NOT MET"; };
    const bool ok_rate = rate >= kGoalSuccess, ok_cw = s.confident_wrong == 0;
    std::string line = fmt::format("- {}{}: success {:.1f} % ({}), confident wrong {} ({})", name,
                                   tilted ? " (steep stress set, not an ICD viewpoint: not judged)" : "", 100 * rate,
                                   verdict(ok_rate), s.confident_wrong, verdict(ok_cw));
    bool met = ok_rate && ok_cw;
    json g = {{"success_rate", rate}, {"success_met", ok_rate}, {"confident_wrong", s.confident_wrong}, {"judged", !tilted}};
    if (close) {
      const bool ok_t = s.mean_err[3] < kGoalCloseTransMm, ok_r = s.mean_err[7] < kGoalCloseRotDeg;
      line += fmt::format(", mean translation {} mm ({}), mean rotation {} deg ({})", fmt4(s.mean_err[3]), verdict(ok_t),
                          fmt4(s.mean_err[7]), verdict(ok_r));
      met = met && ok_t && ok_r;
      g["translation_mean_mm"] = s.mean_err[3];
      g["rotation_mean_deg"] = s.mean_err[7];
      g["accuracy_met"] = ok_t && ok_r;
    }
    g["met"] = met;
    out[name] = g;
    if (!tilted) all_met = all_met && met;
    md += line + "\n";
  }
  return md + fmt::format("\nAll goals at the ICD viewpoints: **{}**.\n\n", all_met ? "met" : "NOT MET");
}

// Accuracy of a tag-board dataset binned by a figure of each capture's truth (the viewing
// angle, the tags visible): per target and bin, the Summary of its captures.
using Bins = std::map<std::pair<std::string, int>, std::vector<const Outcome*>>;
std::string binned_table(const Bins& bins, const std::string& what, const std::function<std::string(int)>& label, json& out) {
  std::string md = "| target | " + what +
                   " | captures | success rate | failed / alarm | confident wrong | Trans Mag mean / p95 [mm] | Rot Mag mean / p95 [deg] | "
                   "tags used of visible |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& [key, os] : bins) {
    const Summary s = summarize(os);
    md += fmt::format("| {} | {} | {} | {:.1f} % | {} / {} | {} | {} / {} | {} / {} | {} / {} |\n", key.first, label(key.second), s.n,
                      s.n ? 100.0 * s.successes / s.n : 0.0, s.failed, s.alarm, s.confident_wrong, fmt4(s.mean_err[3]),
                      fmt4(s.p95_err[3]), fmt4(s.mean_err[7]), fmt4(s.p95_err[7]), s.tags_visible_used, s.tags_visible);
    out.push_back({{"target", key.first}, {"bin", label(key.second)}, {"summary", summary_json(s)}});
  }
  return md + "\n";
}

// Error magnitudes (translation mm left, rotation deg right) against a per-capture figure:
// blue far, red close (hollow: tilted); circles os_lid, squares workbench; x on the axis:
// no pose or not ok.
void plot_tag_scatter(const std::vector<const Outcome*>& outs, const std::function<double(const Outcome&)>& x_of, double x_max,
                      const std::string& x_label, const std::string& path) {
  const int W = 1200, H = 520, pw = 540, left = 70, bottom = 60, top = 40;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  double tmax = 0, rmax = 0;
  for (const auto* o : outs)
    if (o->status == "ok" && o->has_pose) {
      tmax = std::max(tmax, o->trans_mm.norm());
      rmax = std::max(rmax, o->rot_deg.norm());
    }
  const double vmax[2] = {tmax > 0 ? tmax * 1.1 : 1.0, rmax > 0 ? rmax * 1.1 : 1.0};
  const char* names[2] = {"translation error magnitude [mm]", "rotation error magnitude [deg]"};
  const int plot_h = H - bottom - top;
  for (int panel = 0; panel < 2; ++panel) {
    const int x0 = left + panel * (pw + 60);
    cv::line(img, {x0, H - bottom}, {x0 + pw, H - bottom}, {0, 0, 0}, 1);
    cv::line(img, {x0, H - bottom}, {x0, top}, {0, 0, 0}, 1);
    for (int t = 0; t <= 4; ++t) {
      const int y = H - bottom - t * plot_h / 4;
      cv::putText(img, fmt::format("{:.3f}", vmax[panel] * t / 4), {x0 - 60, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1);
      cv::putText(img, fmt::format("{:.0f}", x_max * t / 4), {x0 + t * pw / 4 - 8, H - bottom + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                  {0, 0, 0}, 1);
    }
    cv::putText(img, names[panel], {x0 + 10, top - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 0, 0}, 1);
    for (const auto* o : outs) {
      const double xv = x_of(*o);
      if (std::isnan(xv)) continue;
      const int x = x0 + static_cast<int>(std::clamp(xv / x_max, 0.0, 1.0) * pw);
      const cv::Scalar c = o->viewpoint == "close" ? cv::Scalar(0, 0, 220) : cv::Scalar(200, 80, 0);
      const bool hollow = o->group.find("tilted") != std::string::npos;
      if (o->status == "ok" && o->has_pose) {
        const double v = panel == 0 ? o->trans_mm.norm() : o->rot_deg.norm();
        const int y = H - bottom - static_cast<int>(std::min(1.0, v / vmax[panel]) * plot_h);
        const int fill = hollow ? 1 : cv::FILLED;
        if (o->target == "workbench") cv::rectangle(img, {x - 4, y - 4}, {x + 4, y + 4}, c, fill);
        else cv::circle(img, {x, y}, 4, c, fill);
      } else {
        cv::drawMarker(img, {x, H - bottom - 8}, c, cv::MARKER_TILTED_CROSS, 10, 2);
      }
    }
  }
  cv::putText(img, "x: " + x_label + "; blue far, red close, hollow tilted; circle os_lid, square workbench; x mark: not ok",
              {10, H - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1);
  cv::imwrite(path, img);
}

// The tag-board sections of the report: goals, accuracy against the viewing angle and
// against the tags visible (tables and plots), the captures whose visible tags were not all
// used. Returns the plots' names.
std::string tag_sections(const std::vector<const Outcome*>& all, const std::map<std::string, Summary>& sums,
                         const std::filesystem::path& out, json& j, std::string& md, bool& goals_met) {
  json goals = json::object();
  md += tag_goal_lines(sums, goals, goals_met);
  j["goals"] = goals;
  j["goals_met"] = goals_met;
  Bins by_angle, by_tags;
  double angle_max = 60;
  for (const auto* o : all) {
    if (o->status == "unreadable" || std::isnan(o->view_angle_deg)) continue;
    by_angle[{o->target, static_cast<int>(std::floor(o->view_angle_deg / 10.0))}].push_back(o);
    by_tags[{o->target, o->tags_visible}].push_back(o);
    angle_max = std::max(angle_max, 10.0 * std::ceil(o->view_angle_deg / 10.0));
  }
  json ja = json::array(), jt = json::array();
  md += "Accuracy against the viewing angle (between the board normal and the line of sight to its origin, true pose; bins "
        "10 deg wide):\n\n" +
        binned_table(by_angle, "viewing angle [deg]", [](int b) { return fmt::format("{}-{}", 10 * b, 10 * b + 10); }, ja);
  md += "Accuracy against the layout tags visible (all four corners in the image and, where the truth records occluders, "
        "none hidden; true pose):\n\n" +
        binned_table(by_tags, "tags visible", [](int b) { return std::to_string(b); }, jt);
  j["accuracy_vs_viewing_angle"] = ja;
  j["accuracy_vs_tags_visible"] = jt;
  plot_tag_scatter(all, [](const Outcome& o) { return o.view_angle_deg; }, angle_max, "viewing angle [deg]",
                   (out / "error_vs_viewing_angle.png").string());
  plot_tag_scatter(all, [](const Outcome& o) { return o.status == "unreadable" ? NAN : static_cast<double>(o.tags_visible); }, 4.0,
                   "layout tags visible", (out / "error_vs_tags_visible.png").string());
  std::string missed;
  for (const auto* o : all)
    if (!o->tags_missed.empty()) missed += fmt::format("| {} | {} | {} | {} |\n", o->capture, o->group, o->status, fmt::join(o->tags_missed, ", "));
  if (!missed.empty())
    md += "Layout tags visible at the true pose but not used by the pose:\n\n| capture | group | status | tag ids |\n|---|---|---|---|\n" +
          missed + "\n";
  return ", `error_vs_viewing_angle.png`, `error_vs_tags_visible.png`";
}

std::map<std::string, Summary> by_viewpoint(const std::vector<const Outcome*>& os) {
  std::map<std::string, std::vector<const Outcome*>> by;
  for (const auto* o : os) by[o->group.empty() ? o->viewpoint : o->group].push_back(o);
  std::map<std::string, Summary> sums;
  for (const auto& [name, v] : by) sums[name] = summarize(v);
  return sums;
}

json sums_json(const std::map<std::string, Summary>& sums) {
  json jv = json::object();
  for (const auto& [name, s] : sums) jv[name] = summary_json(s);
  return jv;
}

// What the report is made from: every capture's outcome per variant, in the dataset's order.
struct Evaluated {
  std::string dataset;             // as named in the report
  std::vector<std::string> paths;  // capture folders relative to the dataset, sorted
  std::vector<std::string> variants;
  std::vector<std::vector<Outcome>> results;  // [variant][capture]
  std::vector<std::string> unreadable;        // per capture: why it could not be read, or empty
  std::string target;
  bool tags = false, from_results = false, timing = true;
  json shard;  // {index, count} when these are one shard's captures, else null
};

// The dataset's target: one target's, or both tag boards together; nullopt for a mix.
std::optional<std::string> dataset_target(const std::set<std::string>& targets) {
  const bool tags = !targets.empty() && std::all_of(targets.begin(), targets.end(), is_tag_board);
  if (targets.size() > 1 && !tags) return std::nullopt;
  return targets.empty() ? "unknown" : targets.size() > 1 ? kBothBoards : *targets.begin();
}

int report(const Evaluated& e, const LocalizeOptions& base, const std::string& out_dir);

// The outcomes files of shards evaluated apart (sta eval --shard I/N, or sta eval of a
// dataset made with sta sim dataset --shard I/N), as one evaluation of the whole campaign:
// the captures in the order an unsharded run takes them, so that the report is the same bytes.
// Every shard must be there once, and all evaluated alike; std::runtime_error names what is not.
Evaluated merge_outcomes(const std::vector<std::string>& dirs, const std::string& label) {
  Evaluated m;
  std::map<std::string, std::pair<std::vector<Outcome>, std::string>> by_path;
  std::set<std::string> targets;
  std::set<int> shards;
  int shard_count = 0;
  for (size_t d = 0; d < dirs.size(); ++d) {
    const std::filesystem::path f = std::filesystem::path(dirs[d]) / "outcomes.json";
    json j;
    try {
      std::ifstream in(f);
      if (!in) throw std::runtime_error("cannot be read (evaluate the shard with sta eval first)");
      j = json::parse(in);
      if (j.value("format", "") != "sta-eval-outcomes/1") throw std::runtime_error("not an sta-eval-outcomes/1 file");
      const std::vector<std::string> variants = j.at("variants");
      const bool from_results = j.at("source") == "result.json", timing = j.at("timing");
      const std::string dataset = j.at("dataset");
      if (d == 0) {
        m.variants = variants;
        m.from_results = from_results;
        m.timing = timing;
        m.dataset = label.empty() ? dataset : label;
      } else if (variants != m.variants || from_results != m.from_results || timing != m.timing) {
        throw std::runtime_error("evaluated unlike " + dirs[0] + " (variants, --results or --no-timing differ)");
      } else if (label.empty() && dataset != m.dataset) {
        throw std::runtime_error("names dataset '" + dataset + "', " + dirs[0] + " names '" + m.dataset +
                                 "': give --label NAME for the merged report");
      }
      const json& sh = j.at("shard");
      const int count = sh.is_null() ? 0 : sh.at("count").get<int>();
      if (d > 0 && count != shard_count) throw std::runtime_error("is a shard of another split than " + dirs[0]);
      shard_count = count;
      if (count > 0 && !shards.insert(sh.at("index").get<int>()).second)
        throw std::runtime_error("is shard " + sh.at("index").dump() + "/" + std::to_string(count) + " again");
      for (const auto& c : j.at("captures")) {
        std::vector<Outcome> os;
        for (const auto& o : c.at("outcomes")) os.push_back(outcome_from_json(o));
        if (os.size() != m.variants.size()) throw std::runtime_error("a capture without an outcome per variant");
        targets.insert(c.at("target").get<std::string>());
        if (!by_path.emplace(c.at("path").get<std::string>(), std::pair{os, c.at("unreadable").get<std::string>()}).second)
          throw std::runtime_error("holds capture " + c.at("path").get<std::string>() + " that another shard holds too");
      }
    } catch (const std::exception& e) {
      throw std::runtime_error(f.string() + ": " + e.what());
    }
  }
  if (shard_count > 0 && static_cast<int>(shards.size()) != shard_count) {
    std::string missing;
    for (int i = 0; i < shard_count; ++i)
      if (!shards.count(i)) missing += (missing.empty() ? "" : ", ") + std::to_string(i) + "/" + std::to_string(shard_count);
    throw std::runtime_error("shard(s) " + missing + " missing: the merged report would not be the whole campaign");
  }
  targets.erase("");
  const auto target = dataset_target(targets);
  if (!target) throw std::runtime_error("the shards hold captures of several targets");
  m.target = *target;
  m.tags = tag_dataset(m.target);
  m.results.resize(m.variants.size());
  // std::map orders the paths as find_capture_dirs orders the folders (path element by
  // element under one root).
  std::vector<std::pair<std::filesystem::path, const std::pair<std::vector<Outcome>, std::string>*>> order;
  for (const auto& [path, v] : by_path) order.emplace_back(path, &v);
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [path, v] : order) {
    m.paths.push_back(path.generic_string());
    for (size_t k = 0; k < m.variants.size(); ++k) m.results[k].push_back(v->first[k]);
    m.unreadable.push_back(v->second);
  }
  return m;
}

}  // namespace

int eval_tool_main(int argc, char** argv) {
  CLI::App app{"Evaluate localization on a simulated dataset against its truth (the published tables' layout: Table 1 for "
               "the Bit Carousel, Table 2 for the OS container)"};
  std::string dataset, out_dir, shard_text, label;
  std::vector<std::string> merge_dirs;
  int jobs = 1;
  bool variants = false, from_results = false, no_timing = false;
  app.add_option("DATASET_DIR", dataset, "folder of capture folders of one target (e.g. from sta-sim dataset)");
  app.add_option("--out", out_dir, "where eval.json, eval.md and the plots go (default DATASET_DIR/eval)");
  app.add_option("-j,--jobs", jobs, "captures evaluated in parallel")->check(CLI::PositiveNumber);
  app.add_flag("--variants", variants, "also compare the PnP variants (naive centre vs ellipse centre, distortion in model vs undistorted points)");
  app.add_flag("--results", from_results,
               "evaluate the result.json each capture already holds (sta-localize's, the daemon archive's or another "
               "localizer's) instead of localizing; feature recall needs the detections and is left out");
  app.add_option("--shard", shard_text,
                 "I/N: evaluate only the captures k (in the dataset's sorted order) with k mod N = I; every evaluation "
                 "leaves outcomes.json for --merge");
  app.add_option("--merge", merge_dirs,
                 "EVAL_DIR...: instead of evaluating, merge the outcomes.json of shards evaluated apart into the report "
                 "an unsharded run gives (docs/evaluation-campaigns.md)")
      ->expected(1, -1);
  app.add_option("--label", label, "the dataset's name in the report (default: DATASET_DIR as given; with --merge the shards')");
  app.add_flag("--no-timing", no_timing,
               "leave the localization time out (the tables' ms column is -): a campaign's shards run on unlike machines, and "
               "without timing a merged report is byte-identical to the unsharded one");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  if (merge_dirs.empty() == dataset.empty()) {
    std::fprintf(stderr, "sta-eval: give DATASET_DIR, or --merge EVAL_DIR... (not both)\n");
    return 2;
  }
  if (!merge_dirs.empty() && (!shard_text.empty() || variants || from_results || no_timing)) {
    std::fprintf(stderr, "sta-eval: --merge takes the shards' own options: leave out --shard, --variants, --results and --no-timing\n");
    return 2;
  }
  Shard shard;
  try {
    if (!shard_text.empty()) shard = parse_shard(shard_text);
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "sta-eval: %s\n", e.what());
    return 2;
  }
  if (!merge_dirs.empty()) {
    Evaluated m;
    try {
      m = merge_outcomes(merge_dirs, label);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "sta-eval: --merge: %s\n", e.what());
      return 2;
    }
    if (out_dir.empty()) {
      std::fprintf(stderr, "sta-eval: --merge needs --out DIR\n");
      return 2;
    }
    return report(m, localize_options_from_icd(load_icd(default_icd_dir())), out_dir);
  }
  if (variants && from_results) {
    std::fprintf(stderr, "sta-eval: --variants localizes each capture; it cannot be combined with --results\n");
    return 2;
  }
  const Icd icd = load_icd(default_icd_dir());
  const LocalizeOptions base = localize_options_from_icd(icd);
  std::vector<std::filesystem::path> caps;
  try {
    caps = find_capture_dirs(dataset);
  } catch (const CaptureError& e) {
    std::fprintf(stderr, "sta-eval: %s\n", e.what());
    return 2;
  }
  // A dataset made as one shard (sta sim dataset --shard) is that shard of its campaign.
  json shard_json = nullptr;
  if (std::ifstream idx(std::filesystem::path(dataset) / "index.json"); idx) {
    const json ij = json::parse(idx, nullptr, false);
    if (ij.is_object() && ij.contains("shard")) shard_json = ij["shard"];
  }
  if (!shard.whole()) {
    if (!shard_json.is_null()) {
      std::fprintf(stderr, "sta-eval: %s is already shard %s of its campaign (sta sim dataset --shard): evaluate it whole\n",
                   dataset.c_str(), shard_json.dump().c_str());
      return 2;
    }
    std::vector<std::filesystem::path> mine;
    for (size_t k = 0; k < caps.size(); ++k)
      if (shard.takes(k)) mine.push_back(caps[k]);
    caps = mine;
    shard_json = {{"index", shard.index}, {"count", shard.count}};
  }
  // The manifests first: a dataset is one target's (its published table, its seed rule).
  std::vector<std::optional<Capture>> captures(caps.size());
  std::vector<std::string> unreadable(caps.size());
  std::set<std::string> targets;
  for (size_t i = 0; i < caps.size(); ++i) {
    try {
      captures[i] = read_capture(caps[i]);
      targets.insert(captures[i]->manifest.target);
    } catch (const CaptureError& e) {
      unreadable[i] = e.what();
    }
  }
  const auto one_target = dataset_target(targets);
  if (!one_target) {
    std::fprintf(stderr, "sta-eval: %s holds captures of %s: evaluate one target at a time\n", dataset.c_str(),
                 fmt::format("{}", fmt::join(targets, ", ")).c_str());
    return 2;
  }
  const std::string target = *one_target;
  const bool tags = tag_dataset(target);
  if (variants && tags) {
    std::fprintf(stderr, "sta-eval: --variants compares the circle-centre PnP variants; tag corners are points: leave it out for %s\n",
                 target.c_str());
    return 2;
  }
  const CirclePnpOptions& pnp = target == "os_container" ? base.os_container.pnp : base.bit_carousel.pnp;
  std::vector<Variant> vs = {{pnp.center_model, pnp.distortion}};
  auto variant_name = [&](size_t v) { return tags ? std::string("tag corners as points") : vs[v].name(); };
  if (variants)
    for (const auto cm : {CenterModel::kEllipseCenter, CenterModel::kPointProjection})
      for (const auto dh : {DistortionHandling::kInModel, DistortionHandling::kUndistortedPoints})
        if (!(cm == vs[0].center && dh == vs[0].distortion)) vs.push_back({cm, dh});
  std::vector<std::vector<Outcome>> results(vs.size(), std::vector<Outcome>(caps.size()));
  parallel_for(static_cast<int>(caps.size()), jobs, [&](int k) {
    const size_t i = static_cast<size_t>(k);
    try {
      if (!captures[i]) throw CaptureError(unreadable[i]);
      const Capture& c = *captures[i];
      if (from_results) {
        const std::filesystem::path rp = c.dir / "result.json";
        if (!std::filesystem::exists(rp)) throw CaptureError(rp.string() + ": no result (run sta-localize on the capture first)");
        json rj;
        try {
          std::ifstream in(rp);
          rj = json::parse(in);
        } catch (const json::exception& e) {
          throw CaptureError(rp.string() + ": " + e.what());
        }
        const LocalizationResult r = parse_result(rj, rp.string());
        results[0][i] = evaluate(c, icd, r, LocalizeDetail{}, NAN, false);
        return;
      }
      const PreprocessedCapture pre = preprocess_capture(c);
      for (size_t v = 0; v < vs.size(); ++v) {
        LocalizeOptions o = base;
        o.bit_carousel.pnp.center_model = o.os_container.pnp.center_model = vs[v].center;
        o.bit_carousel.pnp.distortion = o.os_container.pnp.distortion = vs[v].distortion;
        LocalizeDetail det;
        const auto r = localize_preprocessed(c, icd, pre, o, &det);
        results[v][i] = evaluate(c, icd, r, det, no_timing ? NAN : det.localize_ms, true);
      }
    } catch (const CaptureError& e) {
      unreadable[i] = e.what();  // each index is written by its own worker only
      for (auto& rv : results) {
        rv[i].capture = caps[i].filename().string();
        rv[i].target = target;
        rv[i].status = "unreadable";
        rv[i].error = e.what();
      }
    }
  });
  Evaluated e;
  e.dataset = label.empty() ? dataset : label;
  for (const auto& c : caps) e.paths.push_back(std::filesystem::relative(c, dataset).generic_string());
  for (size_t v = 0; v < vs.size(); ++v) e.variants.push_back(variant_name(v));
  e.results = std::move(results);
  e.unreadable = std::move(unreadable);
  e.target = target;
  e.tags = tags;
  e.from_results = from_results;
  e.timing = !no_timing;
  e.shard = shard_json;
  return report(e, base, out_dir.empty() ? (std::filesystem::path(dataset) / "eval").string() : out_dir);
}

namespace {

int report(const Evaluated& ev, const LocalizeOptions& base, const std::string& out_dir) {
  const std::string& dataset = ev.dataset;
  const std::string& target = ev.target;
  const auto& results = ev.results;
  const bool tags = ev.tags, from_results = ev.from_results;
  std::vector<std::string> unreadable_list;
  for (const auto& u : ev.unreadable)
    if (!u.empty()) unreadable_list.push_back(u);

  const std::filesystem::path out(out_dir);
  std::filesystem::create_directories(out);
  json j;
  j["dataset"] = dataset;
  j["target"] = target;
  j["captures"] = ev.paths.size();
  j["source"] = from_results ? "result.json" : "localized";
  std::string md = "# " + target_title(target) + " evaluation\n\nDataset `" + dataset + "`, " + std::to_string(ev.paths.size()) + " captures" +
                   (from_results ? " (each capture's result.json as found, not localized here)" : "") + ".\n\n";
  std::map<std::string, int> set_counts;
  {
    // Which data this is: development (tuned on) or held-out (never tuned on), by the seeds.
    std::set<std::uint64_t> seeds;
    std::map<std::string, int> effects;
    for (const auto& o : results[0]) {
      if (o.status == "unreadable") continue;
      ++set_counts[o.set];
      if (o.seed) seeds.insert(*o.seed);
      for (const auto& e : o.effects) ++effects[e];
    }
    auto count = [&](const std::string& s) { return set_counts.count(s) ? set_counts.at(s) : 0; };
    const int seeded = count("development") + count("held-out") + count("other");
    const std::string set = set_counts.size() == 1 && seeded > 0 ? set_counts.begin()->first : seeded > 0 ? "mixed" : "unknown";
    j["dataset_set"] = set;
    j["dataset_counts"] = {{"development", count("development")}, {"held_out", count("held-out")}, {"other", count("other")},
                           {"no_seed", count("no seed")}};
    j["seeds"] = seeds;
    j["effects"] = effects;
    md += fmt::format("Dataset set: **{}** ({} development, {} held-out, {} other, {} without a seed in the truth; seeds {}). "
                      "For {}: {}.\n\n",
                      set, count("development"), count("held-out"), count("other"), count("no seed"),
                      seeds.empty() ? "none" : fmt::format("{}", fmt::join(seeds, ", ")), target, seed_rule(target));
    std::string eff;
    for (const auto& [name, n] : effects) eff += fmt::format("{}{} ({})", eff.empty() ? "" : ", ", name, n);
    md += "Simulated model errors in the truth (`truth.effects`): " + (eff.empty() ? std::string("none") : eff) + ".\n\n";
  }
  int confident_wrong_default = 0;
  for (size_t v = 0; v < ev.variants.size(); ++v) {
    std::vector<const Outcome*> all;
    for (const auto& o : results[v]) all.push_back(&o);
    const auto sums = by_viewpoint(all);
    j["variants"][ev.variants[v]] = sums_json(sums);
    md += "## " + std::string(v == 0 ? "Default variant: " : "Variant: ") + ev.variants[v] + (set_counts.size() > 1 ? ", every set together" : "") +
          "\n\n" + report_tables(sums, target, v == 0);
    if (v != 0) continue;
    for (const auto& [name, s] : sums) confident_wrong_default += s.confident_wrong;
    plot_by_viewpoint(sums, published_for(target), (out / "error_vs_viewpoint.png").string());
    plot_vs_sun(results[0], (out / "error_vs_sun_elevation.png").string());
    std::string plots = "`error_vs_viewpoint.png`, `error_vs_sun_elevation.png`";
    if (set_counts.size() > 1)
      for (const auto& set : kSetOrder) {
        if (!set_counts.count(set)) continue;
        std::vector<const Outcome*> in;
        for (const auto& o : results[0])
          if (o.set == set) in.push_back(&o);
        const auto ss = by_viewpoint(in);
        j["sets"][set] = sums_json(ss);
        md += "## Set: " + set + "\n\n" + report_tables(ss, target, true);
        if (tags) {
          bool met = true;
          json g = json::object();
          md += tag_goal_lines(ss, g, met);
          j["set_goals"][set] = g;
        }
      }
    if (tags) {
      bool met = true;
      plots += tag_sections(all, sums, out, j, md, met);
    }
    if (target == "os_container") {
      const auto bins = success_vs_prior(all);
      json jb = json::array();
      for (const auto& [c, b] : bins)
        jb.push_back({{"prior_error_cm_deg", c}, {"captures", b.n}, {"successes", b.successes}, {"ok", b.ok}, {"alarm", b.alarm},
                      {"failed", b.failed}, {"confident_wrong", b.confident_wrong}, {"largest_prior_t_mm", b.t_max_mm},
                      {"largest_prior_r_deg", b.r_max_deg}});
      j["success_vs_prior_error"] = jb;
      md += "Success against the prior's error (ICD definitions, larger of |t| in cm and |r| in deg; the localizer is built for "
            "the ICD bound, " + fmt::format("{:.0f} cm / {:.0f} deg", 100 * base.os_container.prior_bound.translation_m,
                                             rad2deg(base.os_container.prior_bound.rotation_rad)) + "):\n\n" + prior_table(bins) + "\n";
      plot_success_vs_prior(bins, 100 * base.os_container.prior_bound.translation_m, (out / "success_vs_prior_error.png").string());
      plots += ", `success_vs_prior_error.png`";
    }
    md += "Plots: " + plots + ".\n\n";
    std::string bad;
    for (const auto& o : results[0])
      if (o.status != "ok" || (o.has_pose && o.confident_wrong()))
        bad += "| " + o.capture + " | " + o.group + " | " + o.status + " | " + fmt3(o.sun_el) + " | " + o.error + " |\n";
    if (!bad.empty()) md += "Captures not ok or confidently wrong:\n\n| capture | viewpoint | status | sun el | reason |\n|---|---|---|---|---|\n" + bad + "\n";
    std::string missed;
    for (const auto& o : results[0]) {
      const auto& m = target == "os_container" ? o.slots_missed : o.static_missed;
      if (!m.empty()) missed += fmt::format("| {} | {} | {} |\n", o.capture, fmt3(o.sun_el), fmt::join(m, ", "));
    }
    if (!missed.empty())
      md += target == "os_container"
                ? "Slots expected in view (in the frame, clear of the held tube) without a detection whose centre was measured:\n\n"
                  "| capture | sun el | slot |\n|---|---|---|\n" + missed + "\n"
                : "Static bolts whole in the frame that the detector did not find:\n\n| capture | sun el | static bolt |\n|---|---|---|\n" +
                      missed + "\n";
  }
  json per = json::array();
  for (const auto& o : results[0]) {
    json e = {{"capture", o.capture}, {"viewpoint", o.viewpoint}, {"status", o.status}, {"error", o.error}, {"set", o.set}};
    if (!std::isnan(o.ms)) e["time_ms"] = o.ms;
    if (o.seed) e["seed"] = *o.seed;
    if (!o.effects.empty()) e["effects"] = o.effects;
    if (!std::isnan(o.sun_el)) e["sun_elevation_deg"] = o.sun_el;
    if (!std::isnan(o.sun_az)) e["sun_azimuth_deg"] = o.sun_az;
    if (!std::isnan(o.prior_t_mm)) e["prior_error"] = {{"translation_mm", o.prior_t_mm}, {"rotation_deg", o.prior_r_deg}};
    if (o.has_pose) {
      e["rot_err_deg"] = {o.rot_deg.x(), o.rot_deg.y(), o.rot_deg.z()};
      e["trans_err_mm"] = {o.trans_mm.x(), o.trans_mm.y(), o.trans_mm.z()};
      e["rot_sigma_deg"] = {o.rot_sigma_deg.x(), o.rot_sigma_deg.y(), o.rot_sigma_deg.z()};
      e["trans_sigma_mm"] = {o.trans_sigma_mm.x(), o.trans_sigma_mm.y(), o.trans_sigma_mm.z()};
      e["mahalanobis"] = {{"translation", o.d_trans}, {"rotation", o.d_rot}, {"pose", o.d_pose}};
      e["success"] = o.success();
    }
    if (o.has_glove) e["glove_err_mm"] = {o.glove_err_mm.x(), o.glove_err_mm.y()};
    if (tags) {
      e["target"] = o.target;
      e["group"] = o.group;
      if (!std::isnan(o.view_angle_deg)) e["viewing_angle_deg"] = o.view_angle_deg;
      e["tags_visible"] = o.tags_visible;
      e["tags_visible_used"] = o.tags_visible_used;
      e["tags_used"] = o.tags_used;
      e["tags_ignored"] = o.tags_ignored;
      e["tags_missed"] = o.tags_missed;
      if (o.corners) e["corner_error_rms_px"] = std::sqrt(o.corner_sq_px / o.corners);
      if (!o.corner_records.empty()) e["corners"] = o.corner_records;  // [ex, ey (undistorted px), cov xx, xy, yy]
    } else if (target == "os_container") {
      e["slots_in_view"] = o.slots_in_view;
      e["slots_detected"] = o.slots_detected;
      e["slots_matched"] = o.slots_matched;
      e["slots_matched_wrong"] = o.slots_matched_wrong;
      e["slots_missed"] = o.slots_missed;
    } else {
      e["static_bolts_in_view"] = o.static_in_view;
      e["static_bolts_detected"] = o.static_detected;
      e["static_bolts_used"] = o.static_used;
      e["static_bolts_missed"] = o.static_missed;
    }
    per.push_back(e);
  }
  j["per_capture"] = per;
  j["unreadable"] = unreadable_list;
  // Every capture's outcome, exactly, for sta eval --merge (the report of a shard is its own).
  json oc = json::array();
  for (size_t i = 0; i < ev.paths.size(); ++i) {
    json os = json::array();
    for (const auto& rv : results) os.push_back(outcome_json(rv[i]));
    oc.push_back({{"path", ev.paths[i]}, {"target", results[0][i].status == "unreadable" ? "" : results[0][i].target},
                  {"unreadable", ev.unreadable[i]}, {"outcomes", os}});
  }
  write_file_atomic(out / "outcomes.json",
                    json{{"format", "sta-eval-outcomes/1"}, {"dataset", dataset}, {"source", from_results ? "result.json" : "localized"},
                         {"variants", ev.variants}, {"timing", ev.timing}, {"shard", ev.shard}, {"captures", oc}}
                            .dump(1) + "\n");
  write_file_atomic(out / "eval.json", j.dump(2) + "\n");
  write_file_atomic(out / "eval.md", md);
  std::fputs(md.c_str(), stdout);
  std::printf("written: %s/{eval.json,eval.md,error_vs_viewpoint.png,error_vs_sun_elevation.png%s}\n", out.string().c_str(),
              target == "os_container" ? ",success_vs_prior_error.png"
              : tags                   ? ",error_vs_viewing_angle.png,error_vs_tags_visible.png"
                                       : "");
  return unreadable_list.empty() && confident_wrong_default == 0 ? 0 : 1;
}

}  // namespace

}  // namespace sta
