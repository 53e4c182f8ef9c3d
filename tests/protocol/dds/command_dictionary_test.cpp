// The command dictionary: docs/protocol.md's command table is the dictionary's rendering
// (regenerate it with `sta console kinds --markdown`), the generic parameter checks name what
// is wrong, and the JSON form carries every kind and parameter.
#include "protocol/dds/command_dictionary.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <vector>

namespace sta::dds {
namespace {

using json = nlohmann::json;

constexpr const char* kBegin = "<!-- BEGIN command dictionary:";
constexpr const char* kEnd = "<!-- END command dictionary -->";

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  std::string l;
  while (std::getline(in, l)) out.push_back(l);
  return out;
}

// A line diff (longest common subsequence): "- " lines only in `have`, "+ " only in `want`.
std::string diff(const std::vector<std::string>& have, const std::vector<std::string>& want) {
  const size_t n = have.size(), m = want.size();
  std::vector<std::vector<size_t>> L(n + 1, std::vector<size_t>(m + 1, 0));
  for (size_t i = n; i-- > 0;)
    for (size_t j = m; j-- > 0;) L[i][j] = have[i] == want[j] ? L[i + 1][j + 1] + 1 : std::max(L[i + 1][j], L[i][j + 1]);
  std::string d;
  size_t i = 0, j = 0;
  while (i < n || j < m) {
    if (i < n && j < m && have[i] == want[j]) {
      ++i, ++j;
    } else if (i < n && (j == m || L[i + 1][j] >= L[i][j + 1])) {
      d += "- " + have[i++] + "\n";
    } else {
      d += "+ " + want[j++] + "\n";
    }
  }
  return d;
}

TEST(CommandDictionary, DocsProtocolTableIsGeneratedFromTheDictionary) {
  const std::string path = std::string(STA_SOURCE_DIR) + "/docs/protocol.md";
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string doc = ss.str();
  const auto b = doc.find(kBegin);
  ASSERT_NE(b, std::string::npos) << path << ": no '" << kBegin << "' marker";
  const auto body = doc.find('\n', b) + 1;
  const auto e = doc.find(kEnd, body);
  ASSERT_NE(e, std::string::npos) << path << ": no '" << kEnd << "' marker";
  const auto have = lines(doc.substr(body, e - body));
  const auto want = lines(dictionary_markdown());
  EXPECT_TRUE(have == want) << path << ": the command table differs from protocol/dds/command_dictionary.hpp\n"
                            << "(- in the doc, + from the dictionary); regenerate it between the markers with\n"
                            << "  sta console kinds --markdown\n"
                            << diff(have, want);
}

TEST(CommandDictionary, TheDiffNamesWhatDiffers) {
  EXPECT_EQ(diff({"a", "b", "c"}, {"a", "x", "c", "d"}), "- b\n+ x\n+ d\n");
  EXPECT_EQ(diff({"a"}, {"a"}), "");
}

std::string error_of(const std::string& kind, const json& params, const RuntimeLimits& limits = {}) {
  const CommandSpec* spec = find_command(kind);
  if (spec == nullptr) return "no kind " + kind;
  try {
    check_params(*spec, params, limits);
  } catch (const ParamError& e) {
    return e.what();
  }
  return "";
}

TEST(CommandDictionary, GenericChecksNameTheParameterAndWhatIsWrong) {
  const RuntimeLimits limits{std::pair{10.0, 1e6}, 0.25};
  struct Case {
    std::string kind;
    json params;
    std::string error;
  };
  const std::vector<Case> cases = {
      {"ping", json::object(), ""},
      {"ping", {{"x", 1}}, "x: unknown parameter (expected none, on_busy)"},
      {"acquire", {{"colour", "red"}, {"exposure_us", 100}}, "colour: unknown parameter (expected target, slot, exposure_us, on_busy)"},
      {"set_exposure", json::object(), "exposure_us: missing required parameter (exposure time [us])"},
      {"set_exposure", {{"exposure_us", "fast"}}, "exposure_us: expected a number"},
      {"set_exposure", {{"exposure_us", 5}}, "exposure_us: 5 is out of range [10, 1000000]"},
      {"set_exposure", {{"exposure_us", 500}}, ""},
      {"acquire", {{"target", 3}}, "target: expected a target name"},
      {"move", {{"target", "bit_carousel"}}, "viewpoint: missing required parameter"},
      {"move", {{"viewpoint", "far"}, {"T_base_flange", json::array()}}, "T_base_flange: give T_base_flange or viewpoint, not both"},
      {"move", {{"T_base_flange", {{1, 0, 0}}}}, "T_base_flange: expected a row-major 4x4 matrix"},
      {"move", {{"viewpoint", "far"}, {"speed_m_s", 0.5}}, "speed_m_s: 0.5 is out of range [0.0001, 0.25]"},
      {"move", {{"viewpoint", "far"}, {"speed_m_s", 0.0}}, "speed_m_s: 0 is out of range [0.0001, 0.25]"},
      {"move", {{"viewpoint", "far"}, {"on_busy", "later"}}, "on_busy: expected \"queue\" or \"reject\""},
      {"approach", {{"viewpoints", json::array()}}, "viewpoints: expected a non-empty list of viewpoint names"},
      {"approach", {{"viewpoints", {"far", 2}}}, "viewpoints: 2 is not a viewpoint name"},
      {"approach", {{"viewpoints", {"far", "close"}}, {"on_busy", "queue"}}, ""},
      {"approach", {{"slot", 30}}, "slot: 30 is out of range [0, 29]"},
      {"approach", {{"slot", -1}}, "slot: -1 is out of range [0, 29]"},
      {"localize", {{"slot", 2.5}}, "slot: expected an integer"},
      {"localize", {{"slot", "3"}}, "slot: expected an integer"},
      {"localize", {{"slot", 29}}, ""},
      {"move", {{"slot", 3}, {"T_base_flange", json::array()}}, "T_base_flange: give T_base_flange or slot, not both"},
  };
  for (const auto& c : cases) {
    const std::string got = error_of(c.kind, c.params, limits);
    if (c.error.empty())
      EXPECT_EQ(got, "") << c.kind << " " << c.params.dump();
    else
      EXPECT_EQ(got.rfind(c.error, 0), 0u) << c.kind << " " << c.params.dump() << ": " << got;
  }
}

TEST(CommandDictionary, RuntimeBoundsNotKnownAreNotChecked) {
  // A console checking a sequence file knows no camera or arm: only the fixed bounds hold.
  EXPECT_EQ(error_of("set_exposure", {{"exposure_us", 5}}), "");
  EXPECT_EQ(error_of("move", {{"viewpoint", "far"}, {"speed_m_s", 5.0}}), "");
  EXPECT_EQ(error_of("move", {{"viewpoint", "far"}, {"speed_m_s", 0.0}}), "speed_m_s: 0 is below the minimum 0.0001");
}

TEST(CommandDictionary, BusyPolicyAndDefaults) {
  const CommandSpec& move = *find_command("move");
  EXPECT_EQ(busy_policy(move, json::object()), BusyPolicy::reject);
  EXPECT_EQ(busy_policy(move, {{"on_busy", "queue"}}), BusyPolicy::queue);
  EXPECT_EQ(busy_policy(*find_command("abort"), {{"on_busy", "queue"}}), BusyPolicy::immediate);
  EXPECT_EQ(busy_policy(*find_command("localize"), json::object()), BusyPolicy::queue);
  const CommandSpec& approach = *find_command("approach");
  // The server decides the default viewpoints (the target's ICD ones, farthest first).
  EXPECT_TRUE(value_or_default(approach, json::object(), "viewpoints").is_null());
  EXPECT_EQ(busy_policy(*find_command("pick_place"), json::object()), BusyPolicy::reject);
  EXPECT_EQ(value_or_default(approach, {{"viewpoints", {"close"}}}, "viewpoints"), json({"close"}));
  EXPECT_TRUE(value_or_default(approach, json::object(), "speed_m_s").is_null());
  EXPECT_EQ(find_command("dance"), nullptr);
  EXPECT_EQ(known_kinds().rfind("ping, get_status, ", 0), 0u) << known_kinds();
}

TEST(CommandDictionary, JsonCarriesEveryKindAndParameter) {
  const json j = dictionary_json();
  EXPECT_EQ(j["format"], "sta-command-dictionary/1");
  ASSERT_EQ(j["kinds"].size(), kCommands.size());
  for (size_t i = 0; i < kCommands.size(); ++i) {
    const auto& k = j["kinds"][i];
    EXPECT_EQ(k["kind"], std::string(kCommands[i].kind));
    EXPECT_EQ(k["busy_policy"], to_string(kCommands[i].busy));
    ASSERT_EQ(k["params"].size(), kCommands[i].params.size());
    for (const auto& p : k["params"]) EXPECT_TRUE(j["param_types"].contains(p["type"].get<std::string>())) << p.dump();
  }
  EXPECT_EQ(j["common_params"][0]["choices"], json({"queue", "reject"}));
  const auto& move = j["kinds"][8];
  ASSERT_EQ(move["kind"], "move");
  EXPECT_EQ(move["params"][1]["required_unless"], "T_base_flange");
  EXPECT_EQ(move["params"][2]["excludes"], json({"target", "viewpoint", "slot"}));
  EXPECT_EQ(move["params"][3]["range"], json({{"min", 1e-4}, {"max", nullptr}, {"runtime_limit", "arm_max_speed"}}));
  // Every fixed default satisfies its own parameter's checks.
  for (const auto& c : kCommands)
    for (const auto& p : c.params)
      if (!p.default_json.empty()) {
        json params = {{std::string(p.name), json::parse(p.default_json)}};
        for (const auto& q : c.params)
          if (q.required && q.name != p.name) params[std::string(q.name)] = q.type == ParamType::number ? json(1.0) : json("x");
        EXPECT_EQ(error_of(std::string(c.kind), params), "") << c.kind << "." << p.name;
      }
}

TEST(CommandDictionary, TextFormNamesEveryKind) {
  const std::string t = dictionary_text();
  for (const auto& c : kCommands) EXPECT_NE(t.find(std::string(c.kind) + " ["), std::string::npos) << c.kind;
  EXPECT_NE(t.find("every kind: on_busy"), std::string::npos);
}

}  // namespace
}  // namespace sta::dds
