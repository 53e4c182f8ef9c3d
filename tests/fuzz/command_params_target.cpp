// A Command's params_json, decoded as sta-egsed's intake does (server/daemon/daemon.cpp,
// Daemon::handle): JSON text that must be an object, then the dictionary's checks for the kind.
// The first byte picks the kind (every kind of the dictionary) and whether the runtime limits
// are known (the server) or not (a console checking a sequence); the rest is params_json.
#include "protocol/dds/command_dictionary.hpp"
#include "tests/fuzz/targets.hpp"

#include <stdexcept>
#include <string>
#include <string_view>

namespace sta::fuzz {

namespace {

// A ParamError starts with the parameter's name (a key given or a parameter of the kind) or
// with params_json.
void expect_names_a_parameter(const dds::CommandSpec& spec, const nlohmann::json& params, const char* what) {
  expect_clear_message(what);
  const std::string_view msg(what);
  auto names = [&](std::string_view n) { return msg.size() > n.size() && msg.substr(0, n.size()) == n && msg[n.size()] == ':'; };
  if (names("params_json") || names(dds::kOnBusy.name)) return;
  for (const auto& p : spec.params)
    if (names(p.name)) return;
  if (params.is_object())
    for (auto it = params.begin(); it != params.end(); ++it)
      if (names(it.key())) return;
  throw std::logic_error("ParamError that names no parameter: " + std::string(msg));
}

}  // namespace

void command_params(const uint8_t* data, size_t size) {
  if (size == 0) return;
  const auto& spec = dds::kCommands[data[0] % dds::kCommands.size()];
  const bool server_limits = (data[0] / dds::kCommands.size()) % 2 == 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  const nlohmann::json params = nlohmann::json::parse(text, nullptr, false);
  if (params.is_discarded()) return;  // the intake rejects it: "params_json: expected a JSON object"
  dds::RuntimeLimits limits;
  if (server_limits) {
    limits.camera_exposure_us = std::pair{10.0, 1e6};
    limits.arm_max_speed_m_s = 0.25;
  }
  try {
    dds::check_param_values(spec, params, limits);
  } catch (const dds::ParamError& e) {
    expect_names_a_parameter(spec, params, e.what());
  }
  try {
    dds::check_params(spec, params, limits);
  } catch (const dds::ParamError& e) {
    expect_names_a_parameter(spec, params, e.what());
    return;
  }
  // Accepted: the handlers read every parameter through these.
  (void)dds::busy_policy(spec, params);
  (void)dds::value_or_default(spec, params, dds::kOnBusy.name);
  for (const auto& p : spec.params) (void)dds::value_or_default(spec, params, p.name);
}

}  // namespace sta::fuzz
