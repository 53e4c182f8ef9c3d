// `sta-console`: the operator's and the scripts' console to sta-egsed.
//   sta-console send KIND [--key value ...] [--params JSON] [--id ID] [--timeout S] [--no-wait]
//   sta-console status | watch [--duration S] [--telemetry] | result ID | run SEQUENCE.yaml
//   sta-console kinds [--json | --markdown]   (the command dictionary; no server needed)
// Global: --domain N (or STA_DDS_DOMAIN, 0-232), --dds-config FILE (or STA_DDS_CONFIG),
// --server ID (or STA_SERVER_ID: the server commands are for), --role R (or STA_DDS_ROLE: the
// DDS Security role of this console's identity, docs/protocol.md "Security"), --json.
// Exit codes (server/console/client.hpp): 0 succeeded, 1 failed, 2 usage, 3 rejected,
// 4 aborted, 5 timeout / no server, 6 DDS error, 7 lost with the server (its heartbeat
// stopped), 130 interrupted (SIGINT / SIGTERM) while waiting.
#include "protocol/dds/command_dictionary.hpp"
#include "server/console/client.hpp"
#include "server/console/sequence.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <csignal>
#include <cstdlib>
#include <thread>

namespace sta {

namespace {

using json = nlohmann::json;
using namespace std::chrono_literals;
using console::ExitCode;

std::atomic<bool> g_interrupted{false};
extern "C" void on_interrupt(int) { g_interrupted.store(true); }

std::chrono::milliseconds seconds(double s) { return std::chrono::milliseconds(static_cast<int64_t>(s * 1000)); }

void print_outcome(const console::Outcome& o, bool as_json) {
  const json j = o.to_json();
  if (as_json) {
    fmt::print("{}\n", j.dump(-1, ' ', false, console::kReplaceInvalidUtf8));
    return;
  }
  if (o.interrupted) {
    fmt::print("{}: interrupted while waiting; the command may still run (`sta-console result {}` collects it)\n",
               o.command_id, o.command_id);
    return;
  }
  if (o.lost) {
    fmt::print("{}: {}\n", o.command_id, *o.lost);
    return;
  }
  if (o.expired) {
    fmt::print("{}: {}\n", o.command_id, *o.expired);
    return;
  }
  if (o.timed_out && !o.ack) {
    fmt::print("{}: no acknowledgement (timeout)\n", o.command_id);
    return;
  }
  if (!o.ack->accepted) {
    fmt::print("{}: REJECTED: {}\n", o.command_id, o.ack->reason);
    return;
  }
  if (!o.result) {
    fmt::print("{}: accepted (queue position {}){}\n", o.command_id, o.ack->queue_position,
               o.timed_out ? ", no result before the timeout" : "");
    return;
  }
  fmt::print("{}: {} {}{} in {:.2f} s{}\n", o.command_id, o.result->kind, dds::to_string(o.result->outcome),
             o.result->error.empty() ? "" : " (" + o.result->error + ")", j.value("server_s", 0.0),
             o.result->duplicate ? " [answered from the record: duplicate id]" : "");
  const json r = j.value("result", json());
  if (!r.is_null()) fmt::print("{}\n", r.dump(2, ' ', false, console::kReplaceInvalidUtf8));
  if (!o.result->archive_path.empty()) fmt::print("archive: {}\n", o.result->archive_path);
}

}  // namespace

int console_tool_main(int argc, char** argv) {
  CLI::App app{"STA EGSE console: commands, live status and acceptance sequences over DDS"};
  app.require_subcommand(1);
  std::string domain_text = std::getenv("STA_DDS_DOMAIN") ? std::getenv("STA_DDS_DOMAIN") : "0";
  std::string server_id = std::getenv("STA_SERVER_ID") ? std::getenv("STA_SERVER_ID") : "";
  std::string dds_config = std::getenv("STA_DDS_CONFIG") ? std::getenv("STA_DDS_CONFIG") : STA_DEFAULT_DDS_CONFIG;
  std::string role_text = std::getenv("STA_DDS_ROLE") ? std::getenv("STA_DDS_ROLE") : "";
  bool as_json = false;
  double wait_server_s = 10.0;
  app.add_option("--domain", domain_text, "DDS domain id 0-232 (STA_DDS_DOMAIN)")->capture_default_str();
  app.add_option("--server", server_id, "the server_id commands are for (STA_SERVER_ID; default: the only server)");
  app.add_option("--dds-config", dds_config, "Cyclone DDS configuration (STA_DDS_CONFIG)")->capture_default_str();
  app.add_option("--role", role_text,
                 "operator | sequencer | observer: the role of this console's DDS Security identity (STA_DDS_ROLE; "
                 "commands go out in the role's partition)");
  app.add_flag("--json", as_json, "machine-readable output, one JSON object per line");
  app.add_option("--wait-server", wait_server_s, "seconds to wait for a server")->capture_default_str();

  auto* send = app.add_subcommand("send", "send a command and wait for its result");
  std::string kind, params_text, id;
  double timeout_s = 120.0;
  bool no_wait = false;
  send->add_option("kind", kind, "command kind: " + dds::known_kinds() + " (`kinds` prints them)")->required();
  send->add_option("--params", params_text, "parameters as one JSON object");
  send->add_option("--id", id, "command id (default: unique per console)");
  send->add_option("--timeout", timeout_s, "seconds to wait for the result")->capture_default_str();
  send->add_flag("--no-wait", no_wait, "return after the acknowledgement");
  send->allow_extras();
  send->footer("Parameters are --key value (JSON values) or --params JSON. The kinds:\n\n" + dds::dictionary_text());

  auto* kinds = app.add_subcommand("kinds", "print the command dictionary: kinds, parameters, busy policies");
  bool kinds_json = false, kinds_markdown = false;
  kinds->add_flag("--json", kinds_json, "as JSON (sta-command-dictionary/1), for programs and web consoles");
  kinds->add_flag("--markdown", kinds_markdown, "as the command table of docs/protocol.md");

  auto* status = app.add_subcommand("status", "print the server's current status");
  auto* watch = app.add_subcommand("watch", "print status, progress, events and results live");
  double duration_s = 0;
  bool telemetry = false;
  watch->add_option("--duration", duration_s, "stop after this many seconds (0 = until interrupted)");
  watch->add_flag("--telemetry", telemetry, "also print telemetry");
  bool localizations = true;
  watch->add_flag("!--no-localizations", localizations, "do not print the typed Localization samples");
  auto* result = app.add_subcommand("result", "collect the answer of a command sent earlier (from the history)");
  std::string result_id;
  result->add_option("id", result_id, "command id")->required();
  auto* run = app.add_subcommand("run", "run an acceptance sequence; writes JUnit XML and an HTML report");
  std::string sequence_file, junit_file, report_dir = "sta-report";
  run->add_option("sequence", sequence_file, "sequence YAML")->required()->check(CLI::ExistingFile);
  run->add_option("--junit", junit_file, "JUnit XML file (default REPORT_DIR/junit.xml)");
  run->add_option("--report", report_dir, "report folder (index.html, overlays)")->capture_default_str();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : ExitCode::kUsage;
  }

  if (*kinds) {
    if (kinds_json && kinds_markdown) {
      fmt::print(stderr, "sta-console kinds: give --json or --markdown, not both\n");
      return ExitCode::kUsage;
    }
    if (kinds_json || (as_json && !kinds_markdown))
      fmt::print("{}\n", dds::dictionary_json().dump(2));
    else
      fmt::print("{}", kinds_markdown ? dds::dictionary_markdown() : dds::dictionary_text());
    return ExitCode::kSucceeded;
  }

  // Checked here, not by CLI11: STA_DDS_DOMAIN goes through the same rule as --domain.
  const auto parsed_domain = console::parse_domain_id(domain_text);
  if (!parsed_domain) {
    fmt::print(stderr, "sta-console: --domain / STA_DDS_DOMAIN: '{}' is not a DDS domain id (an integer 0-232)\n", domain_text);
    return ExitCode::kUsage;
  }
  const uint32_t domain = *parsed_domain;
  std::optional<dds::Role> role;
  if (!role_text.empty()) {
    role = dds::parse_role(role_text);
    if (!role) {
      fmt::print(stderr, "sta-console: --role / STA_DDS_ROLE: '{}' is not a role (operator, sequencer, observer)\n", role_text);
      return ExitCode::kUsage;
    }
  }
  std::signal(SIGINT, on_interrupt);
  std::signal(SIGTERM, on_interrupt);
  try {
    if (*run) {
      console::Sequence seq;
      try {
        seq = console::load_sequence(sequence_file);
      } catch (const std::exception& e) {
        fmt::print(stderr, "sta-console: {}\n", e.what());
        return ExitCode::kUsage;
      }
      console::Client client(domain, dds_config, server_id, role);
      if (const auto why = client.cannot_command()) {
        fmt::print(stderr, "sta-console run: {}\n", *why);
        return ExitCode::kUsage;
      }
      if (!client.wait_for_server(seconds(wait_server_s))) {
        fmt::print(stderr, "sta-console: no server on DDS domain {} within {} s\n", domain, wait_server_s);
        return ExitCode::kTimeout;
      }
      const auto report = console::run_sequence(client, seq, !as_json);
      if (junit_file.empty()) junit_file = (std::filesystem::path(report_dir) / "junit.xml").string();
      console::write_junit(report, junit_file);
      console::write_html(report, report_dir);
      if (as_json) {
        fmt::print("{}\n", console::report_json(report, report_dir, junit_file).dump(-1, ' ', false, console::kReplaceInvalidUtf8));
      } else {
        fmt::print("\n{}\n{}", report.name, console::error_table_text(report));
        fmt::print("\nsequence {}: {} ({} failure(s), {:.1f} s)\nreport: {}/index.html\njunit: {}\n", report.name,
                   report.passed() ? "PASSED" : "FAILED", report.failures(), report.elapsed_s, report_dir, junit_file);
      }
      return report.passed() ? ExitCode::kSucceeded : ExitCode::kFailed;
    }

    console::Client client(domain, dds_config, server_id, role);
    if (*send) {
      if (const auto why = client.cannot_command()) {
        fmt::print(stderr, "sta-console send: {}\n", *why);
        return ExitCode::kUsage;
      }
      std::string err;
      json params = console::params_from_extras(send->remaining(), err);
      if (!err.empty()) {
        fmt::print(stderr, "sta-console send: {}\n", err);
        return ExitCode::kUsage;
      }
      if (!params_text.empty()) {
        json p = json::parse(params_text, nullptr, false);
        if (p.is_discarded() || !p.is_object()) {
          fmt::print(stderr, "sta-console send: --params: expected a JSON object\n");
          return ExitCode::kUsage;
        }
        p.update(params);
        params = p;
      }
      if (!client.wait_for_server(seconds(wait_server_s))) {
        fmt::print(stderr, "sta-console: no server on DDS domain {} within {} s\n", domain, wait_server_s);
        return ExitCode::kTimeout;
      }
      const auto cid = client.send(kind, params, id);
      if (!as_json) fmt::print(stderr, "sent {} as {}\n", kind, cid);
      const auto o = client.await(cid, seconds(timeout_s), !no_wait, &g_interrupted);
      print_outcome(o, as_json);
      return o.exit_code();
    }
    if (*result) {
      const auto o = client.await(result_id, seconds(wait_server_s), true, &g_interrupted);
      print_outcome(o, as_json);
      return o.exit_code();
    }
    if (*status) {
      const auto st = client.latest_status(seconds(wait_server_s));
      if (!st) {
        fmt::print(stderr, "sta-console: no status from a server on DDS domain {} within {} s\n", domain, wait_server_s);
        return ExitCode::kTimeout;
      }
      const json j = console::status_json(*st);
      fmt::print("{}\n", as_json ? j.dump(-1, ' ', false, console::kReplaceInvalidUtf8) : j.dump(2, ' ', false, console::kReplaceInvalidUtf8));
      return ExitCode::kSucceeded;
    }
    if (*watch) {
      dds::Reader<dds::Status> st(client.participant());
      dds::Reader<dds::Progress> pr(client.participant());
      dds::Reader<dds::Event> ev(client.participant());
      dds::Reader<dds::CommandResult> rs(client.participant());
      dds::Reader<dds::Telemetry> tl(client.participant());
      dds::Reader<dds::Localization> lo(client.participant());
      dds::WaitSet ws(client.participant());
      ws.attach(st.condition(), 1);
      ws.attach(pr.condition(), 2);
      ws.attach(ev.condition(), 3);
      ws.attach(rs.condition(), 4);
      if (telemetry) ws.attach(tl.condition(), 5);
      if (localizations) ws.attach(lo.condition(), 6);
      const auto end = std::chrono::steady_clock::now() + seconds(duration_s);
      while (!g_interrupted.load() && (duration_s <= 0 || std::chrono::steady_clock::now() < end)) {
        ws.wait(200ms);
        for (const auto& s : st.take())
          fmt::print("{}\n", as_json ? json({{"topic", "status"}, {"state", dds::to_string(s.state)}, {"active", s.active_command},
                                             {"queued", s.queued_commands}, {"seq", s.heartbeat_seq},
                                             {"arm", dds::to_string(s.arm_state)}})
                                           .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                     : fmt::format("status  {} {} active={} queued={} arm={} hb={}", s.server_id, dds::to_string(s.state),
                                                   s.active_command, s.queued_commands.size(), dds::to_string(s.arm_state),
                                                   s.heartbeat_seq));
        for (const auto& p : pr.take())
          fmt::print("{}\n", as_json ? json({{"topic", "progress"}, {"command_id", p.command_id}, {"stage", p.stage},
                                             {"fraction", p.fraction}, {"message", p.message}})
                                           .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                     : fmt::format("progress {} {} {:5.1f}% {}", p.command_id, p.stage, p.fraction * 100,
                                                   p.message));
        for (const auto& e : ev.take())
          fmt::print("{}\n", as_json ? json({{"topic", "event"}, {"severity", e.severity}, {"source", e.source}, {"text", e.text}})
                                           .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                     : fmt::format("event   [{}] {}: {}", e.severity, e.source, e.text));
        for (const auto& r : rs.take())
          fmt::print("{}\n", as_json ? json({{"topic", "result"}, {"command_id", r.command_id}, {"kind", r.kind},
                                             {"outcome", dds::to_string(r.outcome)}, {"error", r.error}})
                                           .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                     : fmt::format("result  {} {} {} {}", r.command_id, r.kind, dds::to_string(r.outcome), r.error));
        if (localizations)
          for (const auto& l : lo.take())
            fmt::print("{}\n", as_json ? json({{"topic", "localization"}, {"command_id", l.command_id}, {"target", l.target},
                                               {"viewpoint", l.viewpoint}, {"status", dds::to_string(l.localization_status)},
                                               {"pose_valid", l.pose_valid}, {"T_cam_target", l.T_cam_target},
                                               {"T_base_target", l.T_base_target}, {"covariance", l.covariance},
                                               {"crb_ratio", l.crb_ratio}, {"capture", l.capture_path}})
                                             .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                       : fmt::format("locate  {} {}/{} {} T_base_target=({:.5f}, {:.5f}, {:.5f}) crb_ratio={:.2f} {}",
                                                     l.command_id, l.target, l.viewpoint, dds::to_string(l.localization_status),
                                                     l.T_base_target[3], l.T_base_target[7], l.T_base_target[11], l.crb_ratio,
                                                     l.capture_path));
        if (telemetry)
          for (const auto& t : tl.take())
            fmt::print("{}\n", as_json ? json({{"topic", "telemetry"}, {"seq", t.seq}, {"arm_state", dds::to_string(t.arm_state)},
                                               {"x", t.T_base_flange[3]}, {"y", t.T_base_flange[7]}, {"z", t.T_base_flange[11]}})
                                             .dump(-1, ' ', false, console::kReplaceInvalidUtf8)
                                       : fmt::format("telem   {} arm={} flange=({:.4f}, {:.4f}, {:.4f})", t.seq, dds::to_string(t.arm_state),
                                                     t.T_base_flange[3], t.T_base_flange[7], t.T_base_flange[11]));
        std::fflush(stdout);
      }
      return ExitCode::kSucceeded;
    }
  } catch (const dds::DdsError& e) {
    fmt::print(stderr, "sta-console: DDS: {}\n", e.what());
    return ExitCode::kDdsError;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta-console: {}\n", e.what());
    return ExitCode::kFailed;
  }
  return ExitCode::kUsage;
}

}  // namespace sta
