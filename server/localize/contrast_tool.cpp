// sta-contrast DATASET_DIR: does the preprocessed (tonemapped) image of every simulated
// capture still show each circular feature that is in view? Per feature, at the true pose:
// the rim's step between the inside and the ring around it, sector by sector, against the
// image's pixel noise (algorithms/preprocess/rim_contrast.hpp). Detector-independent: this
// is the preprocessing's proof for targets whose detector has not landed (OS slots), and a
// cross-check of the detector's misses where it has (Bit Carousel bolts).
#include "server/localize/localize_capture.hpp"
#include "server/tools.hpp"

#include "algorithms/common/parallel.hpp"
#include "algorithms/preprocess/rim_contrast.hpp"
#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>

namespace sta {

namespace {

using nlohmann::json;

// One rim of a feature; a feature may show several (a slot: its boss rim, its hole or the
// cap of the tube in it) and is shown when any of them is.
struct Feature {
  std::string name;  // e.g. "slot 12", "static bolt 3"
  std::string rim_kind;
  preprocess::RimSpec rim;
};

// The target's circular rims at the true pose, in the camera frame.
std::vector<Feature> features_of(const Capture& c, const Icd& icd, const Pose& T) {
  std::vector<Feature> out;
  const Eigen::Vector3d n = T.linear() * Eigen::Vector3d::UnitZ();
  const json& truth = c.manifest.truth;
  if (c.manifest.target == "bit_carousel") {
    const auto& m = icd.bit_carousel;
    auto add = [&](const std::string& kind, const std::vector<Eigen::Vector3d>& centers) {
      for (size_t i = 0; i < centers.size(); ++i)
        out.push_back({kind + " " + std::to_string(i), "socket rim",
                       {T * centers[i], n, m.bolt_socket_radius_m, 0.4 * m.bolt_socket_radius_m, m.bolt_head_radius_m, +1}});
    };
    add("static bolt", m.static_bolt_centers());
    add("hub bolt", m.dynamic_bolt_centers(truth.value("hub_rotation_deg", m.hub_rotation_nominal_deg)));
  } else if (c.manifest.target == "os_container") {
    const auto& m = icd.os_container;
    std::set<int> occupied;
    if (c.manifest.occupied_slots) occupied.insert(c.manifest.occupied_slots->begin(), c.manifest.occupied_slots->end());
    for (int i = 0; i < m.slot_count(); ++i) {
      const std::string name = "slot " + std::to_string(i) + (occupied.count(i) ? " (tube)" : "");
      const Eigen::Vector3d top = T * m.slot_center(i);
      // The boss's outer rim, bright chamfer inside the painted dome: the largest circle of
      // the slot, the one its detector keeps. The dome lies below the boss top, so the outer
      // band is short.
      out.push_back({name, "boss rim", {top, n, m.chamfer_radius_m, m.hole_radius_m, 1.25 * m.chamfer_radius_m, -1}});
      if (occupied.count(i)) {
        // The tube's cap, bright, standing above the dark gap to the hole's rim.
        out.push_back({name, "tube cap rim",
                       {top + m.tube_protrusion_m * n, n, m.tube_cap_radius_m, m.tube_core_radius_m, m.hole_radius_m, -1}});
      } else {
        out.push_back({name, "hole rim", {top, n, m.hole_radius_m, 0.4 * m.hole_radius_m, m.chamfer_radius_m, +1}});
      }
    }
  }
  return out;
}

struct Measured {
  std::string capture, viewpoint, feature, rim_kind;
  double sun_el = NAN;
  preprocess::RimContrast rc;
};

struct RimSummary {
  int features = 0, clear = 0;
  std::vector<double> median_cnr, sectors_clear_frac;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1) + 0.5)];
}

}  // namespace

int contrast_tool_main(int argc, char** argv) {
  CLI::App app{"Contrast of every circular feature in view (bolt sockets, OS slots) in the tonemapped images of a simulated dataset"};
  std::string dataset, out_dir;
  int jobs = 1;
  double min_cnr = 5.0, min_clear = 0.75;
  app.add_option("DATASET_DIR", dataset, "folder of capture folders with truth (e.g. from sta-sim dataset)")->required();
  app.add_option("--out", out_dir, "where contrast.json and contrast.md go (default DATASET_DIR/contrast)");
  app.add_option("-j,--jobs", jobs, "captures measured in parallel")->check(CLI::PositiveNumber);
  app.add_option("--min-cnr", min_cnr, "a sector is clear when its step is this many noise sigmas")->check(CLI::PositiveNumber);
  app.add_option("--min-clear", min_clear, "a feature is shown when this fraction of its sectors is clear")->check(CLI::Range(0.0, 1.0));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  const Icd icd = load_icd(default_icd_dir());
  std::vector<std::filesystem::path> caps;
  try {
    caps = find_capture_dirs(dataset);
  } catch (const CaptureError& e) {
    std::fprintf(stderr, "sta-contrast: %s\n", e.what());
    return 2;
  }
  std::vector<Measured> all;
  std::vector<std::string> problems;
  std::mutex mu;
  parallel_for(static_cast<int>(caps.size()), jobs, [&](int k) {
    const size_t i = static_cast<size_t>(k);
    try {
      const Capture c = read_capture(caps[i]);
      const json& t = c.manifest.truth;
      if (!t.contains("T_cam_target")) throw CaptureError(caps[i].string() + ": no truth.T_cam_target (not a simulated capture)");
      const Pose T = pose_from_json(t["T_cam_target"], "truth.T_cam_target");
      const auto features = features_of(c, icd, T);
      if (features.empty()) throw CaptureError(caps[i].string() + ": target " + c.manifest.target + " has no circular features to measure");
      const PreprocessedCapture pre = preprocess_capture(c);
      cv::Mat tm = pre.image.tonemapped;
      if (tm.depth() == CV_8U) tm.convertTo(tm, CV_32F, 1.0 / 255.0);
      std::vector<Measured> local;
      for (const auto& f : features) {
        const double z = f.rim.center_cam.z();
        const double b = c.camera.defocus_blur_px(z), psf = c.camera.diffraction_psf_sigma_px;
        preprocess::RimContrastOptions o;
        o.min_cnr = min_cnr;
        o.margin_px = 1.5 * std::sqrt(0.25 * b * b + psf * psf) + 1.0;  // the blurred edge stays out of both bands
        const auto rc = preprocess::measure_rim_contrast(tm, pre.invalid, c.camera, f.rim, o);
        if (!rc) continue;  // not wholly in the frame, or too small to have bands
        local.push_back({caps[i].filename().string(), t.value("viewpoint", "unknown"), f.name, f.rim_kind,
                         t.value("sun_elevation_deg", NAN), *rc});
      }
      std::lock_guard lock(mu);
      all.insert(all.end(), local.begin(), local.end());
    } catch (const std::exception& e) {
      std::lock_guard lock(mu);
      problems.push_back(e.what());
    }
  });
  std::sort(all.begin(), all.end(), [](const Measured& a, const Measured& b) {
    return std::tie(a.capture, a.feature, a.rim_kind) < std::tie(b.capture, b.feature, b.rim_kind);
  });

  auto shown = [&](const Measured& m) { return m.rc.sectors_clear >= min_clear * m.rc.sectors_measured; };
  // Per viewpoint and rim kind; then per feature (shown when any of its rims is).
  std::map<std::pair<std::string, std::string>, RimSummary> by_kind;
  std::map<std::string, std::map<std::pair<std::string, std::string>, bool>> feature_shown;  // viewpoint -> (capture, feature)
  for (const auto& m : all) {
    auto& s = by_kind[{m.viewpoint, m.rim_kind}];
    ++s.features;
    s.clear += shown(m);
    s.median_cnr.push_back(m.rc.median_cnr);
    s.sectors_clear_frac.push_back(static_cast<double>(m.rc.sectors_clear) / m.rc.sectors_measured);
    feature_shown[m.viewpoint][{m.capture, m.feature}] |= shown(m);
  }
  std::string md = fmt::format(
      "# Feature contrast in the tonemapped images\n\nDataset `{}`, {} captures, at the true pose. A sector of a rim is clear "
      "when its step (across the rim, the expected sign positive, tonemapped units) is at least {:.1f} pixel-noise sigmas; a rim "
      "is shown when {:.0f} % of its sectors are clear, a feature when one of its rims is.\n\n"
      "| viewpoint | features wholly in view | shown |\n|---|---|---|\n",
      dataset, caps.size(), min_cnr, 100.0 * min_clear);
  json j = {{"dataset", dataset}, {"captures", caps.size()}, {"min_cnr", min_cnr}, {"min_clear", min_clear}};
  for (const auto& [v, fs] : feature_shown) {
    const auto n_shown = std::count_if(fs.begin(), fs.end(), [](const auto& kv) { return kv.second; });
    md += fmt::format("| {} | {} | {} |\n", v, fs.size(), n_shown);
    j["viewpoints"][v] = {{"features", fs.size()}, {"shown", n_shown}};
  }
  md += "\n| viewpoint | rim | rims measured | shown | median CNR: min / 5th pct / median | clear sectors: min / 5th pct |\n"
        "|---|---|---|---|---|---|\n";
  for (const auto& [key, s] : by_kind) {
    md += fmt::format("| {} | {} | {} | {} | {:.1f} / {:.1f} / {:.1f} | {:.0f} % / {:.0f} % |\n", key.first, key.second, s.features,
                      s.clear, percentile(s.median_cnr, 0.0), percentile(s.median_cnr, 0.05), percentile(s.median_cnr, 0.5),
                      100.0 * percentile(s.sectors_clear_frac, 0.0), 100.0 * percentile(s.sectors_clear_frac, 0.05));
    j["rims"][key.first][key.second] = {{"measured", s.features}, {"shown", s.clear}, {"median_cnr_min", percentile(s.median_cnr, 0.0)},
                                        {"median_cnr_p5", percentile(s.median_cnr, 0.05)},
                                        {"median_cnr_median", percentile(s.median_cnr, 0.5)}};
  }
  std::string weak, hidden;
  json per = json::array();
  for (const auto& m : all) {
    per.push_back({{"capture", m.capture}, {"feature", m.feature}, {"rim", m.rim_kind}, {"viewpoint", m.viewpoint},
                   {"radius_px", m.rc.radius_px}, {"noise_sigma", m.rc.noise_sigma}, {"median_step", m.rc.median_step},
                   {"median_cnr", m.rc.median_cnr}, {"min_cnr", m.rc.min_cnr}, {"sectors_measured", m.rc.sectors_measured},
                   {"sectors_clear", m.rc.sectors_clear}, {"saturated_fraction", m.rc.saturated_fraction}, {"shown", shown(m)}});
    const std::string row = fmt::format("| {} | {} | {} | {:.1f} | {} / {} | {:.1f} | {:.1f} | {:.3f} |\n", m.capture, m.feature,
                                        m.rim_kind, m.sun_el, m.rc.sectors_clear, m.rc.sectors_measured, m.rc.median_cnr,
                                        m.rc.min_cnr, m.rc.median_step);
    if (!feature_shown[m.viewpoint][{m.capture, m.feature}]) hidden += row;
    else if (!shown(m)) weak += row;
  }
  const std::string head = "| capture | feature | rim | sun el | clear sectors | median CNR | min CNR | median step |\n"
                           "|---|---|---|---|---|---|---|---|\n";
  if (!hidden.empty()) md += "\nFeatures none of whose rims is shown:\n\n" + head + hidden;
  if (!weak.empty()) md += "\nRims not shown, of features shown by another rim:\n\n" + head + weak;
  j["features"] = per;
  j["problems"] = problems;
  if (!weak.empty())
    md += "\nFeatures not shown:\n\n| capture | feature | sun el | clear sectors | median CNR | min CNR | median step |\n"
          "|---|---|---|---|---|---|---|\n" + weak;
  for (const auto& p : problems) md += "\nNot measured: " + p + "\n";
  const std::filesystem::path out = out_dir.empty() ? std::filesystem::path(dataset) / "contrast" : std::filesystem::path(out_dir);
  std::filesystem::create_directories(out);
  write_file_atomic(out / "contrast.json", j.dump(2) + "\n");
  write_file_atomic(out / "contrast.md", md);
  std::fputs(md.c_str(), stdout);
  std::printf("\nwritten: %s/{contrast.json,contrast.md}\n", out.string().c_str());
  return problems.empty() ? 0 : 1;
}

}  // namespace sta
