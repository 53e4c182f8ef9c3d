// `sta console-web` as a process for the web console's tests (the API tests beside this file
// and the page's browser test in page/), spoken to with httplib::Client.
#pragma once

#include "tests/server/daemon/egsed_server.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <memory>
#include <regex>
#include <string>
#include <vector>

namespace sta::test {

// A web console process on a free loopback port (it prints the URL once bound).
struct Web {
  std::unique_ptr<Process> proc;
  int port = 0;
  // wait_server: --wait-server, the seconds a command waits for its server to match.
  Web(const fs::path& dir, const std::string& name, int domain, std::vector<std::string> args = {}, double wait_server = 60) {
    std::vector<std::string> argv = {"console-web", "--listen", "127.0.0.1:0", "--domain", std::to_string(domain), "--wait-server",
                                     std::to_string(wait_server)};
    argv.insert(argv.end(), args.begin(), args.end());
    proc = std::make_unique<Process>(argv, (dir / (name + ".out")).string(), (dir / (name + ".err")).string());
    const std::regex url("listening on http://127\\.0\\.0\\.1:([0-9]+)/");
    std::smatch m;
    std::string out;
    EXPECT_TRUE(wait_until([&] { return std::regex_search(out = proc->out(), m, url); })) << proc->err();
    if (!m.empty()) port = std::stoi(m[1]);
  }
  ~Web() {
    if (proc->running()) {
      proc->signal(SIGTERM);
      EXPECT_EQ(proc->wait(30s), 0) << "the web console did not stop cleanly: " << proc->err();
    }
  }
  // The console has heard the server's Status (a command may name it from then on): it.
  json wait_for_server(const std::string& id) const {
    json status;
    EXPECT_TRUE(wait_until([&] {
      const auto r = client().Get("/api/state");
      const auto j = r ? json::parse(r->body, nullptr, false) : json();
      if (j.is_object() && j["servers"].contains(id)) status = j["servers"][id]["status"];
      return status.is_object();
    })) << proc->err();
    return status;
  }
  [[nodiscard]] httplib::Client client() const {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(120s);
    return c;
  }
  // POST /api/commands[?wait=60]: the status and the body.
  std::pair<int, json> post(const std::string& body, bool wait = true, const httplib::Headers& headers = {},
                            const std::string& type = "application/json") const {
    auto c = client();
    const auto r = c.Post(wait ? "/api/commands?wait=60" : "/api/commands", headers, body, type.c_str());
    if (!r) return {-1, json()};
    return {r->status, json::parse(r->body, nullptr, false)};
  }
  [[nodiscard]] std::string url() const { return "http://127.0.0.1:" + std::to_string(port) + "/"; }
};

}  // namespace sta::test
