#include "algorithms/common/pose_outliers.hpp"

#include <algorithm>
#include <numeric>

namespace sta {

OutlierTestResult reject_outliers(const CameraModel& cam, std::vector<CircleFeature> features, CirclePnpSolution solution,
                                  int min_keep, const CirclePnpOptions& opt) {
  OutlierTestResult r;
  r.kept.resize(features.size());
  std::iota(r.kept.begin(), r.kept.end(), std::size_t{0});
  while (static_cast<int>(features.size()) > min_keep && solution.dof > 2) {
    size_t worst = 0;
    double wr = -1;
    for (size_t i = 0; i < features.size(); ++i) {
      const double r2 = whitened_norm2(features[i], solution.residuals_px[i]);
      if (r2 > wr) {
        wr = r2;
        worst = i;
      }
    }
    const double s2_others = (solution.chi2 - wr) / std::max(1, solution.dof - 2);
    if (wr < kChi2_2dof_999 * std::max(1.0, s2_others)) break;
    std::vector<CircleFeature> f2 = features;
    f2.erase(f2.begin() + static_cast<std::ptrdiff_t>(worst));
    auto s2 = circle_pnp_refine(cam, f2, solution.T_cam_target, opt);
    if (!s2) break;
    features = std::move(f2);
    solution = std::move(*s2);
    r.kept.erase(r.kept.begin() + static_cast<std::ptrdiff_t>(worst));
  }
  r.solution = std::move(solution);
  r.features = std::move(features);
  return r;
}

std::vector<int> keep_matched(const std::vector<int>& assoc, const std::vector<std::size_t>& kept) {
  std::vector<int> out(assoc.size(), -1);
  std::size_t k = 0, u = 0;
  for (std::size_t i = 0; i < assoc.size(); ++i) {
    if (assoc[i] < 0) continue;
    if (u < kept.size() && kept[u] == k) {
      out[i] = assoc[i];
      ++u;
    }
    ++k;
  }
  return out;
}

}  // namespace sta
