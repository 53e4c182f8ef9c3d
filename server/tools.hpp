// Entry points of the tools dispatched by main.cpp (see tool_registry.cpp). Each is defined in
// server/ (server/sim, server/bench, ...), a thin command line over a lower layer's library.
#pragma once

namespace sta {

int icd_tool_main(int argc, char** argv);
int localize_tool_main(int argc, char** argv);
int eval_tool_main(int argc, char** argv);
int contrast_tool_main(int argc, char** argv);
int bench_localize_tool_main(int argc, char** argv);
int hwcheck_tool_main(int argc, char** argv);
int sim_tool_main(int argc, char** argv);
int bench_render_tool_main(int argc, char** argv);
int arm_sim_tool_main(int argc, char** argv);
int bench_can_tool_main(int argc, char** argv);
int bench_tool_main(int argc, char** argv);
int bench_camera_tool_main(int argc, char** argv);
int egsed_tool_main(int argc, char** argv);
int console_tool_main(int argc, char** argv);
int console_web_tool_main(int argc, char** argv);
int bench_daemon_tool_main(int argc, char** argv);
int sim_gige_tool_main(int argc, char** argv);
int archive_tool_main(int argc, char** argv);
}  // namespace sta
