// Child processes for the end-to-end tests: started with a deadline, always reaped.
#pragma once

#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include "tests/support/wait.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fcntl.h>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace sta::test {

inline std::string sta_binary() { return std::string(STA_BINARY_DIR) + "/server/sta"; }

class Process {
 public:
  // Runs `sta ARGS...` with stdout to out_file and stderr to err_file; with a wrapper, runs
  // `WRAPPER... sta ARGS...` (e.g. `ip netns exec NS`: a process on another network).
  Process(const std::vector<std::string>& args, const std::string& out_file, const std::string& err_file,
          const std::vector<std::string>& wrapper = {})
      : out_(out_file), err_(err_file) {
    pid_ = fork();
    if (pid_ == 0) {
      // Dies with the test: a test binary killed on its CTest timeout leaves no server behind
      // holding a port (sim-gige's 3956) or a DDS domain.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int o = ::open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(o, 1);
      dup2(e, 2);
      std::vector<std::string> copy = wrapper;
      copy.push_back(sta_binary());
      copy.insert(copy.end(), args.begin(), args.end());
      std::vector<char*> argv;
      for (auto& a : copy) argv.push_back(a.data());
      argv.push_back(nullptr);
      execvp(copy[0].c_str(), argv.data());
      _exit(127);
    }
  }
  ~Process() {
    if (running()) {
      kill(pid_, SIGKILL);
      reap(std::chrono::seconds(5));
    }
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  bool running() {
    if (exited_) return false;
    int st = 0;
    if (waitpid(pid_, &st, WNOHANG) == pid_) {
      exited_ = true;
      status_ = st;
    }
    return !exited_;
  }
  // Exit code, or -signal; -1000 when it did not end in time (then it is killed).
  int wait(std::chrono::milliseconds timeout) {
    if (!reap(timeout)) {
      kill(pid_, SIGKILL);
      reap(std::chrono::seconds(5));
      return -1000;
    }
    return WIFEXITED(status_) ? WEXITSTATUS(status_) : -WTERMSIG(status_);
  }
  void signal(int sig) { kill(pid_, sig); }
  [[nodiscard]] pid_t pid() const { return pid_; }
  [[nodiscard]] std::string out() const { return slurp(out_); }
  [[nodiscard]] std::string err() const { return slurp(err_); }

  static std::string slurp(const std::string& f) {
    std::ifstream in(f);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

 private:
  bool reap(std::chrono::milliseconds timeout) {
    return wait_until([&] { return !running(); }, timeout, std::chrono::milliseconds(10));
  }

  pid_t pid_ = -1;
  bool exited_ = false;
  int status_ = 0;
  std::string out_, err_;
};

// `sta console --json --domain D --wait-server W ARGS...` as a process, its output in
// DIR/consoleK.{out,err} (K counts the consoles started by this binary). A global option
// given twice is a usage error, so the wait is a parameter here.
struct ConsoleRun {
  int code = -1;
  std::string out, err;
  nlohmann::json j;  // last JSON line of stdout (discarded value if none parses)
};

inline ConsoleRun run_console(const std::string& dir, uint32_t domain, const std::vector<std::string>& args,
                              std::chrono::seconds timeout, int wait_server_s, const std::vector<std::string>& wrapper = {}) {
  static std::atomic<int> n{0};
  const std::string k = std::to_string(n++);
  std::vector<std::string> a = {"console", "--json", "--domain", std::to_string(domain), "--wait-server", std::to_string(wait_server_s)};
  a.insert(a.end(), args.begin(), args.end());
  Process p(a, dir + "/console" + k + ".out", dir + "/console" + k + ".err", wrapper);
  ConsoleRun r;
  r.code = p.wait(timeout);
  r.out = p.out();
  r.err = p.err();
  std::istringstream in(r.out);
  std::string line, last;
  while (std::getline(in, line))
    if (!line.empty()) last = line;
  r.j = nlohmann::json::parse(last, nullptr, false);
  return r;
}

}  // namespace sta::test
