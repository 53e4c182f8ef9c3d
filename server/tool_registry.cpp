#include "server/tool_registry.hpp"

#include "server/tools.hpp"

#include <array>

namespace sta {

std::span<const ToolEntry> tools() {
  // One line per tool: the one place that knows the tools. Every entry point lives in server/.
  static const std::array kTools = {
      ToolEntry{"icd", "check an ICD folder and print its models (sta icd [DIR])", &icd_tool_main},
      ToolEntry{"localize", "localize the target of a capture folder, write result.json (sta-localize DIR [--out FILE] [--overlay PNG])", &localize_tool_main},
      ToolEntry{"eval", "evaluate localization on a dataset against truth, Table 1 layout (sta-eval DATASET_DIR [-j N])", &eval_tool_main},
      ToolEntry{"contrast", "contrast of every bolt socket / OS slot in view in a dataset's tonemapped images (sta-contrast DATASET_DIR [-j N])", &contrast_tool_main},
      ToolEntry{"bench-localize", "Bit Carousel detection-to-result time, one thread and all threads, as ratios to the goal and an OpenCV reference", &bench_localize_tool_main},
      ToolEntry{"hwcheck", "hardware-layer check: camera exposure sweep, arm move over CAN (sta hwcheck [--camera SPEC])", &hwcheck_tool_main},
      ToolEntry{"sim", "simulated captures, datasets and flat fields (sta-sim capture --target T --viewpoint V --out DIR)", &sim_tool_main},
      ToolEntry{"bench-render", "render time of one 2448x2048 frame per target, one thread and all cores", &bench_render_tool_main},
      ToolEntry{"arm-sim", "arm controller simulator on a Unix socket (sta arm-sim --socket PATH)", &arm_sim_tool_main},
      ToolEntry{"sim-gige", "simulated GigE Vision camera on 127.0.0.1 rendering the world from a running arm-sim's pose (sta sim-gige --arm-socket PATH)", &sim_gige_tool_main},
      ToolEntry{"bench-can", "CAN command round-trip latency to the arm simulator", &bench_can_tool_main},
      ToolEntry{"bench", "benchmarks: sta-bench preprocess [--json], sta-bench NAME runs bench-NAME (sta-bench --help)", &bench_tool_main},
      ToolEntry{"bench-camera", "Aravis streaming rate, lost packets and CPU at 2048x2048 Mono16 on the fake GigE camera [--json]", &bench_camera_tool_main},
      ToolEntry{"egsed", "the EGSE server: camera, arm, archive, DDS (sta-egsed --config FILE)", &egsed_tool_main},
      ToolEntry{"console", "EGSE console: send commands, watch, run sequences (sta-console send ping)", &console_tool_main},
      ToolEntry{"console-web", "the operator's browser console: live status, telemetry, events, commands over DDS (sta console-web --listen 127.0.0.1:8080)", &console_web_tool_main},
      ToolEntry{"bench-daemon", "sta-egsed from a console: localization latency split, heartbeat jitter, Image throughput vs ddsperf [--json]", &bench_daemon_tool_main},
      ToolEntry{"archive", "the capture archive: prove every capture whole and indexed (sta archive verify DIR [--json])", &archive_tool_main},
  };
  return kTools;
}

}  // namespace sta
