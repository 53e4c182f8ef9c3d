// sta-localize CAPTURE_DIR [--out FILE] [--overlay FILE.png]: the offline localizer of
// capture-format.md. Exit 0 ok, 1 failed or alarm, 2 unreadable capture (nothing written) or
// a result or overlay that cannot be written (1 means the localization itself failed).
#include "server/localize/localize_capture.hpp"
#include "server/tools.hpp"

#include "protocol/icd/icd_loader.hpp"

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <iostream>

namespace sta {

int localize_tool_main(int argc, char** argv) {
  CLI::App app{"Localize the target of one capture folder (sta-capture/1) and write result.json (sta-result/1)"};
  std::string dir, out, overlay, icd_dir;
  app.add_option("CAPTURE_DIR", dir, "capture folder")->required();
  app.add_option("--out", out, "result file (default CAPTURE_DIR/result.json)");
  app.add_option("--overlay", overlay, "also write an operator overlay PNG here");
  app.add_option("--icd", icd_dir, "ICD folder with the target models (default: the shipped copy)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  Icd icd;
  try {
    icd = load_icd(icd_dir.empty() ? default_icd_dir() : std::filesystem::path(icd_dir));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sta-localize: %s\n", e.what());
    return 2;
  }
  LocalizationResult result;
  PreprocessedCapture pre;
  LocalizeDetail detail;
  Capture capture;
  try {
    capture = read_capture(dir);
    result = localize_capture(capture, icd, localize_options_from_icd(icd), &detail, &pre);
  } catch (const CaptureError& e) {
    std::fprintf(stderr, "sta-localize: %s\n", e.what());
    return 2;
  }
  const std::string text = result_to_json(result).dump(2) + "\n";
  const std::filesystem::path out_path = out.empty() ? std::filesystem::path(dir) / "result.json" : std::filesystem::path(out);
  try {
    write_file_atomic(out_path, text);
    if (!overlay.empty()) {
      if (const cv::Mat img = localization_overlay(pre, capture, icd, detail); !img.empty()) {
        std::vector<unsigned char> png;
        cv::imencode(".png", img, png);
        write_file_atomic(overlay, std::string(png.begin(), png.end()));
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sta-localize: cannot write the result: %s\n", e.what());
    return 2;
  }
  std::cout << text;
  return result.status == "ok" ? 0 : 1;
}

}  // namespace sta
