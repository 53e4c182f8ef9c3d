#include "algorithms/preprocess/tonemap.hpp"
#include "tests/algorithms/preprocess/disc_targets.hpp"

#include "algorithms/preprocess/sensor_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace sta::preprocess {
namespace {

struct Disc {
  cv::Point2d c;
  double level;  // background radiance around it
};

// A sunlit half and a shadowed half 1000x darker, bolts in both and next to the shadow edge.
cv::Mat bolt_scene(std::vector<Disc>& discs, double head_r, double socket_r) {
  const int w = 640, h = 400;
  cv::Mat r(h, w, CV_32F);
  const double sun = 1e6, shade = 1e3;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) r.at<float>(y, x) = static_cast<float>(x < 320 ? sun : shade);
  const double xs[] = {60.3, 150.71, 268.45, 371.12, 480.6, 580.27};
  const double ys[] = {80.37, 200.5, 318.83};
  for (double x : xs)
    for (double y : ys) discs.push_back({cv::Point2d(x, y), x < 320 ? sun : shade});
  for (const auto& d : discs) {
    test::add_disc(r, d.c, head_r, 1.5 * d.level);            // head: 2.5x the face
    test::add_disc(r, d.c, socket_r, -2.35 * d.level);        // socket: 0.15x the face
  }
  cv::GaussianBlur(r, r, cv::Size(0, 0), 1.2);
  return r;
}

TEST(Tonemap, CircleCentresAgreeWithLinearRadianceWithin002Px) {
  std::vector<Disc> discs;
  const double head_r = 14.0, socket_r = 6.0;
  const cv::Mat radiance = bolt_scene(discs, head_r, socket_r);
  Tonemapper tm;
  cv::Mat out32, out8;
  const TonemapStats st = tm.apply(radiance, 1.0, out32, CV_32F);
  tm.apply(radiance, 1.0, out8, CV_8U);
  EXPECT_LT(st.base_compression, 1.0);  // the shadow makes the base range exceed 3 stops
  double worst32 = 0, worst8 = 0;
  for (const auto& d : discs) {
    for (double r0 : {head_r, socket_r}) {
      const cv::Point2d lin = test::edge_centre(radiance, d.c, r0);
      const cv::Point2d t32 = test::edge_centre(out32, d.c, r0);
      const cv::Point2d t8 = test::edge_centre(out8, d.c, r0);
      const double e32 = cv::norm(lin - t32), e8 = cv::norm(lin - t8);
      worst32 = std::max(worst32, e32);
      worst8 = std::max(worst8, e8);
      EXPECT_LT(e32, 0.02) << "disc at " << d.c << " radius " << r0;
      EXPECT_LT(cv::norm(lin - d.c), 0.02) << "the centre finder itself is off at " << d.c;
    }
  }
  std::printf("[figure] tonemap edge shift: worst centre difference tonemapped vs linear %.4f px (float), %.4f px (8-bit)\n",
              worst32, worst8);
  EXPECT_LT(worst8, 0.02);
}

TEST(Tonemap, KeepsLocalContrastInSunAndShadow) {
  std::vector<Disc> discs;
  const cv::Mat radiance = bolt_scene(discs, 14.0, 6.0);
  Tonemapper tm;
  cv::Mat out;
  tm.apply(radiance, 1.0, out, CV_32F);
  // Head vs face and socket vs head contrast in the tonemapped image, sunlit vs shadowed bolt.
  auto contrast = [&](const Disc& d) {
    const float face = out.at<float>(cv::Point(static_cast<int>(d.c.x + 22), static_cast<int>(d.c.y)));
    const float head = out.at<float>(cv::Point(static_cast<int>(d.c.x + 10), static_cast<int>(d.c.y)));
    const float socket = out.at<float>(cv::Point(static_cast<int>(d.c.x), static_cast<int>(d.c.y)));
    return std::pair{head - face, head - socket};
  };
  const auto sun = contrast(discs[0]), shade = contrast(discs.back());
  EXPECT_GT(sun.first, 0.05f);
  EXPECT_GT(shade.first, 0.05f);
  EXPECT_GT(sun.second, 0.1f);
  EXPECT_GT(shade.second, 0.1f);
  EXPECT_NEAR(sun.first, shade.first, 0.02f);  // the same local contrast whatever the light
  double mn, mx;
  cv::minMaxLoc(out, &mn, &mx);
  EXPECT_GE(mn, 0.0);
  EXPECT_LE(mx, 1.0);
}

// Every instruction set the CPU has (baseline, AVX2, AVX-512 row loops) gives the same bits,
// 8-bit and float, on widths that leave tails for 8- and 16-pixel steps and low-resolution
// intervals of every length (637 = 39 blocks of 16 + 13). The levels the CPU lacks fall back
// to the best it has (the ctest entries with STA_SIMD_DISABLE_* run this with fewer).
TEST(Tonemap, EveryInstructionSetGivesTheSameBits) {
  std::vector<Disc> discs;
  const cv::Mat scene = bolt_scene(discs, 14.0, 6.0);
  for (const cv::Size size : {cv::Size(640, 400), cv::Size(637, 397), cv::Size(45, 31)}) {
    const cv::Mat radiance = scene(cv::Rect(cv::Point(0, 0), size)).clone();
    for (const int depth : {CV_8U, CV_32F}) {
      TonemapOptions base_opt;
      base_opt.max_isa = simd::Isa::kBaseline;
      cv::Mat ref;
      const TonemapStats s0 = Tonemapper(base_opt).apply(radiance, 1.0, ref, depth);
      for (const simd::Isa isa : {simd::Isa::kAvx2, simd::Isa::kAvx512}) {
        TonemapOptions opt;
        opt.max_isa = isa;
        cv::Mat out;
        const TonemapStats st = Tonemapper(opt).apply(radiance, 1.0, out, depth);
        const std::string what = std::to_string(size.width) + "x" + std::to_string(size.height) + " depth " +
                                 std::to_string(depth) + " " + simd::isa_name(simd::isa_up_to(isa));
        ASSERT_EQ(out.size(), ref.size()) << what;
        EXPECT_EQ(cv::norm(out, ref, cv::NORM_INF), 0.0) << what;
        EXPECT_EQ(st.black_log2, s0.black_log2) << what;
        EXPECT_EQ(st.white_log2, s0.white_log2) << what;
      }
    }
  }
}

TEST(Tonemap, RejectsBadInput) {
  Tonemapper tm;
  cv::Mat out;
  EXPECT_THROW(tm.apply(cv::Mat(), 1.0, out), PreprocessError);
  EXPECT_THROW(tm.apply(cv::Mat(4, 4, CV_16U), 1.0, out), PreprocessError);
  EXPECT_THROW(tm.apply(cv::Mat(4, 4, CV_32F, cv::Scalar(1)), 0.0, out), PreprocessError);
  EXPECT_THROW(tm.apply(cv::Mat(4, 4, CV_32F, cv::Scalar(1)), 1.0, out, CV_16U), PreprocessError);
}

}  // namespace
}  // namespace sta::preprocess
