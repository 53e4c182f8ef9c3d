// `sta console-web`: the operator's browser console. It joins DDS as a console (the Feed reads
// the domain; one console::Client per server commands it) and serves a single page plus a
// small JSON API and a Server-Sent-Events stream over HTTP (cpp-httplib). The web layer only
// translates HTTP to and from those two; docs/consoles.md, "The web console".
#pragma once

#include "protocol/dds/roles.hpp"

#include <nlohmann/json.hpp>

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace sta::console::web {

struct Options {
  std::string host = "127.0.0.1";
  int port = 8080;  // 0: any free port (printed)
  uint32_t domain = 0;
  std::string dds_config;
  std::string server_id;            // the default server of a command that names none
  std::optional<dds::Role> role;    // as sta-console --role
  std::optional<std::string> token;  // every request must carry it (required off loopback)
  double wait_server_s = 10.0;      // how long a command waits for its server's reader to match
  size_t max_streams = 8;           // event streams at once (each holds an HTTP thread)
};

// "HOST:PORT" (IPv4 literal or localhost); nullopt with `error` set otherwise.
std::optional<std::pair<std::string, int>> parse_listen(const std::string& text, std::string& error);
// 127.0.0.0/8 or localhost.
bool is_loopback(const std::string& host);
// Compares in a time that depends only on the lengths, not on where the two first differ.
bool constant_time_equal(std::string_view a, std::string_view b);
// The token in FILE: its first line without surrounding white space. Throws naming the file
// when it cannot be read, is shorter than 16 characters, or others may read it.
std::string read_token_file(const std::string& path);

// A POST /api/commands body, checked against the command dictionary.
struct CommandRequest {
  std::string kind;
  nlohmann::json params = nlohmann::json::object();
  std::string server_id;   // empty: the default server
  std::string command_id;  // empty: the console numbers it
};
struct RequestError {
  std::string field;  // what is wrong: body, kind, params, a parameter's name, server_id, id
  std::string message;
};
// Either the request or what is wrong with it (the first problem found).
std::optional<CommandRequest> parse_command_request(std::string_view body, RequestError& error);

class WebConsole {
 public:
  explicit WebConsole(Options options);
  ~WebConsole();
  WebConsole(const WebConsole&) = delete;
  WebConsole& operator=(const WebConsole&) = delete;
  // Binds (throws naming the address when it cannot), then serves until *stop becomes true.
  // on_listening gets the URL once bound.
  void serve(const std::atomic<bool>& stop, const std::function<void(const std::string& url)>& on_listening);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sta::console::web
