#include "algorithms/common/hungarian.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>

namespace sta {
namespace {

// Exhaustive minimum over all injective maps rows -> cols (rows <= cols), costs clipped at gate.
double brute_force(const Eigen::MatrixXd& c, double gate) {
  std::vector<int> cols(static_cast<size_t>(c.cols()));
  std::iota(cols.begin(), cols.end(), 0);
  double best = 1e300;
  do {
    double s = 0;
    for (Eigen::Index r = 0; r < c.rows(); ++r) s += std::min(c(r, cols[static_cast<size_t>(r)]), gate);
    best = std::min(best, s);
  } while (std::next_permutation(cols.begin(), cols.end()));
  return best;
}

TEST(Hungarian, KnownSquareCase) {
  Eigen::MatrixXd c(3, 3);
  c << 4, 1, 3,  //
      2, 0, 5,   //
      3, 2, 2;
  const auto p = solve_assignment(c, 1e9);
  ASSERT_EQ(p.size(), 3u);
  EXPECT_DOUBLE_EQ(assignment_cost(c, p), 5.0);  // (0,1) + (1,0) + (2,2)
  EXPECT_EQ(p[0].col, 1);
  EXPECT_EQ(p[1].col, 0);
  EXPECT_EQ(p[2].col, 2);
}

TEST(Hungarian, RectangularBothWays) {
  Eigen::MatrixXd c(2, 4);
  c << 9, 1, 8, 7,  //
      1, 2, 9, 9;
  auto p = solve_assignment(c, 1e9);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_DOUBLE_EQ(assignment_cost(c, p), 2.0);
  const Eigen::MatrixXd ct = c.transpose();
  p = solve_assignment(ct, 1e9);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_DOUBLE_EQ(assignment_cost(ct, p), 2.0);
  EXPECT_EQ(p[0].row, 0);  // sorted by row: detection 0 -> model 1
  EXPECT_EQ(p[0].col, 1);
}

TEST(Hungarian, GateLeavesFarPairsUnmatched) {
  // Row 1 is far from every column: it stays unmatched, and it does not steal column 0.
  Eigen::MatrixXd c(3, 2);
  c << 0.5, 9,  //
      50, 60,   //
      9, 0.2;
  const auto p = solve_assignment(c, 5.0);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0].row, 0);
  EXPECT_EQ(p[0].col, 0);
  EXPECT_EQ(p[1].row, 2);
  EXPECT_EQ(p[1].col, 1);
}

TEST(Hungarian, MatchesBruteForceOnRandomMatrices) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 10);
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 1 + trial % 5, m = n + trial % 3;
    Eigen::MatrixXd c(n, m);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < m; ++j) c(i, j) = u(rng);
    const double gate = trial % 2 ? 4.0 : 1e9;
    const auto p = solve_assignment(c, gate);
    double got = 0;
    for (const auto& q : p) got += q.cost;
    got += gate * static_cast<double>(n - static_cast<int>(p.size()));  // unmatched rows pay the gate
    EXPECT_NEAR(got, brute_force(c, gate), 1e-9) << "trial " << trial;
    for (const auto& q : p) EXPECT_LT(q.cost, gate);
  }
}

TEST(Hungarian, RejectsNonFiniteCosts) {
  Eigen::MatrixXd c(1, 1);
  c << std::numeric_limits<double>::infinity();
  EXPECT_THROW(solve_assignment(c, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace sta
