// A headless Chromium driven over the DevTools protocol, for the tests of the web console's
// page in a real browser. The protocol goes over --remote-debugging-pipe (fd 3: commands in,
// fd 4: answers and events out, each message JSON ended by a NUL), so no websocket is needed.
// The browser runs in its own process group, which the destructor kills (and which dies with
// the test binary: PR_SET_PDEATHSIG), and its profile is a fresh folder removed with it.
#pragma once

#include <sys/types.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace sta::test {

class Chromium {
 public:
  // The browser to run: $STA_CHROMIUM, else the first of chromium, chromium-browser,
  // google-chrome on PATH; nullopt when there is none (the test is then skipped).
  static std::optional<std::string> find();

  // Starts `binary` headless with a blank page attached (throws naming what failed). Its
  // profile is a new folder in `dir` (a test's scratch folder: a killed test's is wiped by the
  // next run) and its output goes to dir/chromium.log.
  Chromium(const std::string& binary, const std::filesystem::path& dir);
  ~Chromium();
  Chromium(const Chromium&) = delete;
  Chromium& operator=(const Chromium&) = delete;

  // One protocol command on the page (or the browser, `browser` true): its result; throws on
  // a protocol error or no answer within `timeout`.
  nlohmann::json call(const std::string& method, const nlohmann::json& params = nlohmann::json::object(),
                      bool browser = false, std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // Evaluates a JavaScript expression in the page (promises awaited): its value by JSON, or
  // null when it threw (the exception is kept in exceptions()).
  nlohmann::json eval(const std::string& expression);
  void navigate(const std::string& url);
  // The page's console.* calls and uncaught exceptions so far, one line each (for messages).
  [[nodiscard]] const std::vector<std::string>& log() const { return log_; }
  [[nodiscard]] std::string log_text() const;
  [[nodiscard]] pid_t pid() const { return pid_; }

 private:
  void write_message(const nlohmann::json& j);
  // Reads until the answer to `id` arrives, recording the events in between.
  nlohmann::json read_answer(int id, std::chrono::milliseconds timeout);
  void note_event(const nlohmann::json& j);
  void stop();

  pid_t pid_ = -1;
  int to_browser_ = -1, from_browser_ = -1;
  std::filesystem::path profile_;
  std::string buffer_, session_;
  int next_id_ = 0;
  std::vector<std::string> log_;
};

}  // namespace sta::test
