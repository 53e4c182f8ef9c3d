// `sta console-web`: the operator's browser console (docs/consoles.md, "The web console").
//   sta console-web [--listen 127.0.0.1:8080] [--domain N] [--server ID] [--dds-config FILE]
//                   [--role R] [--token-file FILE [--allow-remote]]
// The DDS options and their environment variables are sta-console's. Exit codes: 0 after
// SIGINT / SIGTERM, 2 usage, 6 DDS error, 1 anything else (the address taken, ...).
#include "server/console/client.hpp"
#include "server/console/web/web_console.hpp"
#include "server/tools.hpp"

#include <CLI/CLI.hpp>
#include <fmt/core.h>

#include <csignal>
#include <cstdlib>

namespace sta {

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_stop(int) { g_stop.store(true); }
std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v ? v : fallback;
}
}  // namespace

int console_web_tool_main(int argc, char** argv) {
  CLI::App app{"STA EGSE web console: the operator's browser console over DDS (docs/consoles.md)"};
  std::string listen = "127.0.0.1:8080", token_file;
  std::string domain_text = env_or("STA_DDS_DOMAIN", "0"), role_text = env_or("STA_DDS_ROLE", "");
  console::web::Options o;
  o.server_id = env_or("STA_SERVER_ID", "");
  o.dds_config = env_or("STA_DDS_CONFIG", STA_DEFAULT_DDS_CONFIG);
  bool allow_remote = false;
  app.add_option("--listen", listen, "HOST:PORT to serve on (port 0: any free one, printed)")->capture_default_str();
  app.add_option("--domain", domain_text, "DDS domain id 0-232 (STA_DDS_DOMAIN)")->capture_default_str();
  app.add_option("--server,--server-id", o.server_id, "the server a command naming none is for (STA_SERVER_ID)");
  app.add_option("--dds-config", o.dds_config, "Cyclone DDS configuration (STA_DDS_CONFIG)")->capture_default_str();
  app.add_option("--role", role_text, "operator | sequencer | observer: the role of this console's DDS Security identity (STA_DDS_ROLE)");
  app.add_option("--token-file", token_file, "every request must carry the token in this file (mode 600)");
  app.add_flag("--allow-remote", allow_remote, "serve on an address other than loopback (needs --token-file)");
  app.add_option("--wait-server", o.wait_server_s, "seconds a command waits for its server to match")->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : console::kUsage;
  }
  auto usage = [](const std::string& what) {
    fmt::print(stderr, "sta console-web: {}\n", what);
    return console::kUsage;
  };
  std::string err;
  const auto address = console::web::parse_listen(listen, err);
  if (!address) return usage("--listen: " + err);
  o.host = address->first;
  o.port = address->second;
  if (allow_remote && token_file.empty()) return usage("--allow-remote needs --token-file FILE");
  if (!console::web::is_loopback(o.host) && !(allow_remote && !token_file.empty()))
    return usage("--listen " + listen + " is not a loopback address: anyone on that network could command the arm; "
                 "give --allow-remote and --token-file FILE to serve there");
  if (!token_file.empty()) {
    try {
      o.token = console::web::read_token_file(token_file);
    } catch (const std::exception& e) {
      return usage(e.what());
    }
  }
  const auto domain = console::parse_domain_id(domain_text);
  if (!domain) return usage("--domain / STA_DDS_DOMAIN: '" + domain_text + "' is not a DDS domain id (an integer 0-232)");
  o.domain = *domain;
  if (!role_text.empty()) {
    o.role = dds::parse_role(role_text);
    if (!o.role) return usage("--role / STA_DDS_ROLE: '" + role_text + "' is not a role (operator, sequencer, observer)");
  }
  std::signal(SIGINT, on_stop);
  std::signal(SIGTERM, on_stop);
  std::signal(SIGPIPE, SIG_IGN);  // a browser that goes away mid-write is an error return, not a death
  try {
    console::web::WebConsole web(o);
    web.serve(g_stop, [&](const std::string& url) {
      fmt::print("sta console-web: listening on {} (DDS domain {}{})\n", url, o.domain, o.token ? ", token required" : "");
      std::fflush(stdout);
    });
  } catch (const dds::DdsError& e) {
    fmt::print(stderr, "sta console-web: DDS: {}\n", e.what());
    return console::kDdsError;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sta console-web: {}\n", e.what());
    return console::kFailed;
  }
  return console::kSucceeded;
}

}  // namespace sta
