#include "protocol/icd/yaml_reader.hpp"

#include "algorithms/geometry/pose.hpp"

#include <algorithm>
#include <cmath>

namespace sta {

YamlNode YamlNode::load_file(const std::string& path, const std::string& display_name) {
  try {
    return YamlNode(YAML::LoadFile(path), display_name, "");
  } catch (const YAML::BadFile&) {
    throw ConfigError(display_name, "", "cannot open file '" + path + "'");
  } catch (const YAML::ParserException& e) {
    throw ConfigError(display_name, "", "malformed YAML at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

YamlNode YamlNode::load_string(const std::string& text, const std::string& display_name) {
  try {
    return YamlNode(YAML::Load(text), display_name, "");
  } catch (const YAML::ParserException& e) {
    throw ConfigError(display_name, "", "malformed YAML at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

void YamlNode::fail(const std::string& what) const { throw ConfigError(file_, path_, what); }

bool YamlNode::has(const std::string& key) const { return node_.IsMap() && node_[key].IsDefined() && !node_[key].IsNull(); }

YamlNode YamlNode::operator[](const std::string& key) const {
  const std::string child = path_.empty() ? key : path_ + "." + key;
  if (!node_.IsMap()) fail("expected a map with key '" + key + "'");
  const YAML::Node n = node_[key];
  if (!n.IsDefined() || n.IsNull()) throw ConfigError(file_, child, "missing required key");
  return YamlNode(n, file_, child);
}

YamlNode YamlNode::at(size_t index) const {
  if (!node_.IsSequence()) fail("expected a list");
  if (index >= node_.size()) fail("index " + std::to_string(index) + " out of range");
  return YamlNode(node_[index], file_, path_ + "[" + std::to_string(index) + "]");
}

size_t YamlNode::size() const {
  if (!node_.IsSequence()) fail("expected a list");
  return node_.size();
}

std::vector<std::string> YamlNode::keys() const {
  if (!node_.IsMap()) fail("expected a map");
  std::vector<std::string> out;
  for (const auto& kv : node_) {
    // A complex key (`? [a] : v`, or a tagged flow map `!x {a: 1}` as a key) names nothing: it
    // threw a bare yaml-cpp bad conversion (found by fuzzing the sequence loader).
    if (!kv.first.IsScalar()) fail("expected names as keys, got a list or map as a key");
    out.push_back(kv.first.as<std::string>());
  }
  return out;
}

double YamlNode::as_double() const {
  if (!node_.IsScalar()) fail("expected a number");
  try {
    const double v = node_.as<double>();
    if (!std::isfinite(v)) fail("expected a finite number");
    return v;
  } catch (const YAML::BadConversion&) {
    fail("expected a number, got '" + node_.Scalar() + "'");
  }
}

double YamlNode::as_positive() const {
  const double v = as_double();
  if (!(v > 0.0)) fail("expected a positive number, got " + node_.Scalar());
  return v;
}

double YamlNode::as_non_negative() const {
  const double v = as_double();
  if (v < 0.0) fail("expected a non-negative number, got " + node_.Scalar());
  return v;
}

int YamlNode::as_int() const {
  if (!node_.IsScalar()) fail("expected an integer");
  try {
    return node_.as<int>();
  } catch (const YAML::BadConversion&) {
    fail("expected an integer, got '" + node_.Scalar() + "'");
  }
}

std::string YamlNode::as_string() const {
  if (!node_.IsScalar()) fail("expected a string");
  return node_.Scalar();
}

bool YamlNode::as_bool() const {
  if (!node_.IsScalar()) fail("expected true or false");
  try {
    return node_.as<bool>();
  } catch (const YAML::BadConversion&) {
    fail("expected true or false, got '" + node_.Scalar() + "'");
  }
}

std::vector<double> YamlNode::as_doubles() const {
  if (!node_.IsSequence()) fail("expected a list of numbers");
  std::vector<double> out;
  out.reserve(node_.size());
  for (const auto& item : node_) {
    if (!item.IsScalar()) fail("expected a list of numbers");
    try {
      out.push_back(item.as<double>());
    } catch (const YAML::BadConversion&) {
      fail("expected a list of numbers");
    }
    if (!std::isfinite(out.back())) fail("expected a list of finite numbers");
  }
  return out;
}

Eigen::Matrix3d YamlNode::as_rotation() const {
  if (!node_.IsSequence() || node_.size() != 3) fail("expected a 3x3 rotation matrix (3 rows of 3 numbers)");
  Eigen::Matrix3d R;
  for (size_t r = 0; r < 3; ++r) {
    const auto row = at(r).as_doubles();
    if (row.size() != 3) at(r).fail("expected a row of 3 numbers");
    for (size_t c = 0; c < 3; ++c) R(static_cast<int>(r), static_cast<int>(c)) = row[c];
  }
  if (orthonormality_error(R) > 1e-6) fail("rotation is not orthonormal to 1e-6");
  return R;
}

Pose YamlNode::as_pose() const {
  return make_pose((*this)["rotation"].as_rotation(), (*this)["translation_m"].as_vector<3>());
}

double YamlNode::get_double(const std::string& key, double fallback) const {
  return has(key) ? (*this)[key].as_double() : fallback;
}

void reject_unknown_keys(const YamlNode& node, const std::vector<std::string>& allowed) {
  for (const auto& key : node.keys()) {
    if (std::find(allowed.begin(), allowed.end(), key) != allowed.end()) continue;
    std::string list;
    for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
    throw ConfigError(node.file(), node.path().empty() ? key : node.path() + "." + key,
                      "unknown key (expected one of: " + list + ")");
  }
}

}  // namespace sta
