// 8-connected components of a binary mask with the statistics a blob detector needs (area,
// bounding box, centroid), without a label image. cv::connectedComponentsWithStats writes a
// 32-bit label per pixel (the frame's size in fresh pages on every call) and then reads it
// back for the statistics; the detectors use only the statistics. Here the mask is read once
// as runs of set pixels, runs of adjacent rows are merged by union-find, and the statistics
// are summed per run. Same components, areas, boxes and centroids as OpenCV (integer sums;
// the centroid is the same double division), in the order of each component's first pixel
// in raster order.
#pragma once

#include <opencv2/core.hpp>

#include <vector>

namespace sta {

struct BlobStats {
  int area = 0;
  int x = 0, y = 0, width = 0, height = 0;  // bounding box, as CC_STAT_LEFT/TOP/WIDTH/HEIGHT
  double cx = 0, cy = 0;                    // centroid of the pixel indices
};

// Components of the nonzero pixels of a CV_8UC1 mask (any step, e.g. a ROI), 8-connected.
std::vector<BlobStats> connected_blobs(const cv::Mat& mask);

}  // namespace sta
