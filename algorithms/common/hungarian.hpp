// Kuhn-Munkres (Hungarian) assignment, O(n^2 m) for an n x m cost matrix.
// Pure; used to pair image detections with instantiated model points.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace sta {

// One matched pair: row (e.g. model point) and column (e.g. detection) with its cost.
struct AssignmentPair {
  int row = -1;
  int col = -1;
  double cost = 0.0;
};

// Minimum-cost assignment of rows to columns (rectangular allowed). Pairs whose cost is at
// or above `gate` stay unmatched: the solver sees min(cost, gate), so a far pair never
// displaces a near one, and gated pairs are dropped from the answer.
// Costs must be finite (use a large value rather than infinity).
std::vector<AssignmentPair> solve_assignment(const Eigen::MatrixXd& cost, double gate);

// Total cost of the optimal assignment of min(cost, gate) (for tests and diagnostics).
double assignment_cost(const Eigen::MatrixXd& cost, const std::vector<AssignmentPair>& pairs);

}  // namespace sta
