// `sta icd [DIR]`: loads an ICD folder, reports the first problem or a summary.
#include "algorithms/geometry/viewpoint.hpp"
#include "protocol/icd/icd_loader.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

namespace sta {

int icd_tool_main(int argc, char** argv) {
  CLI::App app{"Check an ICD folder and print a summary of its models"};
  std::string dir = default_icd_dir().string();
  app.add_option("dir", dir, "ICD folder")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    const Icd icd = load_icd(dir);
    fmt::print("camera {}: {}x{} fx={} k1={}\n", icd.camera.name, icd.camera.width, icd.camera.height, icd.camera.fx,
               icd.camera.k1);
    fmt::print("bit_carousel: {} static bolts, {} hub bolts, {} glove marks\n", icd.bit_carousel.static_bolts.angles_deg.size(),
               icd.bit_carousel.dynamic_bolts.angles_deg.size(), icd.bit_carousel.glove_mark_offsets_m.size());
    fmt::print("os_container: {} slots\n", icd.os_container.slot_count());
    fmt::print("os_lid: {} tags, workbench: {} tags\n", icd.os_lid.tags.size(), icd.workbench.tags.size());
    for (const auto& [target, tv] : icd.viewpoints.targets)
      for (const auto& [name, vp] : tv.named) {
        const auto T = viewpoint_T_cam_target(icd, target, name, target == "os_container" ? std::optional<int>(0) : std::nullopt);
        fmt::print("viewpoint {}/{}: camera-target distance {:.3f} m\n", target, name, T.translation().norm());
      }
    return 0;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta icd: {}\n", e.what());
    return 2;
  }
}

}  // namespace sta
