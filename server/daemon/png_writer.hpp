// A PNG encoder for the archive, about twice as fast as cv::imencode on the frames and three
// times on the overlay (libdeflate instead of zlib, same compression level and about the same
// size): the archive's PNG encoding is most of the CPU a localization command costs.
// Standard PNG (one IDAT, Sub filter on every row), read by cv::imread and every viewer.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sta::daemon {

// CV_16UC1 (16-bit gray), CV_8UC1 (8-bit gray) or CV_8UC3 (BGR, written as RGB). Throws
// std::invalid_argument naming the type otherwise.
std::vector<uint8_t> encode_png(const cv::Mat& image);

}  // namespace sta::daemon
