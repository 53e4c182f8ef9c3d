// sta::parallel_for: every index once at any thread count, an exception in a worker reaches
// the caller (the first one, after every worker has stopped), the loop is usable afterwards,
// and nested and empty loops behave.
#include "algorithms/common/parallel.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace sta {
namespace {

struct ItemError : std::runtime_error {
  explicit ItemError(int i) : std::runtime_error("item " + std::to_string(i)), index(i) {}
  int index;
};

// Runs parallel_for and returns how often each index was called.
std::vector<int> counts_of(int n, int threads) {
  auto counts = std::make_unique<std::atomic<int>[]>(static_cast<size_t>(std::max(n, 0)));
  parallel_for(n, threads, [&](int i) { counts[static_cast<size_t>(i)].fetch_add(1); });
  std::vector<int> out;
  for (int i = 0; i < n; ++i) out.push_back(counts[static_cast<size_t>(i)].load());
  return out;
}

TEST(ParallelFor, EveryIndexRunsExactlyOnceAtAnyThreadCount) {
  for (int threads : {-3, 0, 1, 2, 3, 8, 64})
    for (int n : {1, 2, 7, 1000}) {
      const auto c = counts_of(n, threads);
      for (int i = 0; i < n; ++i) ASSERT_EQ(c[static_cast<size_t>(i)], 1) << "n " << n << " threads " << threads << " index " << i;
    }
}

TEST(ParallelFor, ZeroAndNegativeSizesCallNothing) {
  for (int threads : {1, 4}) {
    int calls = 0;
    parallel_for(0, threads, [&](int) { ++calls; });
    parallel_for(-5, threads, [&](int) { ++calls; });
    EXPECT_EQ(calls, 0);
  }
}

TEST(ParallelFor, AnExceptionInAWorkerReachesTheCallerAfterEveryWorkerStopped) {
  for (int threads : {2, 4, 8}) {
    std::atomic<int> active{0};
    std::atomic<bool> returned{false}, called_after_return{false};
    try {
      parallel_for(2000, threads, [&](int i) {
        if (returned.load()) called_after_return = true;
        active.fetch_add(1);
        struct Leave {
          std::atomic<int>& a;
          ~Leave() { a.fetch_sub(1); }
        } leave{active};
        if (i == 777) throw ItemError(i);
      });
      ADD_FAILURE() << "the exception of item 777 was lost (threads " << threads << ")";
    } catch (const ItemError& e) {
      EXPECT_EQ(e.index, 777);
      EXPECT_STREQ(e.what(), "item 777");
    }
    returned = true;
    EXPECT_EQ(active.load(), 0) << "an item was still running when parallel_for returned";
    EXPECT_FALSE(called_after_return.load());
  }
}

TEST(ParallelFor, WhenManyItemsThrowExactlyOneOfThemReachesTheCaller) {
  for (int round = 0; round < 50; ++round) {
    auto ran = std::make_unique<std::atomic<bool>[]>(64);
    int caught = 0;
    try {
      parallel_for(64, 8, [&](int i) {
        ran[static_cast<size_t>(i)] = true;
        throw ItemError(i);
      });
    } catch (const ItemError& e) {
      ++caught;
      ASSERT_GE(e.index, 0);
      ASSERT_LT(e.index, 64);
      EXPECT_TRUE(ran[static_cast<size_t>(e.index)].load()) << "the rethrown exception must be one an item threw";
    }
    ASSERT_EQ(caught, 1) << "round " << round;
  }
}

TEST(ParallelFor, OnOneThreadTheFirstExceptionStopsTheLoopAtOnce) {
  std::vector<int> ran;
  EXPECT_THROW(parallel_for(10, 1, [&](int i) {
                 ran.push_back(i);
                 if (i == 3) throw ItemError(i);
               }),
               ItemError);
  EXPECT_EQ(ran, (std::vector<int>{0, 1, 2, 3}));
}

TEST(ParallelFor, TheLoopIsUsableAfterAnException) {
  EXPECT_THROW(parallel_for(100, 4, [](int i) {
                 if (i % 10 == 0) throw ItemError(i);
               }),
               ItemError);
  const auto c = counts_of(500, 4);
  for (int i = 0; i < 500; ++i) ASSERT_EQ(c[static_cast<size_t>(i)], 1) << i;
}

TEST(ParallelFor, NestedLoopsGiveTheSerialResult) {
  constexpr int kOuter = 6, kInner = 50;
  std::vector<long> sums(kOuter, 0);
  parallel_for(kOuter, 3, [&](int o) {
    std::atomic<long> s{0};
    parallel_for(kInner, 3, [&](int i) { s.fetch_add(static_cast<long>(o) * 1000 + i); });
    sums[static_cast<size_t>(o)] = s.load();
  });
  for (int o = 0; o < kOuter; ++o) EXPECT_EQ(sums[static_cast<size_t>(o)], static_cast<long>(o) * 1000 * kInner + kInner * (kInner - 1) / 2);
}

TEST(ParallelFor, AnExceptionInANestedLoopReachesTheOutermostCaller) {
  try {
    parallel_for(4, 2, [](int o) {
      parallel_for(20, 2, [o](int i) {
        if (o == 2 && i == 13) throw ItemError(o * 100 + i);
      });
    });
    ADD_FAILURE() << "the inner exception was lost";
  } catch (const ItemError& e) {
    EXPECT_EQ(e.index, 213);
  }
}

}  // namespace
}  // namespace sta
