// Loading acceptance sequences: the shipped ones, and bad files whose error names the file
// and the key at fault.
#include "protocol/dds/command_dictionary.hpp"
#include "protocol/icd/yaml_reader.hpp"
#include "server/console/sequence.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <set>

namespace sta::console {
namespace {

namespace fs = std::filesystem;

// In a folder of the running test's own: CTest may run the cases side by side.
fs::path write_sequence(const std::string& name, const std::string& text) {
  const std::string test_name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
  const fs::path dir = fs::path(STA_BINARY_DIR) / "test-scratch" / ("console-load-" + test_name);
  fs::create_directories(dir);
  const fs::path file = dir / (name + ".yaml");
  std::ofstream(file) << text;
  return file;
}

std::vector<fs::path> shipped_sequences() {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(fs::path(STA_SOURCE_DIR) / "sequences"))
    if (e.path().extension() == ".yaml") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

TEST(SequenceLoad, EveryShippedSequenceLoads) {
  const auto files = shipped_sequences();
  ASSERT_GE(files.size(), 3u);
  std::set<std::string> names;
  for (const auto& f : files) {
    Sequence s;
    ASSERT_NO_THROW(s = load_sequence(f)) << f;
    EXPECT_FALSE(s.name.empty()) << f;
    EXPECT_FALSE(s.description.empty()) << f;
    EXPECT_FALSE(s.steps.empty()) << f;
    EXPECT_TRUE(names.insert(s.name).second) << "two sequences named " << s.name;
    for (const auto* phase : {&s.setup, &s.steps, &s.teardown})
      for (const auto& step : *phase) {
        EXPECT_FALSE(step.name.empty()) << f;
        EXPECT_NE(step.command.empty(), step.await.empty()) << f << ": " << step.name;
        EXPECT_GT(step.timeout_s, 0.0) << f << ": " << step.name;
      }
  }
  EXPECT_EQ(names, (std::set<std::string>{"bit_carousel_progressive_approach", "exposure_sweep", "abort_during_motion",
                                          "os_insertion_approach", "os_lid_placement", "workbench_handover"}));
}

TEST(SequenceLoad, ApproachSequenceCarriesItsStageBounds) {
  const auto s = load_sequence(fs::path(STA_SOURCE_DIR) / "sequences/bit_carousel_approach.yaml");
  EXPECT_TRUE(s.stop_on_failure);
  ASSERT_EQ(s.setup.size(), 2u);
  EXPECT_EQ(s.setup[0].command, "ping");
  EXPECT_DOUBLE_EQ(s.setup[0].timeout_s, 10.0);
  EXPECT_EQ(s.setup[1].expect.status_state, "idle");
  ASSERT_EQ(s.steps.size(), 2u);
  const Step& a = s.steps[0];
  EXPECT_EQ(a.command, "approach");
  EXPECT_EQ(a.params, nlohmann::json({{"target", "bit_carousel"}}));
  EXPECT_DOUBLE_EQ(a.timeout_s, 1200.0);
  EXPECT_EQ(a.expect.outcome, "succeeded");
  EXPECT_EQ(a.expect.result_status, "ok");
  EXPECT_EQ(a.expect.archive_captures, 3);
  ASSERT_EQ(a.expect.stage_error.size(), 3u);
  EXPECT_EQ(a.expect.stage_error.at("far").translation_norm_mm, 0.0032);
  EXPECT_EQ(a.expect.stage_error.at("far").rotation_norm_deg, 0.0067);
  EXPECT_EQ(a.expect.stage_error.at("close").translation_norm_mm, 0.0031);
  EXPECT_FALSE(a.expect.truth_error.translation_norm_mm.has_value());
  ASSERT_EQ(s.teardown.size(), 1u);
  EXPECT_EQ(s.teardown[0].params, nlohmann::json({{"target", "bit_carousel"}, {"viewpoint", "far"}}));
}

TEST(SequenceLoad, AbortSequenceAwaitsItsBackgroundMove) {
  const auto s = load_sequence(fs::path(STA_SOURCE_DIR) / "sequences/abort_during_motion.yaml");
  ASSERT_GE(s.steps.size(), 3u);
  EXPECT_TRUE(s.steps[0].background);
  EXPECT_EQ(s.steps[0].params["speed_m_s"], 0.02);
  EXPECT_DOUBLE_EQ(s.steps[1].delay_s, 1.0);
  EXPECT_EQ(s.steps[2].await, "slow_move");
  EXPECT_TRUE(s.steps[2].command.empty());
  EXPECT_EQ(s.steps[2].expect.outcome, "aborted");
}

TEST(SequenceLoad, ParameterScalarsKeepTheirYamlTypes) {
  const auto s = load_sequence(write_sequence("types", R"(name: types
steps:
  - name: s
    command: acquire
    params: {exposure_us: 100, ratio: 2.5, hdr: true, label: far, quoted: "42", list: [1, 2], nested: {a: null}}
    expect: {outcome: rejected}   # parameters acquire does not know: only their YAML types matter here
)"));
  const auto& p = s.steps[0].params;
  EXPECT_TRUE(p["exposure_us"].is_number_integer());
  EXPECT_EQ(p["ratio"], 2.5);
  EXPECT_EQ(p["hdr"], true);
  EXPECT_EQ(p["label"], "far");
  EXPECT_EQ(p["quoted"], "42") << "a quoted scalar stays a string";
  EXPECT_EQ(p["list"], nlohmann::json({1, 2}));
  EXPECT_TRUE(p["nested"]["a"].is_null());
}

struct BadCase {
  const char* name;
  std::string text;
  std::string key;    // ConfigError::key()
  std::string what;   // in the message
};

TEST(SequenceLoad, BadSequencesNameTheFileAndTheKey) {
  const std::string ping = "  - {name: p, command: ping}\n";
  const std::vector<BadCase> cases = {
      {"no_steps", "name: x\nsetup:\n" + ping, "steps", "a sequence needs at least one step"},
      {"empty_steps", "name: x\nsteps: []\n", "steps", "a sequence needs at least one step"},
      {"no_name", "steps:\n" + ping, "name", "missing required key"},
      {"unknown_top_key", "name: x\nstop_on_fail: true\nsteps:\n" + ping, "stop_on_fail", "unknown key"},
      {"steps_not_a_list", "name: x\nsteps: {name: p, command: ping}\n", "steps", "expected a list"},
      {"step_not_a_map", "name: x\nsteps: [ping]\n", "steps[0]", "expected a map"},
      {"unknown_kind", "name: x\nsteps:\n  - {name: d, command: dance}\n", "steps[0].command",
       "unknown command kind 'dance' (expected one of: ping, get_status"},
      {"param_type", "name: x\nsteps:\n  - {name: m, command: move, params: {viewpoint: far, speed_m_s: fast}}\n",
       "steps[0].params", "speed_m_s: expected a number"},
      {"param_unknown", "name: x\nsteps:\n  - {name: m, command: move, params: {viewpoint: far, sped_m_s: 0.1}}\n",
       "steps[0].params", "sped_m_s: unknown parameter (expected"},
      {"param_missing", "name: x\nsteps:\n  - {name: m, command: move}\n", "steps[0].command",
       "viewpoint: missing required parameter"},
      {"param_range", "name: x\nsteps:\n  - {name: m, command: approach, params: {viewpoints: far}}\n", "steps[0].params",
       "viewpoints: expected a non-empty list of viewpoint names"},
      {"bad_status_state", "name: x\nsteps:\n  - {name: p, command: ping, expect: {status_state: napping}}\n",
       "steps[0].expect.status_state", "expected a server state (starting, idle, busy, shutting_down)"},
      {"kind_not_a_string", "name: x\nsteps:\n  - {name: d, command: [ping]}\n", "steps[0].command", "expected a string"},
      {"neither_command_nor_await", "name: x\nsteps:\n  - {name: d}\n", "steps[0]", "give either command or await"},
      {"both_command_and_await", "name: x\nsteps:\n  - {name: b, command: move, params: {viewpoint: far}, background: true}\n  - {name: d, command: ping, await: b}\n",
       "steps[1]", "give either command or await"},
      {"await_unknown", "name: x\nsteps:\n  - {name: d, await: nothing}\n", "steps[0].await",
       "no earlier background step named 'nothing'"},
      {"await_foreground", "name: x\nsteps:\n" + ping + "  - {name: d, await: p}\n", "steps[1].await",
       "no earlier background step named 'p'"},
      {"await_with_params", "name: x\nsteps:\n  - {name: b, command: move, params: {viewpoint: far}, background: true}\n  - {name: d, await: b, params: {a: 1}}\n",
       "steps[1].params", "an await step sends no command"},
      {"duplicate_name", "name: x\nsteps:\n" + ping + ping, "steps[1].name", "duplicate step name 'p'"},
      {"timeout_zero", "name: x\nsteps:\n  - {name: p, command: ping, timeout_s: 0}\n", "steps[0].timeout_s",
       "expected a positive number, got 0"},
      {"timeout_negative", "name: x\nsteps:\n  - {name: p, command: ping, timeout_s: -5}\n", "steps[0].timeout_s",
       "expected a positive number"},
      {"timeout_text", "name: x\nsteps:\n  - {name: p, command: ping, timeout_s: soon}\n", "steps[0].timeout_s",
       "expected a number, got 'soon'"},
      {"delay_negative", "name: x\nsteps:\n  - {name: p, command: ping, delay_s: -1}\n", "steps[0].delay_s",
       "expected a non-negative number"},
      {"background_not_bool", "name: x\nsteps:\n  - {name: p, command: ping, background: maybe}\n", "steps[0].background",
       "expected true or false, got 'maybe'"},
      {"stop_not_bool", "name: x\nstop_on_failure: 3\nsteps:\n" + ping, "stop_on_failure", "expected true or false"},
      {"params_not_a_map", "name: x\nsteps:\n  - {name: p, command: move, params: [1, 2]}\n", "steps[0].params",
       "expected a map of command parameters"},
      {"unknown_step_key", "name: x\nsteps:\n  - {name: p, command: ping, retries: 3}\n", "steps[0].retries", "unknown key"},
      {"unknown_expect_key", "name: x\nsteps:\n  - {name: p, command: ping, expect: {outcome: succeeded, colour: red}}\n",
       "steps[0].expect.colour", "unknown key"},
      {"bad_outcome", "name: x\nsteps:\n  - {name: p, command: ping, expect: {outcome: passed}}\n", "steps[0].expect.outcome",
       "expected succeeded, failed, aborted or rejected"},
      {"expect_not_a_map", "name: x\nsteps:\n  - {name: p, command: ping, expect: ok}\n", "steps[0].expect", "expected a map"},
      {"bound_negative", "name: x\nsteps:\n  - {name: p, command: localize, expect: {truth_error: {translation_norm_mm: -1}}}\n",
       "steps[0].expect.truth_error.translation_norm_mm", "expected a positive number"},
      {"bound_unknown_key", "name: x\nsteps:\n  - {name: p, command: localize, expect: {truth_error: {translation_mm: 1}}}\n",
       "steps[0].expect.truth_error.translation_mm", "unknown key"},
      {"tube_rest_bound_negative",
       "name: x\nsteps:\n  - {name: p, command: approach, expect: {stages: {close: {tube_rest_error_mm: 0}}}}\n",
       "steps[0].expect.stages.close.tube_rest_error_mm", "expected a positive number"},
      {"placement_bound_unknown_key",
       "name: x\nsteps:\n  - {name: p, command: pick_place, expect: {placement_error: {seat_mm: 1}}}\n",
       "steps[0].expect.placement_error.seat_mm", "unknown key"},
      {"stage_bound_not_a_map", "name: x\nsteps:\n  - {name: p, command: approach, expect: {stages: {far: 4}}}\n",
       "steps[0].expect.stages.far", "expected a map"},
      {"stage_bound_text", "name: x\nsteps:\n  - {name: p, command: approach, expect: {stages: {far: {rotation_norm_deg: big}}}}\n",
       "steps[0].expect.stages.far.rotation_norm_deg", "expected a number, got 'big'"},
      {"captures_not_int", "name: x\nsteps:\n  - {name: p, command: acquire, expect: {archive_captures: 1.5}}\n",
       "steps[0].expect.archive_captures", "expected an integer, got '1.5'"},
      {"captures_negative", "name: x\nsteps:\n  - {name: p, command: acquire, expect: {archive_captures: -1}}\n",
       "steps[0].expect.archive_captures", "expected a count >= 0"},
      {"expect_on_background", "name: x\nsteps:\n  - {name: p, command: move, background: true, expect: {outcome: aborted}}\n",
       "steps[0].expect", "checked by its await step"},
      {"teardown_bad", "name: x\nsteps:\n" + ping + "teardown:\n  - {name: t, command: retreat}\n", "teardown[0].command",
       "unknown command kind 'retreat'"},
      // Found by fuzzing (tests/fuzz/corpus/sequence/near_complex_key.yaml): a bare yaml-cpp bad conversion.
      {"param_complex_key", "name: x\nsteps:\n  - {name: m, command: move, params: {? [target] : bit_carousel, viewpoint: far}}\n",
       "steps[0].params", "expected parameter names as keys"},
      {"setup_bad", "name: x\nsetup:\n  - {name: t, command: ping, timeout_s: []}\nsteps:\n" + ping, "setup[0].timeout_s",
       "expected a number"},
  };
  for (const auto& c : cases) {
    const fs::path file = write_sequence(c.name, c.text);
    try {
      load_sequence(file);
      ADD_FAILURE() << c.name << ": loaded without an error";
    } catch (const ConfigError& e) {
      EXPECT_EQ(e.file(), file.string()) << c.name;
      EXPECT_EQ(e.key(), c.key) << c.name << ": " << e.what();
      const std::string msg = e.what();
      EXPECT_EQ(msg.rfind(file.string() + ": ", 0), 0u) << c.name << ": " << msg;
      EXPECT_NE(msg.find(c.what), std::string::npos) << c.name << ": " << msg;
    }
  }
}

TEST(SequenceLoad, UnreadableOrMalformedFilesAreNamed) {
  const fs::path missing = fs::path(STA_BINARY_DIR) / "test-scratch" / "no-such-sequence.yaml";
  try {
    load_sequence(missing);
    ADD_FAILURE() << "a missing file loaded";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open file"), std::string::npos) << e.what();
    EXPECT_EQ(e.file(), missing.string());
  }
  const fs::path bad = write_sequence("malformed", "name: x\nsteps:\n  - {name: p, command: ping\n");
  try {
    load_sequence(bad);
    ADD_FAILURE() << "malformed YAML loaded";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("malformed YAML at line"), std::string::npos) << e.what();
    EXPECT_EQ(e.file(), bad.string());
  }
}

// Every kind the server executes may appear in a sequence. (Sent without their required
// parameters, so each step expects the server to refuse it: BadSequences checks parameters.)
TEST(SequenceLoad, EveryDictionaryCommandKindIsAccepted) {
  std::string text = "name: kinds\nsteps:\n";
  for (const auto& c : dds::kCommands)
    text += "  - {name: s_" + std::string(c.kind) + ", command: " + std::string(c.kind) + ", expect: {outcome: rejected}}\n";
  const auto s = load_sequence(write_sequence("kinds", text));
  ASSERT_EQ(s.steps.size(), dds::kCommands.size());
  for (size_t i = 0; i < s.steps.size(); ++i) EXPECT_EQ(s.steps[i].command, dds::kCommands[i].kind);
}

}  // namespace
}  // namespace sta::console
