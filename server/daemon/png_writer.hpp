// A PNG encoder for the archive. The archive's PNG encoding was most of the CPU a
// localization command cost (zlib level 1: about 200 ms a 2448x2048 frame), and it runs beside
// the localization on the same two cores. The Sub-filtered rows of a camera frame are noise in
// their low byte, so LZ77 matching finds almost nothing: a Huffman code over the literals alone
// compresses as well (0.45-0.51 of raw on simulated frames, as zlib level 1) at about a tenth of
// the time. The image is coded in strips of about 1 MB on every core; incompressible strips
// are stored. Standard PNG (one IDAT, Sub filter on every row), read by libpng and every viewer.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sta::daemon {

// CV_16UC1 (16-bit gray), CV_8UC1 (8-bit gray) or CV_8UC3 (BGR, written as RGB). Throws
// std::invalid_argument naming the type otherwise.
std::vector<uint8_t> encode_png(const cv::Mat& image);

// An overlay (a picture for people: a gray image with marks drawn in a few colours), as an
// indexed PNG: a third of the RGB bytes to code and write. The marks' colours are kept exactly
// (up to 16; with more the overlay is written as RGB); the grays become 256 - colours levels,
// each within half a step of 255 / (255 - colours) of its value. CV_8UC3 (BGR) only.
std::vector<uint8_t> encode_overlay_png(const cv::Mat& bgr);

}  // namespace sta::daemon
