// Acceptance sequences (sequences/*.yaml): setup, steps and teardown of commands with
// expectations, run against a live server; the outcome goes to JUnit XML and an HTML report.
#pragma once

#include "server/console/client.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sta::console {

struct ErrorBound {
  std::optional<double> translation_norm_mm, rotation_norm_deg;
  std::optional<double> tube_rest_error_mm;  // workbench: the tube rest point (truth_error)
};

struct Expectation {
  std::string outcome = "succeeded";  // succeeded | failed | aborted | rejected
  std::string error_contains;          // in the error or rejection reason
  std::string result_status;           // sta-result status of a localization ("ok")
  ErrorBound truth_error;              // every localization of the step, against simulation truth
  std::map<std::string, ErrorBound> stage_error;  // per approach viewpoint
  ErrorBound placement_error;          // pick_place: where the target landed against its seat (truth)
  std::string status_state;            // the server's Status.state after the step
  std::optional<int> archive_captures; // number of capture folders the command wrote
};

struct Step {
  std::string name;
  std::string command;  // command kind; empty for an await step
  nlohmann::json params = nlohmann::json::object();
  double timeout_s = 60.0;
  double delay_s = 0.0;      // wait before sending
  bool background = false;   // send, check the ack, collect the result in a later `await` step
  std::string await;         // name of a background step whose result this step checks
  Expectation expect;
};

struct Sequence {
  std::string name, description;
  bool stop_on_failure = true;
  std::vector<Step> setup, steps, teardown;
};

// Throws ConfigError naming the file and key.
Sequence load_sequence(const std::filesystem::path& file);

struct StepReport {
  std::string phase;  // setup | step | teardown
  std::string name, command, command_id;
  bool passed = false;
  bool skipped = false;
  std::string message;  // what failed
  double elapsed_s = 0.0;
  nlohmann::json outcome;  // Outcome::to_json()
  std::vector<std::string> overlays;  // overlay.png of every capture written
  nlohmann::json errors = nlohmann::json::array();  // error table rows
};

struct SequenceReport {
  std::string name, description;
  std::vector<StepReport> steps;
  double elapsed_s = 0.0;
  [[nodiscard]] bool passed() const;
  [[nodiscard]] int failures() const;
};

// Judges one outcome against the step's expectation: outcome, error text, localization status,
// truth-error bounds, archived capture count. Fills rep.errors (the error table rows) and
// rep.overlays; returns what failed ("" when all held). The server state after the step
// (expect.status_state) needs the server and is checked by run_sequence.
std::string check_outcome(const Step& step, const Outcome& outcome, StepReport& rep);

SequenceReport run_sequence(Client& client, const Sequence& seq, bool verbose);
void write_junit(const SequenceReport& r, const std::filesystem::path& file);
// Copies the overlays next to the report and writes index.html there.
void write_html(const SequenceReport& r, const std::filesystem::path& dir);
// What `sta-console --json run` prints: verdict, failure count, every step, where the reports are.
nlohmann::json report_json(const SequenceReport& r, const std::string& report_dir, const std::string& junit_file);
// The error table as text (far / intermediate / close errors against truth).
std::string error_table_text(const SequenceReport& r);

}  // namespace sta::console
