// `sta-sim`: simulated captures (sta-capture/1 with ground truth), datasets and flat fields.
#include "algorithms/common/parallel.hpp"
#include "algorithms/geometry/pose.hpp"
#include "protocol/capture/capture_format.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/shard.hpp"
#include "server/tools.hpp"
#include "simulators/render/effects.hpp"
#include "simulators/render/renderer.hpp"
#include "simulators/render/sensor.hpp"
#include "simulators/capture/capture_writer.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numbers>
#include <sstream>
#include <thread>

namespace sta {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::vector<double> parse_numbers(const std::string& text, const std::string& option) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw sim::SimInputError(option + ": '" + item + "' is not a number");
    }
  }
  return out;
}

std::vector<std::string> split(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(item);
  return out;
}

// "fx=0.5,cx=-1.2": render-minus-written intrinsics; absent keys are 0.
render::IntrinsicsDelta parse_calibration_delta(const std::string& text) {
  render::IntrinsicsDelta d;
  for (const std::string& item : split(text)) {
    const auto eq = item.find('=');
    const std::string key = item.substr(0, eq);
    double* slot = key == "fx" ? &d.fx : key == "fy" ? &d.fy : key == "cx" ? &d.cx : key == "cy" ? &d.cy
                 : key == "k1" ? &d.k1 : key == "k2" ? &d.k2 : nullptr;
    if (eq == std::string::npos || !slot)
      throw sim::SimInputError("--calibration-delta: '" + item + "' is not KEY=VALUE with KEY one of fx, fy, cx, cy, k1, k2");
    const auto v = parse_numbers(item.substr(eq + 1), "--calibration-delta " + key);
    if (v.size() != 1) throw sim::SimInputError("--calibration-delta: '" + item + "' needs one number");
    *slot = v[0];
  }
  return d;
}

int default_threads() { return std::max(1, static_cast<int>(std::thread::hardware_concurrency())); }

struct Common {
  std::string icd_dir = default_icd_dir().string();
  std::string config_file;
};

sim::SimContext load_context(const Common& c, int threads) {
  sim::SimContext ctx;
  ctx.icd = load_icd(c.icd_dir);
  ctx.camera_file = fs::path(c.icd_dir) / "camera" / "sta_reference_camera.yaml";
  ctx.config = c.config_file.empty() ? sim::default_sim_config() : sim::load_sim_config(c.config_file);
  ctx.rays = render::make_ray_table(ctx.icd.camera, threads);
  if (ctx.icd.camera.calibration_sigma.any()) ctx.calibration_sigma = ctx.icd.camera.calibration_sigma;
  return ctx;
}

// 30+ sun directions spread evenly over the upper hemisphere: a Fibonacci lattice, uniform in
// solid angle (elevation = asin of a uniform height, azimuth by the golden angle).
std::pair<double, double> fibonacci_sun(int k, int n) {
  const double h = (k + 0.5) / n;
  const double az = std::fmod(k * 137.50776405003785, 360.0) - 180.0;
  return {az, rad2deg(std::asin(h))};
}

void progress(int done, int total, double elapsed_s) {
  const int width = 40;
  const int filled = total > 0 ? done * width / total : width;
  const double eta = done > 0 ? elapsed_s / done * (total - done) : 0.0;
  fmt::print(stderr, "\r[{:<{}}] {}/{} {:.0f} s elapsed, ETA {:.0f} s ", std::string(static_cast<size_t>(filled), '#'),
             width, done, total, elapsed_s, eta);
  std::fflush(stderr);
}

int run_capture(const Common& common, const sim::CaptureRequest& req, const std::string& out) {
  const sim::SimContext ctx = load_context(common, req.threads);
  const auto s = sim::write_capture(ctx, req, out);
  std::string exp;
  for (const auto& v : s.exposures_us)
    for (double e : v) exp += fmt::format("{}{:.1f}", exp.empty() ? "" : ",", e);
  fmt::print("wrote {} ({} view(s), exposures {} us, sun az {:.1f} el {:.1f} deg) in {:.0f} ms\n", s.dir.string(),
             s.exposures_us.size(), exp, s.sun_azimuth_deg, s.sun_elevation_deg, s.render_ms);
  return 0;
}

// shard: only the cases k (in the campaign's order below) with k mod N = I, each rendered
// exactly as in the whole dataset (the same name, seed, sun and occupancy).
int run_dataset(const Common& common, const sim::CaptureRequest& base, const std::vector<std::string>& viewpoints,
                int suns, int seeds, const std::string& out, int jobs, bool seed_per_case, bool occupancy_given,
                const Shard& shard) {
  if (suns < 1 || seeds < 1) throw sim::SimInputError("--suns and --seeds must be >= 1");
  if (fs::exists(out)) throw sim::SimInputError("output folder '" + out + "' already exists; not overwriting it");
  const sim::SimContext ctx = load_context(common, jobs);
  const auto& tv = ctx.icd.viewpoints.targets.at(base.target);
  const bool rga = base.target == "rga";
  std::vector<std::string> vps = rga ? std::vector<std::string>{""} : viewpoints;
  for (const auto& v : vps)
    if (!rga && !tv.named.count(v)) throw sim::SimInputError("target '" + base.target + "' has no viewpoint '" + v + "'");
  struct Case {
    std::string dir, viewpoint;
    int sun = 0;
    uint64_t seed = 0;
    double az = 0, el = 0;
  };
  std::vector<Case> cases;
  for (const auto& v : vps)
    for (int s = 0; s < suns; ++s)
      for (int r = 0; r < seeds; ++r) {
        Case c;
        c.viewpoint = v;
        c.sun = s;
        // --seed-per-case: every case its own scene (slot, occupancy, prior error), seed + index.
        c.seed = base.seed + static_cast<uint64_t>(seed_per_case ? cases.size() : static_cast<size_t>(r));
        std::tie(c.az, c.el) = fibonacci_sun(s, suns);
        c.dir = fmt::format("{}_{}_sun{:02d}_seed{}", base.target, rga ? "multi" : v, s, c.seed);
        cases.push_back(c);
      }
  std::vector<size_t> mine;  // indices into cases
  for (size_t k = 0; k < cases.size(); ++k)
    if (shard.takes(k)) mine.push_back(k);
  if (mine.empty()) throw sim::SimInputError("--shard " + shard.text() + ": the dataset has only " + std::to_string(cases.size()) + " case(s); this shard has none");
  const fs::path tmp = fs::path(out).parent_path() / (".tmp-" + fs::path(out).filename().string());
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  const auto t0 = std::chrono::steady_clock::now();
  std::atomic<int> done{0};
  std::mutex mutex;
  std::vector<std::string> failures;
  const int n = static_cast<int>(mine.size());
  progress(0, n, 0);
  // One case per worker at a time, each rendering single-threaded: the most throughput.
  // OS datasets include the worst case: unless --occupancy is given, every 5th case (index 4, 9,
  // ...) has every slot but the served one full.
  const bool os = base.target == "os_container";
  auto all_full = [&](int i) { return os && !occupancy_given && i % 5 == 4; };
  parallel_for(n, jobs, [&](int m) {
    const int i = static_cast<int>(mine[static_cast<size_t>(m)]);
    sim::CaptureRequest req = base;
    if (all_full(i)) req.occupancy = {sim::Occupancy::Mode::all, {}};
    req.viewpoint = cases[static_cast<size_t>(i)].viewpoint;
    req.seed = cases[static_cast<size_t>(i)].seed;
    req.sun_azimuth_deg = cases[static_cast<size_t>(i)].az;
    req.sun_elevation_deg = cases[static_cast<size_t>(i)].el;
    req.threads = 1;
    try {
      sim::write_capture(ctx, req, tmp / cases[static_cast<size_t>(i)].dir);
    } catch (const std::exception& e) {
      std::lock_guard lock(mutex);
      failures.push_back(cases[static_cast<size_t>(i)].dir + ": " + e.what());
    }
    const int d = ++done;
    std::lock_guard lock(mutex);
    progress(d, n, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  });
  fmt::print(stderr, "\n");
  if (!failures.empty()) {
    for (const auto& f : failures) fmt::print(stderr, "sta-sim: {}\n", f);
    fs::remove_all(tmp);
    throw std::runtime_error(std::to_string(failures.size()) + " case(s) failed; nothing written");
  }
  json index = {{"format", "sta-dataset/1"}, {"target", base.target}, {"cases", json::array()}};
  if (base.effects.any()) {  // absent without effects: the index is as before
    index["effects"] = base.effects.names();
    if (base.effects.calibration && !base.calibration_delta) index["calibration_scale"] = base.calibration_scale;
  }
  if (base.clutter || base.tilt_max_deg > 0)  // absent otherwise: the index is as before
  {
    index["tag_scene"] = {{"clutter", base.clutter}, {"tilt_max_deg", base.tilt_max_deg}};
    if (base.tilt_min_deg > 0) index["tag_scene"]["tilt_min_deg"] = base.tilt_min_deg;
  }
  if (!shard.whole())  // absent for a whole dataset: its index is as before
    index["shard"] = {{"index", shard.index}, {"count", shard.count}, {"cases", cases.size()}};
  for (const size_t i : mine) {
    const Case& c = cases[i];
    index["cases"].push_back({{"dir", c.dir}, {"viewpoint", rga ? "multi_view" : c.viewpoint}, {"sun_index", c.sun},
                              {"sun_azimuth_deg", c.az}, {"sun_elevation_deg", c.el}, {"seed", c.seed}});
    if (os)  // absent for the other targets: their index is as before
      index["cases"].back()["occupancy"] =
          all_full(static_cast<int>(i)) ? std::string("all") : sim::occupancy_name(base.occupancy);
  }
  write_file_atomic(tmp / "index.json", index.dump(2) + "\n");
  fs::rename(tmp, out);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  fmt::print("dataset {}: {} captures ({} viewpoint(s) x {} suns x {} seeds{}) in {:.1f} s, {:.2f} s per capture "
             "({} workers)\n",
             out, n, vps.size(), suns, seeds, shard.whole() ? "" : fmt::format(", shard {} of {} cases", shard.text(), cases.size()),
             secs, secs / n, jobs);
  return 0;
}

int run_flat(const Common& common, const std::string& out, bool noise, uint64_t seed) {
  const Icd icd = load_icd(common.icd_dir);
  const sim::SimConfig cfg = common.config_file.empty() ? sim::default_sim_config() : sim::load_sim_config(common.config_file);
  const double t_us = 0.5 * render::saturation_electrons(icd.camera) / icd.camera.sun_albedo1_e_per_s * 1e6;
  render::ExposeOptions eo;
  eo.noise = noise;
  eo.camera_seed = cfg.camera_seed;
  eo.threads = default_threads();
  const cv::Mat flat = render::expose(render::render_flat_irradiance(icd.camera, 1.0).e_per_s, {0, 0}, icd.camera, t_us,
                                      render::mix_seed(seed, 0xF1A7), eo);
  const fs::path tmp = fs::path(out).string() + ".tmp.png";
  if (!cv::imwrite(tmp.string(), flat)) throw std::runtime_error("cannot write " + tmp.string());
  fs::rename(tmp, out);
  fmt::print("wrote {} ({}x{}, exposure {:.1f} us, centre at half of saturation)\n", out, flat.cols, flat.rows, t_us);
  return 0;
}

}  // namespace

int sim_tool_main(int argc, char** argv) {
  CLI::App app{"Simulated captures of the ICD targets (sta-capture/1 with ground truth)"};
  app.require_subcommand(1);
  Common common;
  app.add_option("--icd", common.icd_dir, "ICD folder")->capture_default_str();
  app.add_option("--config", common.config_file, "simulation config (config/sim/sim.yaml); default: built-in");

  sim::CaptureRequest req;
  std::string out, sun, exposures, pose, viewpoints = "far,intermediate,close", effects, calibration_delta;
  std::vector<CLI::Option*> scale_options;
  int slot = -1, suns = 30, seeds = 1, jobs = default_threads();
  bool no_noise = false, no_blur = false, no_flat = false, flat_noise = false, seed_per_case = false;
  std::string occupancy = "random";
  double prior_bound_t = 0, prior_bound_r = 0;
  double roll_deg = 0;
  std::vector<CLI::Option*> slot_options, occupancy_options, bound_t_options, bound_r_options, roll_options;
  req.threads = default_threads();
  auto add_scene_options = [&](CLI::App* c) {
    c->add_option("--target", req.target, "bit_carousel, os_container, rga, os_lid or workbench")->required();
    c->add_option("--seed", req.seed, "seed of every random draw (same seed, same bytes)");
    c->add_option("--exposures", exposures, "exposure bracket in us, e.g. 100,400,1600 (default: automatic)");
    slot_options.push_back(c->add_option("--slot", slot, "os_container: the served slot (default: drawn from the seed)"));
    occupancy_options.push_back(c->add_option(
        "--occupancy", occupancy,
        "os_container: random (each slot full with probability 1/2), all (every slot but the served one), none, or a "
        "list of full slots, e.g. 3,7,12 (default: random; in a dataset every 5th case all)"));
    bound_t_options.push_back(c->add_option("--prior-bound-translation-m", prior_bound_t,
                                            "os_container: bound of the prior translation error (default: ICD far "
                                            "0.15 m, sim config os_prior_error for intermediate/close)"));
    bound_r_options.push_back(c->add_option("--prior-bound-rotation-deg", prior_bound_r,
                                            "os_container: bound of the prior rotation error (default: ICD far 15 deg, "
                                            "sim config for intermediate/close)"));
    roll_options.push_back(c->add_option("--roll-deg", roll_deg,
                                         "os_container: the viewpoint's roll about the tool axis (default: the ICD "
                                         "roll_deg + the arm roll chosen for the served slot)"));
    c->add_flag("--prior-error-exact", req.prior_error_exact,
                "os_container: prior error magnitudes at the bound (directions still random), for sweeps");
    c->add_flag("--clutter", req.clutter,
                "os_lid / workbench: occluders over tags, shadows across them and stray tags (other layout, unknown id), "
                "drawn from the seed and recorded in the truth");
    c->add_option("--tilt-max-deg", req.tilt_max_deg,
                  "os_lid / workbench: tilt the camera off the ICD viewpoint by up to this (deg, orbiting the board "
                  "origin; random azimuth, roll +-30 deg); default 0: the ICD viewpoint");
    c->add_option("--tilt-min-deg", req.tilt_min_deg,
                  "os_lid / workbench: with --tilt-max-deg, the tilt is drawn in [this, --tilt-max-deg] (a steep set); "
                  "default 0");
    c->add_flag("--no-noise", no_noise, "noise-free frames (dark-current mean, PRNU and quantisation stay)");
    c->add_flag("--no-blur", no_blur, "no defocus or diffraction blur");
    c->add_flag("--no-flat", no_flat, "do not write flat.png");
    c->add_flag("--write-irradiance", req.write_irradiance, "also write the noise-free irradiance (32-bit TIFF)");
    c->add_option("--supersample", req.supersample, "n x n samples in edge pixels")->capture_default_str();
    c->add_option("--effects", effects,
                  "bench departures from the ICD: comma-separated from calibration, hand_eye, dust, smudge, scratches, "
                  "specular, indirect; or all (default: none)");
    scale_options.push_back(
        c->add_option("--calibration-scale", req.calibration_scale,
                      "multiplies the ICD calibration sigmas of the drawn residual (implies calibration)")
            ->capture_default_str());
    c->add_option("--calibration-delta", calibration_delta,
                  "explicit render-minus-written intrinsics, e.g. fx=1.5,cx=-1,k1=0.0005 (implies calibration)");
    c->add_option("--out", out, "output folder")->required();
  };
  auto* cap = app.add_subcommand("capture", "one capture at a viewpoint or pose");
  add_scene_options(cap);
  cap->add_option("--viewpoint", req.viewpoint, "far, intermediate or close (per arm/viewpoints.yaml)");
  cap->add_option("--pose", pose, "explicit T_cam_target: 16 comma-separated numbers, row-major");
  cap->add_option("--sun", sun, "sun azimuth,elevation in degrees (default: drawn from the seed)");
  cap->add_option("--threads", req.threads, "render threads")->capture_default_str();
  auto* ds = app.add_subcommand("dataset", "viewpoints x sun directions x seeds, in parallel");
  add_scene_options(ds);
  ds->add_option("--viewpoints", viewpoints, "comma-separated viewpoints")->capture_default_str();
  ds->add_option("--suns", suns, "sun directions (Fibonacci lattice over the upper hemisphere)")->capture_default_str();
  ds->add_option("--seeds", seeds, "seeds per viewpoint and sun (seed, seed+1, ...)")->capture_default_str();
  ds->add_option("-j,--jobs", jobs, "parallel captures")->capture_default_str();
  std::string shard_text;
  ds->add_option("--shard", shard_text,
                 "I/N: only the cases k with k mod N = I (0 <= I < N), rendered as in the whole dataset; a campaign "
                 "split over N machines (a Slurm array: I = SLURM_ARRAY_TASK_ID); sta eval --merge joins the results");
  ds->add_flag("--seed-per-case", seed_per_case,
               "every case its own seed (seed + case index) instead of seed .. seed + seeds - 1 for each viewpoint and sun");
  auto* fl = app.add_subcommand("flat", "a flat-field frame (uniform Lambertian target)");
  std::string flat_out;
  fl->add_option("--out", flat_out, "output PNG")->required();
  fl->add_flag("--noise", flat_noise, "one noisy frame instead of the many-frame mean");
  CLI11_PARSE(app, argc, argv);

  try {
    req.noise = !no_noise;
    req.blur = !no_blur;
    req.flat = !no_flat;
    auto given = [](const std::vector<CLI::Option*>& opts) {
      return std::any_of(opts.begin(), opts.end(), [](CLI::Option* o) { return o->count() > 0; });
    };
    const Icd icd_for_checks = load_icd(common.icd_dir);
    const int slot_count = icd_for_checks.os_container.slot_count();
    if (given(slot_options)) {
      if (slot < 0 || slot >= slot_count)
        throw sim::SimInputError("--slot " + std::to_string(slot) + " is out of range 0-" + std::to_string(slot_count - 1));
      req.slot = slot;
    }
    const bool occupancy_given = given(occupancy_options);
    if (occupancy_given) req.occupancy = sim::parse_occupancy(occupancy, slot_count);
    if (given(bound_t_options)) {
      if (!(prior_bound_t >= 0)) throw sim::SimInputError("--prior-bound-translation-m must be >= 0");
      req.prior_bound_translation_m = prior_bound_t;
    }
    if (given(roll_options)) req.roll_deg = roll_deg;
    if (given(bound_r_options)) {
      if (!(prior_bound_r >= 0)) throw sim::SimInputError("--prior-bound-rotation-deg must be >= 0");
      req.prior_bound_rotation_deg = prior_bound_r;
    }
    try {
      req.effects = render::parse_effects(effects);
    } catch (const std::invalid_argument& e) {
      throw sim::SimInputError(std::string("--effects: ") + e.what());
    }
    const bool scale_given = std::any_of(scale_options.begin(), scale_options.end(), [](CLI::Option* o) { return o->count() > 0; });
    if (scale_given) {
      if (!calibration_delta.empty()) throw sim::SimInputError("give --calibration-scale or --calibration-delta, not both");
      req.effects.calibration = true;
    }
    if (!calibration_delta.empty()) {
      req.calibration_delta = parse_calibration_delta(calibration_delta);
      req.effects.calibration = true;
    }
    if (!exposures.empty()) req.exposures_us = parse_numbers(exposures, "--exposures");
    if (!sun.empty()) {
      const auto v = parse_numbers(sun, "--sun");
      if (v.size() != 2) throw sim::SimInputError("--sun: expected AZIMUTH,ELEVATION in degrees");
      req.sun_azimuth_deg = v[0];
      req.sun_elevation_deg = v[1];
    }
    if (!pose.empty()) {
      const auto v = parse_numbers(pose, "--pose");
      if (v.size() != 16) throw sim::SimInputError("--pose: expected 16 numbers (row-major 4x4 T_cam_target)");
      json rows = json::array();
      for (int r = 0; r < 4; ++r)
        rows.push_back({v[static_cast<size_t>(4 * r)], v[static_cast<size_t>(4 * r + 1)], v[static_cast<size_t>(4 * r + 2)],
                        v[static_cast<size_t>(4 * r + 3)]});
      try {
        req.T_cam_target = pose_from_json(rows, "--pose");
      } catch (const CaptureError& e) {
        throw sim::SimInputError(e.what());
      }
      if (!req.viewpoint.empty()) throw sim::SimInputError("give --viewpoint or --pose, not both");
    }
    if (*cap) return run_capture(common, req, out);
    if (*ds) {
      Shard shard;
      try {
        if (!shard_text.empty()) shard = parse_shard(shard_text);
      } catch (const std::invalid_argument& e) {
        throw sim::SimInputError(e.what());
      }
      return run_dataset(common, req, split(viewpoints), suns, seeds, out, std::max(1, jobs), seed_per_case, occupancy_given,
                         shard);
    }
    return run_flat(common, flat_out, flat_noise, req.seed);
  } catch (const sim::SimInputError& e) {
    fmt::print(stderr, "sta-sim: {}\n", e.what());
    return 2;
  } catch (const ConfigError& e) {
    fmt::print(stderr, "sta-sim: {}\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-sim: {}\n", e.what());
    return 1;
  }
}

}  // namespace sta
