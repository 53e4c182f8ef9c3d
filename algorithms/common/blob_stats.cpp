#include "algorithms/common/blob_stats.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>

namespace sta {

namespace {

struct Run {
  int y, x0, x1;  // pixels [x0, x1) of row y
};

int find_root(std::vector<int>& parent, int i) {
  while (parent[static_cast<size_t>(i)] != i) {
    parent[static_cast<size_t>(i)] = parent[static_cast<size_t>(parent[static_cast<size_t>(i)])];  // path halving
    i = parent[static_cast<size_t>(i)];
  }
  return i;
}

// Roots are the smallest run index of their set: the run of the component's first pixel.
void unite(std::vector<int>& parent, int a, int b) {
  a = find_root(parent, a);
  b = find_root(parent, b);
  if (a < b) parent[static_cast<size_t>(b)] = a;
  else if (b < a) parent[static_cast<size_t>(a)] = b;
}

// Appends the runs of one row. Mostly-empty masks: eight zero bytes are skipped at a time.
void row_runs(const uint8_t* p, int w, int y, std::vector<Run>& runs) {
  int x = 0;
  while (x < w) {
    while (x + 8 <= w) {
      uint64_t v;
      std::memcpy(&v, p + x, 8);
      if (v != 0) break;
      x += 8;
    }
    while (x < w && p[x] == 0) ++x;
    if (x >= w) break;
    const int x0 = x;
    while (x + 8 <= w) {
      uint64_t v;
      std::memcpy(&v, p + x, 8);
      // All eight bytes nonzero: (v - 0x01..) & ~v & 0x80.. is zero when no byte is zero.
      if (((v - 0x0101010101010101ULL) & ~v & 0x8080808080808080ULL) != 0) break;
      x += 8;
    }
    while (x < w && p[x] != 0) ++x;
    runs.push_back({y, x0, x});
  }
}

}  // namespace

std::vector<BlobStats> connected_blobs(const cv::Mat& mask) {
  CV_Assert(mask.type() == CV_8UC1);
  std::vector<Run> runs;
  std::vector<int> row_start(static_cast<size_t>(mask.rows) + 1, 0);
  for (int y = 0; y < mask.rows; ++y) {
    row_start[static_cast<size_t>(y)] = static_cast<int>(runs.size());
    row_runs(mask.ptr<uint8_t>(y), mask.cols, y, runs);
  }
  row_start[static_cast<size_t>(mask.rows)] = static_cast<int>(runs.size());

  std::vector<int> parent(runs.size());
  for (size_t i = 0; i < parent.size(); ++i) parent[i] = static_cast<int>(i);
  // 8-connected: runs [a0, a1) and [b0, b1) of adjacent rows touch when a0 <= b1 and b0 <= a1.
  for (int y = 1; y < mask.rows; ++y) {
    int j = row_start[static_cast<size_t>(y - 1)];
    const int j_end = row_start[static_cast<size_t>(y)];
    for (int i = row_start[static_cast<size_t>(y)]; i < row_start[static_cast<size_t>(y) + 1]; ++i) {
      const Run& b = runs[static_cast<size_t>(i)];
      while (j < j_end && runs[static_cast<size_t>(j)].x1 < b.x0) ++j;  // ends left of b's reach
      for (int k = j; k < j_end && runs[static_cast<size_t>(k)].x0 <= b.x1; ++k) unite(parent, i, k);
    }
  }

  // Sums per root in run order, so components come out in the order of their first pixel.
  std::vector<int> slot(runs.size(), -1);
  struct Acc {
    int64_t area = 0, sx = 0, sy = 0;
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  };
  std::vector<Acc> acc;
  for (size_t i = 0; i < runs.size(); ++i) {
    const int root = find_root(parent, static_cast<int>(i));
    int& s = slot[static_cast<size_t>(root)];
    const Run& r = runs[i];
    if (s < 0) {
      s = static_cast<int>(acc.size());
      acc.push_back({0, 0, 0, r.x0, r.y, r.x1 - 1, r.y});
    }
    Acc& a = acc[static_cast<size_t>(s)];
    const int64_t len = r.x1 - r.x0;
    a.area += len;
    a.sx += (static_cast<int64_t>(r.x0) + r.x1 - 1) * len / 2;  // sum of x0 .. x1 - 1
    a.sy += static_cast<int64_t>(r.y) * len;
    a.x0 = std::min(a.x0, r.x0);
    a.x1 = std::max(a.x1, r.x1 - 1);
    a.y1 = std::max(a.y1, r.y);
  }
  std::vector<BlobStats> out(acc.size());
  for (size_t i = 0; i < acc.size(); ++i) {
    const Acc& a = acc[i];
    BlobStats& b = out[i];
    b.area = static_cast<int>(a.area);
    b.x = a.x0;
    b.y = a.y0;
    b.width = a.x1 - a.x0 + 1;
    b.height = a.y1 - a.y0 + 1;
    b.cx = static_cast<double>(a.sx) / static_cast<double>(a.area);
    b.cy = static_cast<double>(a.sy) / static_cast<double>(a.area);
  }
  return out;
}

}  // namespace sta
