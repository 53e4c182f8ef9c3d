// The shared YAML helpers of protocol/icd/yaml_reader.hpp that every configuration reader uses
// (ICD, daemon, arm simulator, simulator, console sequences): unknown keys and poses.
#include "protocol/icd/yaml_reader.hpp"

#include <gtest/gtest.h>

#include <functional>
#include <string>

namespace sta {
namespace {

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(YamlReader, RejectUnknownKeysNamesFileKeyPathAndTheAllowedKeys) {
  const YamlNode root = YamlNode::load_string("arm:\n  speed_m_s: 1\n  sped_m_s: 2\n", "server.yaml");
  EXPECT_NO_THROW(reject_unknown_keys(root, {"arm"}));
  EXPECT_EQ(error_of([&] { reject_unknown_keys(root["arm"], {"speed_m_s", "workspace"}); }),
            "server.yaml: arm.sped_m_s: unknown key (expected one of: speed_m_s, workspace)");
  EXPECT_EQ(error_of([&] { reject_unknown_keys(root, {"camera"}); }),
            "server.yaml: arm: unknown key (expected one of: camera)");
  EXPECT_NE(error_of([&] { reject_unknown_keys(root["arm"]["speed_m_s"], {"x"}); }).find("expected a map"), std::string::npos);
}

// Found by fuzzing (tests/fuzz/corpus/sequence/regress_tagged_map_key.yaml): a list or map as a
// key threw a bare yaml-cpp bad conversion out of every reader.
TEST(YamlReader, AListOrMapAsAKeyIsAnErrorNamingTheFileAndKey) {
  const YamlNode root = YamlNode::load_string("steps:\n  - {name: a, !params: {exposure_us: [1]}}\n  - {? [x] : 1}\n", "seq.yaml");
  EXPECT_EQ(error_of([&] { reject_unknown_keys(root["steps"].at(0), {"name"}); }),
            "seq.yaml: steps[0]: expected names as keys, got a list or map as a key");
  EXPECT_EQ(error_of([&] { (void)root["steps"].at(1).keys(); }), "seq.yaml: steps[1]: expected names as keys, got a list or map as a key");
}

TEST(YamlReader, PoseIsRotationAndTranslation) {
  const YamlNode n = YamlNode::load_string(
      "good: {rotation: [[0, -1, 0], [1, 0, 0], [0, 0, 1]], translation_m: [0.1, 0.2, 0.3]}\n"
      "no_translation: {rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}\n"
      "skewed: {rotation: [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], translation_m: [0, 0, 0]}\n",
      "poses.yaml");
  const Pose T = n["good"].as_pose();
  EXPECT_NEAR(T.linear()(0, 1), -1.0, 1e-15);
  EXPECT_NEAR(T.linear()(1, 0), 1.0, 1e-15);
  EXPECT_NEAR((T.translation() - Eigen::Vector3d(0.1, 0.2, 0.3)).norm(), 0.0, 1e-15);
  EXPECT_EQ(error_of([&] { (void)n["no_translation"].as_pose(); }),
            "poses.yaml: no_translation.translation_m: missing required key");
  EXPECT_NE(error_of([&] { (void)n["skewed"].as_pose(); }).find("skewed.rotation: rotation is not orthonormal"),
            std::string::npos);
}

}  // namespace
}  // namespace sta
