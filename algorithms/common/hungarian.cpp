#include "algorithms/common/hungarian.hpp"

#include <algorithm>
#include <limits>
#include <stdexcept>

namespace sta {

namespace {

// Shortest augmenting path with row/column potentials (Kuhn-Munkres in the Jonker-Volgenant
// form) for n <= m. Returns, for every row, its column.
std::vector<int> hungarian_rows_le_cols(const Eigen::MatrixXd& a) {
  const int n = static_cast<int>(a.rows());
  const int m = static_cast<int>(a.cols());
  const double inf = std::numeric_limits<double>::infinity();
  // 1-based internals: column 0 is the virtual start of each augmenting path.
  std::vector<double> u(static_cast<size_t>(n + 1), 0.0), v(static_cast<size_t>(m + 1), 0.0);
  std::vector<int> p(static_cast<size_t>(m + 1), 0), way(static_cast<size_t>(m + 1), 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(static_cast<size_t>(m + 1), inf);
    std::vector<char> used(static_cast<size_t>(m + 1), 0);
    do {
      used[static_cast<size_t>(j0)] = 1;
      const int i0 = p[static_cast<size_t>(j0)];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= m; ++j) {
        if (used[static_cast<size_t>(j)]) continue;
        const double cur = a(i0 - 1, j - 1) - u[static_cast<size_t>(i0)] - v[static_cast<size_t>(j)];
        if (cur < minv[static_cast<size_t>(j)]) {
          minv[static_cast<size_t>(j)] = cur;
          way[static_cast<size_t>(j)] = j0;
        }
        if (minv[static_cast<size_t>(j)] < delta) {
          delta = minv[static_cast<size_t>(j)];
          j1 = j;
        }
      }
      for (int j = 0; j <= m; ++j) {
        if (used[static_cast<size_t>(j)]) {
          u[static_cast<size_t>(p[static_cast<size_t>(j)])] += delta;
          v[static_cast<size_t>(j)] -= delta;
        } else {
          minv[static_cast<size_t>(j)] -= delta;
        }
      }
      j0 = j1;
    } while (p[static_cast<size_t>(j0)] != 0);
    do {
      const int j1 = way[static_cast<size_t>(j0)];
      p[static_cast<size_t>(j0)] = p[static_cast<size_t>(j1)];
      j0 = j1;
    } while (j0 != 0);
  }
  std::vector<int> row_to_col(static_cast<size_t>(n), -1);
  for (int j = 1; j <= m; ++j)
    if (p[static_cast<size_t>(j)] != 0) row_to_col[static_cast<size_t>(p[static_cast<size_t>(j)] - 1)] = j - 1;
  return row_to_col;
}

}  // namespace

std::vector<AssignmentPair> solve_assignment(const Eigen::MatrixXd& cost, double gate) {
  if (cost.size() == 0) return {};
  if (!cost.allFinite()) throw std::invalid_argument("solve_assignment: costs must be finite");
  const Eigen::MatrixXd clipped = cost.cwiseMin(gate);
  const bool transpose = cost.rows() > cost.cols();
  const std::vector<int> match = hungarian_rows_le_cols(transpose ? Eigen::MatrixXd(clipped.transpose()) : clipped);
  std::vector<AssignmentPair> out;
  for (size_t k = 0; k < match.size(); ++k) {
    if (match[k] < 0) continue;
    const int r = transpose ? match[k] : static_cast<int>(k);
    const int c = transpose ? static_cast<int>(k) : match[k];
    if (cost(r, c) < gate) out.push_back({r, c, cost(r, c)});
  }
  std::sort(out.begin(), out.end(), [](const AssignmentPair& x, const AssignmentPair& y) { return x.row < y.row; });
  return out;
}

double assignment_cost(const Eigen::MatrixXd& cost, const std::vector<AssignmentPair>& pairs) {
  double s = 0.0;
  for (const auto& p : pairs) s += cost(p.row, p.col);
  return s;
}

}  // namespace sta
