#include "server/console/sequence.hpp"

#include "protocol/capture/capture_format.hpp"
#include "protocol/dds/command_dictionary.hpp"
#include "server/console/grading.hpp"

#include "protocol/icd/yaml_reader.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

namespace sta::console {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

// `at` names the file and key in errors.
json yaml_to_json(const YAML::Node& n, const YamlNode& at) {
  if (n.IsMap()) {
    json j = json::object();
    for (const auto& kv : n) {
      // A complex key (`? [a, b] : v`) names no parameter (found by fuzzing: it threw a bare
      // yaml-cpp bad conversion).
      if (!kv.first.IsScalar()) at.fail("expected parameter names as keys, got a list or map as a key");
      j[kv.first.as<std::string>()] = yaml_to_json(kv.second, at);
    }
    return j;
  }
  if (n.IsSequence()) {
    json j = json::array();
    for (const auto& v : n) j.push_back(yaml_to_json(v, at));
    return j;
  }
  if (n.IsNull()) return nullptr;
  const std::string s = n.Scalar();
  if (n.Tag() == "!") return s;  // quoted: a string
  if (s == "true" || s == "false") return s == "true";
  json num = json::parse(s, nullptr, false);
  if (!num.is_discarded() && num.is_number()) return num;
  return s;
}

ErrorBound parse_bound(const YamlNode& n) {
  reject_unknown_keys(n, {"translation_norm_mm", "rotation_norm_deg", "tube_rest_error_mm"});
  ErrorBound b;
  if (n.has("translation_norm_mm")) b.translation_norm_mm = n["translation_norm_mm"].as_positive();
  if (n.has("rotation_norm_deg")) b.rotation_norm_deg = n["rotation_norm_deg"].as_positive();
  if (n.has("tube_rest_error_mm")) b.tube_rest_error_mm = n["tube_rest_error_mm"].as_positive();
  return b;
}

Step parse_step(const YamlNode& n, const std::set<std::string>& earlier_background) {
  reject_unknown_keys(n, {"name", "command", "params", "timeout_s", "delay_s", "background", "await", "expect"});
  Step s;
  s.name = n["name"].as_string();
  if (n.has("command") == n.has("await")) n.fail("give either command or await");
  if (n.has("command")) {
    s.command = n["command"].as_string();
    if (dds::find_command(s.command) == nullptr)
      n["command"].fail("unknown command kind '" + s.command + "' (expected one of: " + dds::known_kinds() + ")");
  }
  if (n.has("await")) {
    s.await = n["await"].as_string();
    if (!earlier_background.count(s.await)) n["await"].fail("no earlier background step named '" + s.await + "'");
  }
  if (n.has("params")) {
    if (!s.await.empty()) n["params"].fail("an await step sends no command");
    if (!n["params"].raw().IsMap()) n["params"].fail("expected a map of command parameters");
    s.params = yaml_to_json(n["params"].raw(), n["params"]);
  }
  if (n.has("timeout_s")) s.timeout_s = n["timeout_s"].as_positive();
  if (n.has("delay_s")) s.delay_s = n["delay_s"].as_non_negative();
  if (n.has("background")) s.background = n["background"].as_bool();
  if (s.background && !s.await.empty()) n["background"].fail("an await step cannot run in the background");
  if (n.has("expect")) {
    // Only the ack of a background step is judged when it is sent: its await step checks the result.
    if (s.background) n["expect"].fail("a background step's result is checked by its await step: put expect there");
    const auto e = n["expect"];
    reject_unknown_keys(e, {"outcome", "error_contains", "result_status", "truth_error", "stages", "placement_error", "status_state",
                            "archive_captures"});
    if (e.has("outcome")) {
      s.expect.outcome = e["outcome"].as_string();
      static const std::set<std::string> ok = {"succeeded", "failed", "aborted", "rejected"};
      if (!ok.count(s.expect.outcome)) e["outcome"].fail("expected succeeded, failed, aborted or rejected");
    }
    if (e.has("error_contains")) s.expect.error_contains = e["error_contains"].as_string();
    if (e.has("result_status")) s.expect.result_status = e["result_status"].as_string();
    if (e.has("truth_error")) s.expect.truth_error = parse_bound(e["truth_error"]);
    if (e.has("placement_error")) s.expect.placement_error = parse_bound(e["placement_error"]);
    if (e.has("stages"))
      for (const auto& k : e["stages"].keys()) s.expect.stage_error[k] = parse_bound(e["stages"][k]);
    if (e.has("status_state")) {
      s.expect.status_state = e["status_state"].as_string();
      if (!dds::from_string<dds::ServerState>(s.expect.status_state)) {
        std::string names;
        for (const auto name : dds::EnumNames<dds::ServerState>::names) names += (names.empty() ? "" : ", ") + std::string(name);
        e["status_state"].fail("expected a server state (" + names + ")");
      }
    }
    if (e.has("archive_captures")) {
      s.expect.archive_captures = e["archive_captures"].as_int();
      if (*s.expect.archive_captures < 0) e["archive_captures"].fail("expected a count >= 0");
    }
  }
  // A step that expects the server to refuse it may carry what the server must refuse; any
  // other is checked against the dictionary now, so that a misspelt or missing parameter is
  // a load error naming the file and step, not a failure minutes into the run.
  if (!s.command.empty()) try {
      const auto& spec = *dds::find_command(s.command);
      if (s.expect.outcome == "rejected")
        dds::check_param_values(spec, s.params, {});
      else
        dds::check_params(spec, s.params, {});
    } catch (const dds::ParamError& e) {
      (n.has("params") ? n["params"] : n["command"]).fail(e.what());
    }
  return s;
}

std::vector<Step> parse_steps(const YamlNode& root, const std::string& key, std::set<std::string>& background) {
  std::vector<Step> out;
  if (!root.has(key)) return out;
  const auto list = root[key];
  std::set<std::string> names;
  for (size_t i = 0; i < list.size(); ++i) {
    auto s = parse_step(list.at(i), background);
    if (!names.insert(s.name).second) list.at(i)["name"].fail("duplicate step name '" + s.name + "'");
    if (s.background) background.insert(s.name);
    out.push_back(std::move(s));
  }
  return out;
}

// Every localization in a result: a localize result, or each stage of an approach.
std::vector<json> localizations(const json& result) {
  std::vector<json> out;
  if (!result.is_object()) return out;
  if (result.contains("stages"))
    for (const auto& s : result["stages"]) out.push_back(s);
  else if (result.contains("result") && result["result"].is_object() && result["result"].contains("format"))
    out.push_back(result);
  return out;
}

std::string check_bound(const std::string& what, const json& error, const ErrorBound& b) {
  std::string msg;
  if (b.translation_norm_mm && error.value("translation_norm_mm", 1e300) > *b.translation_norm_mm)
    msg += fmt::format("{}: translation error {:.3f} mm > {:.3f} mm; ", what, error.value("translation_norm_mm", 0.0),
                       *b.translation_norm_mm);
  if (b.rotation_norm_deg && error.value("rotation_norm_deg", 1e300) > *b.rotation_norm_deg)
    msg += fmt::format("{}: rotation error {:.3f} deg > {:.3f} deg; ", what, error.value("rotation_norm_deg", 0.0),
                       *b.rotation_norm_deg);
  if (b.tube_rest_error_mm && error.value("tube_rest_error_mm", 1e300) > *b.tube_rest_error_mm)
    msg += error.contains("tube_rest_error_mm")
               ? fmt::format("{}: tube rest error {:.3f} mm > {:.3f} mm; ", what, error.value("tube_rest_error_mm", 0.0),
                             *b.tube_rest_error_mm)
               : what + ": no tube rest point to grade; ";
  return msg;
}

// check_outcome, then the server's state after the step.
std::string evaluate(const Step& step, const Outcome& o, Client& client, StepReport& rep) {
  std::string msg = check_outcome(step, o, rep);
  if (o.timed_out || o.lost || o.expired) return msg;
  if (!step.expect.status_state.empty()) {
    // The state after the step: wait (bounded) for the server to report it.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    std::string state;
    do {
      if (auto st = client.latest_status(std::chrono::milliseconds(1500))) state = dds::to_string(st->state);
      if (state == step.expect.status_state) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    } while (std::chrono::steady_clock::now() < deadline);
    if (state != step.expect.status_state) msg += fmt::format("server state {} (expected {}); ", state, step.expect.status_state);
  }
  return msg;
}

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

}  // namespace

std::string check_outcome(const Step& step, const Outcome& o, StepReport& rep) {
  const json oj = o.to_json();
  std::string msg;
  if (o.timed_out) return fmt::format("no {} within {:g} s", o.ack ? "result" : "ack", step.timeout_s);
  const std::string outcome = oj.value("outcome", "");
  if (outcome != step.expect.outcome)
    msg += fmt::format("outcome {} (expected {}){}; ", outcome, step.expect.outcome,
                       oj.value("error", "").empty() ? "" : ": " + oj.value("error", ""));
  if (!step.expect.error_contains.empty() && oj.value("error", "").find(step.expect.error_contains) == std::string::npos)
    msg += fmt::format("error '{}' does not contain '{}'; ", oj.value("error", ""), step.expect.error_contains);
  const json result = oj.contains("result") ? oj["result"] : json();
  for (const auto& loc : localizations(result)) {
    const std::string vp = loc.value("viewpoint", "here");
    const std::string status = loc.contains("result") ? loc["result"].value("status", "?") : "?";
    if (!step.expect.result_status.empty() && status != step.expect.result_status)
      msg += fmt::format("{}: localization status {} (expected {}){}; ", vp, status, step.expect.result_status,
                         loc["result"].value("error", "").empty() ? "" : ": " + loc["result"].value("error", ""));
    json row = {{"step", step.name}, {"viewpoint", vp}, {"status", status}};
    // Graded here, against the simulator's true pose the server passes through.
    std::optional<json> e;
    try {
      e = truth_error(loc);
    } catch (const CaptureError& err) {
      msg += fmt::format("{}: cannot grade against truth: {}; ", vp, err.what());
      row["passed"] = false;
    }
    const bool bounded = step.expect.truth_error.translation_norm_mm || step.expect.truth_error.rotation_norm_deg ||
                         step.expect.truth_error.tube_rest_error_mm || step.expect.stage_error.count(vp);
    if (e) {
      row["error"] = *e;
      std::string bad = check_bound(vp, *e, step.expect.truth_error);
      if (auto it = step.expect.stage_error.find(vp); it != step.expect.stage_error.end()) bad += check_bound(vp, *e, it->second);
      row["passed"] = bad.empty();
      msg += bad;
    } else if (bounded && !row.contains("passed")) {
      msg += vp + ": no error against truth (needs the simulator's truth and an estimate); ";
      row["passed"] = false;
    }
    if (loc.contains("timing_ms")) row["timing_ms"] = loc["timing_ms"];
    rep.errors.push_back(row);
  }
  for (const auto& [vp, bound] : step.expect.stage_error) {
    bool found = false;
    for (const auto& loc : localizations(result)) found |= loc.value("viewpoint", "") == vp;
    if (!found) msg += vp + ": expected a localization at this viewpoint, none in the result; ";
  }
  if (const ErrorBound& b = step.expect.placement_error; b.translation_norm_mm || b.rotation_norm_deg) {
    // Graded here, from the simulator's truth the server passes through.
    const json truth = result.is_object() && result.contains("truth") ? result["truth"] : json();
    json row = {{"step", step.name}, {"viewpoint", "placement"}, {"status", outcome}};
    if (truth.is_object() && truth.contains("T_base_target_landed") && truth.contains("T_base_target_seat")) {
      try {
        row["error"] = pose_error_json(pose_from_json(truth["T_base_target_landed"], "truth.T_base_target_landed"),
                                       pose_from_json(truth["T_base_target_seat"], "truth.T_base_target_seat"));
        const std::string bad = check_bound("placement", row["error"], b);
        row["passed"] = bad.empty();
        msg += bad;
      } catch (const CaptureError& err) {
        msg += fmt::format("placement: cannot grade against truth: {}; ", err.what());
        row["passed"] = false;
      }
    } else {
      msg += "placement: no truth to grade against (needs the simulator's truth); ";
      row["passed"] = false;
    }
    rep.errors.push_back(row);
  }
  const std::string archive = oj.value("archive_path", "");
  std::stringstream ss(archive);
  std::string part;
  int captures = 0;
  while (std::getline(ss, part, ';'))
    if (!part.empty()) {
      ++captures;
      if (fs::exists(fs::path(part) / "overlay.png")) rep.overlays.push_back((fs::path(part) / "overlay.png").string());
    }
  if (step.expect.archive_captures && captures != *step.expect.archive_captures)
    msg += fmt::format("{} capture(s) archived (expected {}); ", captures, *step.expect.archive_captures);
  return msg;
}

Sequence load_sequence(const fs::path& file) {
  const auto root = YamlNode::load_file(file.string(), file.string());
  reject_unknown_keys(root, {"name", "description", "stop_on_failure", "setup", "steps", "teardown"});
  Sequence s;
  s.name = root["name"].as_string();
  if (root.has("description")) s.description = root["description"].as_string();
  if (root.has("stop_on_failure")) s.stop_on_failure = root["stop_on_failure"].as_bool();
  std::set<std::string> background;
  s.setup = parse_steps(root, "setup", background);
  s.steps = parse_steps(root, "steps", background);
  s.teardown = parse_steps(root, "teardown", background);
  if (s.steps.empty()) throw ConfigError(root.file(), "steps", "a sequence needs at least one step");
  return s;
}

bool SequenceReport::passed() const { return failures() == 0; }
int SequenceReport::failures() const {
  int n = 0;
  for (const auto& s : steps) n += (!s.passed && !s.skipped) ? 1 : 0;
  for (const auto& s : steps) n += (s.skipped && s.phase == "step") ? 1 : 0;  // a skipped step did not pass
  return n;
}

SequenceReport run_sequence(Client& client, const Sequence& seq, bool verbose) {
  SequenceReport report;
  report.name = seq.name;
  report.description = seq.description;
  const auto t0 = std::chrono::steady_clock::now();
  std::map<std::string, std::pair<std::string, const Step*>> background;  // name -> (command id, step)
  bool stopped = false;
  auto run_phase = [&](const std::string& phase, const std::vector<Step>& steps, bool honour_stop) {
    for (const auto& step : steps) {
      StepReport rep;
      rep.phase = phase;
      rep.name = step.name;
      rep.command = step.command.empty() ? "await " + step.await : step.command;
      if (stopped && honour_stop) {
        rep.skipped = true;
        rep.message = "skipped: an earlier step failed (stop_on_failure)";
        report.steps.push_back(rep);
        continue;
      }
      if (step.delay_s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(step.delay_s));
      const auto ts = std::chrono::steady_clock::now();
      const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(step.timeout_s * 1000));
      Outcome o;
      const Step* judged = &step;
      if (!step.await.empty()) {
        const auto& [id, bg_step] = background.at(step.await);
        rep.command_id = id;
        o = client.await(id, timeout, true);
        judged = &step;
      } else {
        rep.command_id = client.send(step.command, step.params);
        o = client.await(rep.command_id, timeout, !step.background);
        if (step.background) background[step.name] = {rep.command_id, &step};
      }
      rep.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
      rep.outcome = o.to_json();
      if (step.background) {
        // Only the ack is judged now; the await step judges the result.
        rep.message = o.ack ? (o.ack->accepted ? "" : "rejected: " + o.ack->reason) : "no ack";
      } else {
        rep.message = evaluate(*judged, o, client, rep);
      }
      rep.passed = rep.message.empty();
      if (verbose)
        fmt::print(stderr, "[{}] {} {} ({}): {} in {:.2f} s{}\n", phase, rep.passed ? "PASS" : "FAIL", step.name, rep.command,
                   rep.outcome.is_object() ? rep.outcome.value("outcome", "?") : "no outcome", rep.elapsed_s, rep.passed ? "" : " - " + rep.message);
      if (!rep.passed && seq.stop_on_failure) stopped = true;
      report.steps.push_back(rep);
    }
  };
  run_phase("setup", seq.setup, true);
  run_phase("step", seq.steps, true);
  run_phase("teardown", seq.teardown, false);  // teardown always runs
  report.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

void write_junit(const SequenceReport& r, const fs::path& file) {
  std::ostringstream o;
  int failures = 0, skipped = 0;
  for (const auto& s : r.steps) {
    failures += (!s.passed && !s.skipped) ? 1 : 0;
    skipped += s.skipped ? 1 : 0;
  }
  o << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
    << fmt::format("<testsuites name=\"{}\" tests=\"{}\" failures=\"{}\" skipped=\"{}\" time=\"{:.3f}\">\n", xml_escape(r.name),
                   r.steps.size(), failures, skipped, r.elapsed_s)
    << fmt::format("  <testsuite name=\"{}\" tests=\"{}\" failures=\"{}\" skipped=\"{}\" time=\"{:.3f}\">\n", xml_escape(r.name),
                   r.steps.size(), failures, skipped, r.elapsed_s);
  for (const auto& s : r.steps) {
    o << fmt::format("    <testcase classname=\"{}.{}\" name=\"{}\" time=\"{:.3f}\">", xml_escape(r.name), s.phase,
                     xml_escape(s.name), s.elapsed_s);
    if (s.skipped) o << "<skipped message=\"" << xml_escape(s.message) << "\"/>";
    else if (!s.passed)
      o << "<failure message=\"" << xml_escape(s.message) << "\">" << xml_escape(s.outcome.dump(2, ' ', false, kReplaceInvalidUtf8)) << "</failure>";
    o << "<system-out>" << xml_escape(fmt::format("command {} id {}", s.command, s.command_id)) << "</system-out></testcase>\n";
  }
  o << "  </testsuite>\n</testsuites>\n";
  fs::create_directories(file.parent_path().empty() ? fs::path(".") : file.parent_path());
  std::ofstream(file) << o.str();
}

json report_json(const SequenceReport& r, const std::string& report_dir, const std::string& junit_file) {
  json steps = json::array();
  for (const auto& s : r.steps)
    steps.push_back({{"phase", s.phase}, {"name", s.name}, {"passed", s.passed}, {"skipped", s.skipped},
                     {"message", s.message}, {"elapsed_s", s.elapsed_s}, {"outcome", s.outcome}, {"errors", s.errors}});
  return {{"sequence", r.name}, {"passed", r.passed()}, {"failures", r.failures()},
          {"steps", steps},     {"report", report_dir},  {"junit", junit_file}};
}

std::string error_table_text(const SequenceReport& r) {
  std::string t = fmt::format("{:<14} {:<13} {:<7} {:>9} {:>9} {:>9} {:>9}   {:>8} {:>8} {:>8} {:>8}\n", "step", "viewpoint",
                              "status", "dX mm", "dY mm", "dZ mm", "|dT| mm", "rX deg", "rY deg", "rZ deg", "|R| deg");
  for (const auto& s : r.steps)
    for (const auto& row : s.errors) {
      if (!row.contains("error")) {
        t += fmt::format("{:<14} {:<13} {:<7} (no truth error)\n", row.value("step", ""), row.value("viewpoint", ""),
                         row.value("status", ""));
        continue;
      }
      const auto& e = row["error"];
      t += fmt::format("{:<14} {:<13} {:<7} {:>9.3f} {:>9.3f} {:>9.3f} {:>9.3f}   {:>8.3f} {:>8.3f} {:>8.3f} {:>8.3f}\n",
                       row.value("step", ""), row.value("viewpoint", ""), row.value("status", ""),
                       e["translation_mm"][0].get<double>(), e["translation_mm"][1].get<double>(),
                       e["translation_mm"][2].get<double>(), e.value("translation_norm_mm", 0.0),
                       e["rotation_deg"][0].get<double>(), e["rotation_deg"][1].get<double>(),
                       e["rotation_deg"][2].get<double>(), e.value("rotation_norm_deg", 0.0));
    }
  return t;
}

void write_html(const SequenceReport& r, const fs::path& dir) {
  fs::create_directories(dir / "overlays");
  std::ostringstream o;
  o << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" << xml_escape(r.name) << "</title>\n"
    << "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
       "td,th{border:1px solid #999;padding:4px 8px;text-align:right}td.l,th.l{text-align:left}"
       ".pass{background:#dfd}.fail{background:#fdd}.skip{background:#eee}img{max-width:480px;margin:4px}</style>"
       "</head><body>\n"
    << "<h1>" << xml_escape(r.name) << ": " << (r.passed() ? "PASSED" : "FAILED") << "</h1>\n<p>"
    << xml_escape(r.description) << "</p>\n"
    << fmt::format("<p>{} step(s), {} failure(s), {:.1f} s</p>\n", r.steps.size(), r.failures(), r.elapsed_s)
    << "<h2>Steps</h2>\n<table><tr><th class=l>phase</th><th class=l>step</th><th class=l>command</th>"
       "<th class=l>outcome</th><th>time [s]</th><th class=l>message</th></tr>\n";
  for (const auto& s : r.steps) {
    const char* cls = s.skipped ? "skip" : (s.passed ? "pass" : "fail");
    o << "<tr class=" << cls << "><td class=l>" << s.phase << "</td><td class=l>" << xml_escape(s.name) << "</td><td class=l>"
      << xml_escape(s.command) << "</td><td class=l>" << xml_escape(s.outcome.is_object() ? s.outcome.value("outcome", "?") : (s.skipped ? "skipped" : "?"))
      << "</td><td>" << fmt::format("{:.2f}", s.elapsed_s) << "</td><td class=l>"
      << xml_escape(s.message.empty() ? (s.passed ? "as expected" : "") : s.message) << "</td></tr>\n";
  }
  o << "</table>\n<h2>Errors against simulation truth</h2>\n"
    << "<table><tr><th class=l>step</th><th class=l>viewpoint</th><th class=l>status</th><th>dX mm</th><th>dY mm</th>"
       "<th>dZ mm</th><th>|dT| mm</th><th>rX deg</th><th>rY deg</th><th>rZ deg</th><th>|R| deg</th>"
       "<th>acq ms</th><th>loc ms</th></tr>\n";
  for (const auto& s : r.steps)
    for (const auto& row : s.errors) {
      const bool pass = row.value("passed", true);
      o << "<tr class=" << (pass ? "pass" : "fail") << "><td class=l>" << xml_escape(row.value("step", "")) << "</td><td class=l>"
        << xml_escape(row.value("viewpoint", "")) << "</td><td class=l>" << xml_escape(row.value("status", "")) << "</td>";
      if (row.contains("error")) {
        const auto& e = row["error"];
        for (int i = 0; i < 3; ++i) o << fmt::format("<td>{:.3f}</td>", e["translation_mm"][static_cast<size_t>(i)].get<double>());
        o << fmt::format("<td>{:.3f}</td>", e.value("translation_norm_mm", 0.0));
        for (int i = 0; i < 3; ++i) o << fmt::format("<td>{:.3f}</td>", e["rotation_deg"][static_cast<size_t>(i)].get<double>());
        o << fmt::format("<td>{:.3f}</td>", e.value("rotation_norm_deg", 0.0));
      } else {
        o << "<td colspan=8>no truth</td>";
      }
      const auto tm = row.value("timing_ms", json::object());
      o << fmt::format("<td>{:.0f}</td><td>{:.0f}</td></tr>\n", tm.value("acquisition", 0.0), tm.value("localization", 0.0));
    }
  o << "</table>\n<h2>Overlays</h2>\n<p>green: estimate; red: simulation truth (static bolts)</p>\n";
  int n = 0;
  for (const auto& s : r.steps)
    for (const auto& ov : s.overlays) {
      const auto name = fmt::format("overlays/{:02d}-{}.png", n++, fs::path(ov).parent_path().filename().string());
      std::error_code ec;
      fs::copy_file(ov, dir / name, fs::copy_options::overwrite_existing, ec);
      if (!ec)
        o << "<figure style=\"display:inline-block\"><img src=\"" << name << "\"><figcaption>" << xml_escape(s.name) << ": "
          << xml_escape(fs::path(ov).parent_path().filename().string()) << "</figcaption></figure>\n";
    }
  o << "</body></html>\n";
  std::ofstream(dir / "index.html") << o.str();
}

}  // namespace sta::console
