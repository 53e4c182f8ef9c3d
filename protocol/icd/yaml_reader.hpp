// Typed access to YAML documents with errors that name the file and the key path,
// e.g. "targets/bit_carousel.yaml: static_bolts.angles_deg: expected a list of numbers".
#pragma once

#include "algorithms/model/icd_types.hpp"

#include <yaml-cpp/yaml.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace sta {

class ConfigError : public std::runtime_error {
 public:
  ConfigError(const std::string& file, const std::string& key, const std::string& what)
      : std::runtime_error(file + ": " + (key.empty() ? "" : key + ": ") + what), file_(file), key_(key) {}
  [[nodiscard]] const std::string& file() const { return file_; }
  [[nodiscard]] const std::string& key() const { return key_; }

 private:
  std::string file_;
  std::string key_;
};

// A YAML node with the file it came from and its key path.
class YamlNode {
 public:
  YamlNode(YAML::Node node, std::string file, std::string path)
      : node_(std::move(node)), file_(std::move(file)), path_(std::move(path)) {}

  // Parses a whole file; a syntax error names the file and line.
  static YamlNode load_file(const std::string& path, const std::string& display_name);
  static YamlNode load_string(const std::string& text, const std::string& display_name);

  [[nodiscard]] bool has(const std::string& key) const;
  [[nodiscard]] YamlNode operator[](const std::string& key) const;  // required child
  [[nodiscard]] YamlNode at(size_t index) const;
  [[nodiscard]] size_t size() const;  // of a sequence
  [[nodiscard]] std::vector<std::string> keys() const;  // of a map

  [[nodiscard]] double as_double() const;
  [[nodiscard]] double as_positive() const;
  [[nodiscard]] double as_non_negative() const;
  [[nodiscard]] int as_int() const;
  [[nodiscard]] std::string as_string() const;
  [[nodiscard]] bool as_bool() const;
  [[nodiscard]] std::vector<double> as_doubles() const;
  template <int N>
  [[nodiscard]] Eigen::Matrix<double, N, 1> as_vector() const {
    const auto v = as_doubles();
    if (static_cast<int>(v.size()) != N) fail("expected a list of " + std::to_string(N) + " numbers");
    Eigen::Matrix<double, N, 1> out;
    for (int i = 0; i < N; ++i) out[i] = v[static_cast<size_t>(i)];
    return out;
  }
  [[nodiscard]] Eigen::Matrix3d as_rotation() const;  // 3x3 rows, orthonormal to 1e-6
  // A map {rotation: 3x3, translation_m: [x, y, z]}; other keys are the caller's to reject.
  [[nodiscard]] Pose as_pose() const;

  [[nodiscard]] double get_double(const std::string& key, double fallback) const;

  [[noreturn]] void fail(const std::string& what) const;
  [[nodiscard]] const std::string& path() const { return path_; }
  [[nodiscard]] const std::string& file() const { return file_; }
  [[nodiscard]] const YAML::Node& raw() const { return node_; }

 private:
  YAML::Node node_;
  std::string file_;
  std::string path_;
};

// Throws a ConfigError naming the first key of the map `node` that is not in `allowed` (and
// listing those), so that a misspelt key is an error instead of a silently ignored one.
void reject_unknown_keys(const YamlNode& node, const std::vector<std::string>& allowed);

}  // namespace sta
