#include "tests/server/console/web/page/chromium.hpp"
#include "tests/support/wait.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <system_error>

namespace sta::test {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

std::optional<std::string> Chromium::find() {
  if (const char* env = std::getenv("STA_CHROMIUM"); env && *env)
    return ::access(env, X_OK) == 0 ? std::optional<std::string>(env) : std::nullopt;
  const char* path = std::getenv("PATH");
  std::istringstream dirs(path ? path : "/usr/bin:/bin");
  for (std::string dir; std::getline(dirs, dir, ':');)
    for (const char* name : {"chromium", "chromium-browser", "google-chrome"}) {
      const std::string f = dir + "/" + name;
      if (!dir.empty() && ::access(f.c_str(), X_OK) == 0) return f;
    }
  return std::nullopt;
}

Chromium::Chromium(const std::string& binary, const std::filesystem::path& dir) {
  const std::string log_file = (dir / "chromium.log").string();
  std::string tmpl = (dir / "chromium-profile-XXXXXX").string();
  if (!::mkdtemp(tmpl.data())) throw std::system_error(errno, std::generic_category(), "mkdtemp " + tmpl);
  profile_ = tmpl;
  ::signal(SIGPIPE, SIG_IGN);  // a browser that died makes a write fail (EPIPE), not kill the test
  int in[2], out[2];  // in: we write commands; out: the browser writes answers
  if (::pipe2(in, O_CLOEXEC) != 0 || ::pipe2(out, O_CLOEXEC) != 0)
    throw std::system_error(errno, std::generic_category(), "pipe2");
  std::vector<std::string> args = {binary,
                                    "--headless",
                                    "--remote-debugging-pipe",
                                    "--user-data-dir=" + profile_.string(),
                                    "--no-first-run",
                                    "--no-default-browser-check",
                                    "--disable-gpu",
                                    "--disable-extensions",
                                    "--disable-background-networking",
                                    "--disable-component-update",
                                    "--disable-quic",
                                    "--disable-dev-shm-usage",  // a container's small /dev/shm
                                    "--disable-sync",
                                    "--mute-audio",
                                    "--window-size=1400,1000",
                                    "about:blank"};
  if (::geteuid() == 0) args.insert(args.begin() + 1, "--no-sandbox");  // Chromium refuses root otherwise
  pid_ = ::fork();
  if (pid_ < 0) throw std::system_error(errno, std::generic_category(), "fork");
  if (pid_ == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // a test binary killed on its timeout leaves no browser
    ::setpgid(0, 0);                      // its renderers join this group: the destructor kills it whole
    // Copies above 4 first: a pipe end may itself be fd 3 or 4.
    const int cmd = ::fcntl(in[0], F_DUPFD, 10), ans = ::fcntl(out[1], F_DUPFD, 10);
    ::dup2(cmd, 3);
    ::dup2(ans, 4);
    const int log_fd = ::open(log_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int null_fd = ::open("/dev/null", O_RDONLY);
    ::dup2(null_fd, 0);
    ::dup2(log_fd, 1);
    ::dup2(log_fd, 2);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(binary.c_str(), argv.data());
    _exit(127);
  }
  ::setpgid(pid_, pid_);  // also here: no window where a kill of the group misses it
  ::close(in[0]);
  ::close(out[1]);
  to_browser_ = in[1];
  from_browser_ = out[0];
  try {
    // The tab the browser opened (about:blank), attached with one session for all commands.
    std::string target;
    for (const auto& t : call("Target.getTargets", json::object(), true)["targetInfos"])
      if (t.value("type", "") == "page") target = t.value("targetId", "");
    if (target.empty()) target = call("Target.createTarget", {{"url", "about:blank"}}, true)["targetId"];
    session_ = call("Target.attachToTarget", {{"targetId", target}, {"flatten", true}}, true)["sessionId"];
    call("Runtime.enable");
    call("Page.enable");
  } catch (...) {
    stop();
    throw;
  }
}

Chromium::~Chromium() { stop(); }

void Chromium::stop() {
  if (pid_ > 0) {
    // Closing the pipe asks the browser to quit; the group kill ends whatever it left.
    ::close(to_browser_);
    int status = 0;
    const bool reaped = wait_until([&] { return ::waitpid(pid_, &status, WNOHANG) == pid_; }, std::chrono::seconds(5),
                                   std::chrono::milliseconds(20));
    ::killpg(pid_, SIGKILL);
    if (!reaped) ::waitpid(pid_, &status, 0);
    ::close(from_browser_);
    pid_ = -1;
  }
  std::error_code ec;
  if (!profile_.empty()) std::filesystem::remove_all(profile_, ec);
}

void Chromium::write_message(const json& j) {
  const std::string text = j.dump() + '\0';
  for (size_t done = 0; done < text.size();) {
    const ssize_t n = ::write(to_browser_, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error("chromium: the DevTools pipe is closed (the browser died?)");
    done += static_cast<size_t>(n);
  }
}

json Chromium::call(const std::string& method, const json& params, bool browser, std::chrono::milliseconds timeout) {
  json m = {{"id", ++next_id_}, {"method", method}, {"params", params}};
  if (!browser) m["sessionId"] = session_;
  write_message(m);
  const json answer = read_answer(next_id_, timeout);
  if (answer.contains("error")) throw std::runtime_error("chromium: " + method + ": " + answer["error"].dump());
  return answer.value("result", json::object());
}

json Chromium::read_answer(int id, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  for (;;) {
    for (size_t nul; (nul = buffer_.find('\0')) != std::string::npos;) {
      json j = json::parse(buffer_.substr(0, nul), nullptr, false);
      buffer_.erase(0, nul + 1);
      if (j.is_object() && j.value("id", -1) == id) return j;
      if (j.is_object() && j.contains("method")) note_event(j);
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count();
    if (left <= 0) throw std::runtime_error("chromium: no answer to DevTools command " + std::to_string(id) + " in time");
    pollfd p{from_browser_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) continue;
    char chunk[65536];
    const ssize_t n = ::read(from_browser_, chunk, sizeof chunk);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error("chromium: the DevTools pipe is closed (the browser died?)");
    buffer_.append(chunk, static_cast<size_t>(n));
  }
}

void Chromium::note_event(const json& j) {
  const auto method = j.value("method", "");
  const auto& p = j["params"];
  if (method == "Runtime.consoleAPICalled") {
    std::string line = "console." + p.value("type", "") + ":";
    for (const auto& a : p["args"]) line += " " + (a.contains("value") ? a["value"].dump() : a.value("description", "?"));
    log_.push_back(line);
  } else if (method == "Runtime.exceptionThrown") {
    const auto& d = p["exceptionDetails"];
    log_.push_back("uncaught: " + (d.contains("exception") ? d["exception"].value("description", "") : d.value("text", "")));
  }
}

json Chromium::eval(const std::string& expression) {
  const json r = call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}, {"awaitPromise", true}});
  if (r.contains("exceptionDetails")) {
    const auto& d = r["exceptionDetails"];
    log_.push_back("eval " + expression + ": " + (d.contains("exception") ? d["exception"].value("description", "") : d.value("text", "")));
    return nullptr;
  }
  return r["result"].value("value", json());
}

void Chromium::navigate(const std::string& url) {
  const json r = call("Page.navigate", {{"url", url}});
  if (r.contains("errorText") && !r["errorText"].get<std::string>().empty())
    throw std::runtime_error("chromium: cannot open " + url + ": " + r["errorText"].get<std::string>());
}

std::string Chromium::log_text() const {
  std::string s;
  for (const auto& l : log_) s += l + "\n";
  return s.empty() ? "(the page logged nothing)\n" : s;
}

}  // namespace sta::test
