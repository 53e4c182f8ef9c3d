#include "drivers/camera/camera_factory.hpp"
#include "drivers/camera/test_pattern_source.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

namespace sta {
namespace {

std::string spec_error(const std::string& spec, const CameraFactoryContext& ctx = {}) {
  try {
    make_camera(spec, ctx);
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::invalid_parameter);
    return e.what();
  }
  ADD_FAILURE() << "spec '" << spec << "' accepted";
  return {};
}

TEST(CameraFactory, ParsesTheThreeBackends) {
  EXPECT_EQ(parse_camera_spec("sim").backend, "sim");
  const auto a = parse_camera_spec("aravis:192.168.1.20");
  EXPECT_EQ(a.backend, "aravis");
  EXPECT_EQ(a.target, "192.168.1.20");
  EXPECT_EQ(parse_camera_spec("aravis:Basler-21234567").target, "Basler-21234567");
  const auto v = parse_camera_spec("v4l2:/dev/video2");
  EXPECT_EQ(v.backend, "v4l2");
  EXPECT_EQ(v.target, "/dev/video2");
}

TEST(CameraFactory, BadSpecsAreRejectedWithTheSpecNamed) {
  EXPECT_NE(spec_error("gige:1.2.3.4").find("'gige:1.2.3.4'"), std::string::npos);
  EXPECT_NE(spec_error("gige:1.2.3.4").find("unknown backend 'gige'"), std::string::npos);
  EXPECT_NE(spec_error("aravis:").find("needs an address"), std::string::npos);
  EXPECT_NE(spec_error("v4l2:video0").find("not a /dev path"), std::string::npos);
  EXPECT_NE(spec_error("").find("camera spec ''"), std::string::npos);
  EXPECT_NE(spec_error("sim").find("needs a frame source"), std::string::npos);
}

TEST(CameraFactory, MakesEachBackendUnopened) {
  CameraFactoryContext ctx;
  ctx.model = test::icd().camera;
  TestPatternOptions po;
  po.width = 48;
  po.height = 32;
  ctx.sim_source = std::make_shared<TestPatternSource>(ctx.model, po);
  auto sim = make_camera("sim", ctx);
  EXPECT_FALSE(sim->is_open());
  sim->open();
  EXPECT_EQ(sim->info().backend, "sim");
  EXPECT_EQ(sim->info().sensor_width, 48);
  EXPECT_FALSE(make_camera("aravis:127.0.0.1", ctx)->is_open());  // no I/O until open()
  auto v4l2 = make_camera("v4l2:/dev/video-does-not-exist", ctx);
  try {
    v4l2->open();
    FAIL() << "opened a missing device";
  } catch (const CameraError& e) {
    EXPECT_EQ(e.kind(), CameraErrorKind::disconnected);
    EXPECT_NE(std::string(e.what()).find("/dev/video-does-not-exist"), std::string::npos);
  }
}

}  // namespace
}  // namespace sta
