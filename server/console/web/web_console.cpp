#include "server/console/web/web_console.hpp"

#include "protocol/dds/command_dictionary.hpp"
#include "server/console/client.hpp"
#include "server/console/web/feed.hpp"
#include "server/console/web/page.hpp"  // generated from page.html (CMakeLists.txt)

#include <arpa/inet.h>
#include <fmt/format.h>
#include <httplib.h>
#include <sys/stat.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <thread>

namespace sta::console::web {

using json = nlohmann::json;
using namespace std::chrono_literals;

std::optional<std::pair<std::string, int>> parse_listen(const std::string& text, std::string& error) {
  const auto colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    error = "'" + text + "' is not HOST:PORT (e.g. 127.0.0.1:8080)";
    return std::nullopt;
  }
  const std::string host = text.substr(0, colon), port_text = text.substr(colon + 1);
  in_addr addr{};
  if (host != "localhost" && inet_pton(AF_INET, host.c_str(), &addr) != 1) {
    error = "'" + host + "' is not an IPv4 address or localhost";
    return std::nullopt;
  }
  if (port_text.size() > 5 || port_text.find_first_not_of("0123456789") != std::string::npos || std::stoi(port_text) > 65535) {
    error = "'" + port_text + "' is not a port (0-65535)";
    return std::nullopt;
  }
  return std::make_pair(host, std::stoi(port_text));
}

bool is_loopback(const std::string& host) {
  in_addr addr{};
  if (host == "localhost") return true;
  return inet_pton(AF_INET, host.c_str(), &addr) == 1 && (ntohl(addr.s_addr) >> 24) == 127;
}

bool constant_time_equal(std::string_view a, std::string_view b) {
  // Every byte of the longer one is looked at; the length difference is folded in.
  const size_t n = std::max(a.size(), b.size());
  unsigned diff = a.size() == b.size() ? 0u : 1u;
  for (size_t i = 0; i < n; ++i) {
    const auto x = static_cast<unsigned char>(i < a.size() ? a[i] : 0);
    const auto y = static_cast<unsigned char>(i < b.size() ? b[i] : 0);
    diff |= static_cast<unsigned>(x ^ y);
  }
  return diff == 0;
}

std::string read_token_file(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw std::runtime_error("--token-file " + path + ": cannot read it");
  if ((st.st_mode & 077) != 0)
    throw std::runtime_error("--token-file " + path + ": others may read it (chmod 600 " + path + ")");
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  const auto b = line.find_first_not_of(" \t\r"), e = line.find_last_not_of(" \t\r");
  const std::string token = b == std::string::npos ? "" : line.substr(b, e - b + 1);
  if (token.size() < 16) throw std::runtime_error("--token-file " + path + ": the token must be 16 characters or more");
  return token;
}

std::optional<CommandRequest> parse_command_request(std::string_view body, RequestError& error) {
  auto fail = [&](std::string field, std::string message) {
    error = {std::move(field), std::move(message)};
    return std::nullopt;
  };
  const json j = json::parse(body, nullptr, false);
  if (j.is_discarded()) return fail("body", "not JSON (expected {\"kind\": ..., \"params\": {...}, \"server_id\": ...})");
  if (!j.is_object()) return fail("body", "expected a JSON object");
  for (const auto& [key, v] : j.items())
    if (key != "kind" && key != "params" && key != "server_id" && key != "id")
      return fail(key, "unknown field (expected kind, params, server_id, id)");
  CommandRequest r;
  if (!j.contains("kind") || !j["kind"].is_string()) return fail("kind", "missing, or not a string");
  r.kind = j["kind"].get<std::string>();
  const auto* spec = dds::find_command(r.kind);
  if (!spec) return fail("kind", "unknown command kind '" + r.kind + "' (expected " + dds::known_kinds() + ")");
  if (j.contains("params")) {
    if (!j["params"].is_object()) return fail("params", "expected a JSON object");
    r.params = j["params"];
  }
  try {
    // What needs the server's configuration (targets, viewpoints, limits) is the server's to check.
    dds::check_params(*spec, r.params, {});
  } catch (const dds::ParamError& e) {
    const std::string what = e.what();
    const auto colon = what.find(':');
    return fail(colon == std::string::npos ? "params" : "params." + what.substr(0, colon), what);
  }
  for (const char* key : {"server_id", "id"})
    if (j.contains(key)) {
      const auto& v = j[key];
      if (!v.is_string() || v.get<std::string>().empty() || v.get<std::string>().size() > 200)
        return fail(key, "expected a non-empty string of at most 200 characters");
      (std::string_view(key) == "id" ? r.command_id : r.server_id) = v.get<std::string>();
    }
  return r;
}

// A named namespace, not an anonymous one: WebConsole::Impl holds these types, and a member
// of an anonymous-namespace type is an error (-Wsubobject-linkage) once this file is compiled
// inside a unity batch.
namespace detail {

// The commands this web console sent, newest kept, each with its state as it goes.
class CommandLog {
 public:
  CommandLog(Journal& journal) : journal_(journal) {}
  static constexpr size_t kKept = 256;

  void sent(const std::string& id, const CommandRequest& r, const std::string& server_id, int64_t sent_ns) {
    std::lock_guard lock(mutex_);
    json j = {{"command_id", id}, {"kind", r.kind},       {"params", r.params}, {"server_id", server_id},
              {"sent_ns", sent_ns}, {"state", "sent"}, {"settled", false}};
    // An id given again (the server answers it from its record) keeps its one place.
    if (records_.find(id) == records_.end()) order_.push_back(id);
    records_[id] = j;
    while (order_.size() > kKept) {
      records_.erase(order_.front());
      order_.pop_front();
    }
    journal_.append("command", j);
  }
  // The Client's view of the command changed (its ack, its result, lost, expired).
  void update(const Outcome& o, bool settled) {
    {
      std::lock_guard lock(mutex_);
      const auto it = records_.find(o.command_id);
      if (it == records_.end()) return;
      json& j = it->second;
      j["outcome"] = o.to_json();
      // succeeded / failed / aborted / rejected / lost / expired once settled; until then how far it got.
      j["state"] = j["outcome"].value("outcome", o.ack ? "accepted" : "sent");
      j["settled"] = settled;
      if (o.ack_received_ns) j["ack_received_ns"] = o.ack_received_ns;
      if (o.result_received_ns) j["result_received_ns"] = o.result_received_ns;
      journal_.append("command", j);
    }
    cv_.notify_all();
  }
  std::optional<json> get(const std::string& id) const {
    std::lock_guard lock(mutex_);
    const auto it = records_.find(id);
    return it == records_.end() ? std::nullopt : std::optional<json>(it->second);
  }
  // The record once settled, or as it stands at the timeout.
  std::optional<json> wait_settled(const std::string& id, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    cv_.wait_for(lock, timeout, [&] {
      const auto it = records_.find(id);
      return it == records_.end() || it->second.value("settled", false);
    });
    const auto it = records_.find(id);
    return it == records_.end() ? std::nullopt : std::optional<json>(it->second);
  }
  json all_locked() const {
    json list = json::array();
    for (const auto& id : order_) list.push_back(records_.at(id));
    return list;
  }
  std::mutex& mutex() const { return mutex_; }

 private:
  Journal& journal_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::map<std::string, json> records_;
  std::deque<std::string> order_;
};

// The commanding side for one server: a console::Client addressed to it, its own thread
// following every command sent until it settles. The Client is touched by one thread at a time
// (mutex_), except wait_for_answers(), which may run beside send().
class Lane {
 public:
  Lane(const Options& o, std::string server_id, CommandLog& log) : server_id_(std::move(server_id)), log_(log) {
    thread_ = std::thread([this, o] { run(o); });
  }
  ~Lane() {
    stop_.store(true);
    ready_cv_.notify_all();
    thread_.join();
  }
  Lane(const Lane&) = delete;
  Lane& operator=(const Lane&) = delete;

  struct Sent {
    int http = 202;
    std::string command_id, error;
  };
  static constexpr size_t kInFlight = 64;

  Sent send(const CommandRequest& r, std::chrono::milliseconds wait_server) {
    std::unique_lock ready_lock(ready_mutex_);
    ready_cv_.wait_for(ready_lock, wait_server, [&] { return ready_ || !failure_.empty() || stop_.load(); });
    if (!failure_.empty()) return {403, "", failure_};
    if (!ready_)
      return {503, "", fmt::format("server {}: its command reader has not matched this console within {:.0f} s", server_id_,
                                   std::chrono::duration<double>(wait_server).count())};
    ready_lock.unlock();
    std::lock_guard lock(mutex_);
    if (pending_.size() >= kInFlight)
      return {429, "", fmt::format("{} commands to {} are already waiting for their answers", pending_.size(), server_id_)};
    const std::string id = client_->send(r.kind, r.params, r.command_id);
    pending_[id] = std::chrono::steady_clock::now();
    log_.sent(id, r, server_id_, client_->sent_ns(id));
    return {202, id, ""};
  }

 private:
  void fail(const std::string& why) {
    std::lock_guard lock(ready_mutex_);
    failure_ = why;
    ready_cv_.notify_all();
  }

  void run(const Options& o) {
    try {
      client_.emplace(o.domain, o.dds_config, server_id_, o.role);
    } catch (const dds::DdsError& e) {
      // Under DDS Security: an identity whose permissions do not allow the role's partition.
      fail(fmt::format("this console's DDS identity may not command {}: {}", server_id_, e.what()));
      return;
    } catch (const std::exception& e) {
      fail(e.what());
      return;
    }
    if (const auto why = client_->cannot_command()) {
      fail(*why);
      return;
    }
    while (!stop_.load() && !client_->wait_for_server(1s)) {
    }
    {
      std::lock_guard lock(ready_mutex_);
      ready_ = true;
    }
    ready_cv_.notify_all();
    std::map<std::string, std::string> last_state;  // what was last reported per command
    while (!stop_.load()) {
      bool idle = false;
      {
        std::lock_guard lock(mutex_);
        for (auto it = pending_.begin(); it != pending_.end();) {
          const auto outcome = client_->poll(it->first, it->second);
          const bool settled = outcome.settled();
          const std::string state = settled ? "settled" : outcome.ack ? "acked" : "sent";
          if (last_state[it->first] != state) log_.update(outcome, settled);
          last_state[it->first] = state;
          if (settled) {
            last_state.erase(it->first);
            it = pending_.erase(it);
          } else {
            ++it;
          }
        }
        idle = pending_.empty();
      }
      // Wakes at once on an answer; the bound is for a command gone lost (no answer at all).
      client_->wait_for_answers(idle ? 200ms : 50ms);
    }
  }

  std::string server_id_;
  CommandLog& log_;
  std::optional<Client> client_;
  std::mutex mutex_;  // client_ and pending_
  std::map<std::string, std::chrono::steady_clock::time_point> pending_;
  std::mutex ready_mutex_;
  std::condition_variable ready_cv_;
  bool ready_ = false;
  std::string failure_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

void reply(httplib::Response& res, int status, const json& body) {
  res.status = status;
  res.set_content(body.dump(-1, ' ', false, kReplaceInvalidUtf8), "application/json");
}
void reply_error(httplib::Response& res, int status, const std::string& field, const std::string& message) {
  json j = {{"error", message}};
  if (!field.empty()) j["field"] = field;
  reply(res, status, j);
}

// Event ids are RUN.N: N the journal's position, RUN this process's start, so that a browser
// reconnecting to a restarted console (whose journal starts again at 1) gets a new snapshot
// instead of a replay from a position that means something else now.
std::string sse(const std::string& run, const JournalEntry& e) {
  return fmt::format("id: {}.{}\nevent: {}\ndata: {}\n\n", run, e.id, e.type, e.data);
}

}  // namespace detail

using namespace detail;

struct WebConsole::Impl {
  Options options;
  Journal journal{4096};
  Feed feed;
  CommandLog log{journal};
  std::mutex lanes_mutex;
  std::map<std::string, std::unique_ptr<Lane>> lanes;
  std::atomic<size_t> streams{0};
  const std::string run = std::to_string(dds::now_ns());
  httplib::Server http;

  explicit Impl(Options o) : options(std::move(o)), feed(options.domain, options.dds_config, journal) {}

  Lane& lane(const std::string& server_id) {
    std::lock_guard lock(lanes_mutex);
    auto& l = lanes[server_id];
    if (!l) l = std::make_unique<Lane>(options, server_id, log);
    return *l;
  }

  json console_json() const {
    std::optional<std::string> cannot;
    if (options.role == dds::Role::observer) cannot = "the observer role sends no commands";
    else if (!options.role && feed.secure())
      cannot = "DDS Security is on: name the role this console's identity holds (--role operator|sequencer)";
    return {{"domain", options.domain},
            {"role", options.role ? std::string(dds::role_name(*options.role)) : std::string(feed.secure() ? "none" : "development")},
            {"dds_security", feed.secure()},
            {"default_server", options.server_id},
            {"cannot_command", cannot ? json(*cannot) : json()},
            {"token_required", options.token.has_value()}};
  }

  json snapshot() const {
    return feed.snapshot([&](json& j) {
      std::lock_guard lock(log.mutex());
      j["commands"] = log.all_locked();
      j["console"] = console_json();
    });
  }

  // Host names a browser on this machine uses for the console; another Host header is a page
  // elsewhere that re-pointed its name at 127.0.0.1 (DNS rebinding) and gets nothing.
  bool host_allowed(const std::string& host_header, int port) const {
    if (options.token) return true;  // the token decides
    for (const std::string& h : {std::string("127.0.0.1"), std::string("localhost"), options.host})
      if (host_header == h || host_header == h + ":" + std::to_string(port)) return true;
    return false;
  }

  bool authorised(const httplib::Request& req) const {
    if (!options.token) return true;
    const auto auth = req.get_header_value("Authorization");
    if (auth.rfind("Bearer ", 0) == 0 && constant_time_equal(auth.substr(7), *options.token)) return true;
    const auto cookies = req.get_header_value("Cookie");
    for (size_t at = cookies.find("sta_token="); at != std::string::npos; at = cookies.find("sta_token=", at + 1)) {
      if (at != 0 && cookies[at - 1] != ' ' && cookies[at - 1] != ';') continue;
      const auto end = cookies.find(';', at);
      if (constant_time_equal(cookies.substr(at + 10, end == std::string::npos ? std::string::npos : end - at - 10), *options.token))
        return true;
    }
    return req.has_param("token") && constant_time_equal(req.get_param_value("token"), *options.token);
  }

  void post_command(const httplib::Request& req, httplib::Response& res) {
    const auto type = req.get_header_value("Content-Type");
    if (type.rfind("application/json", 0) != 0)
      return reply_error(res, 415, "Content-Type", "expected application/json, got '" + type + "'");
    RequestError err;
    auto r = parse_command_request(req.body, err);
    if (!r) return reply_error(res, 400, err.field, err.message);
    const auto heard = feed.server_ids();
    std::string server_id = r->server_id.empty() ? options.server_id : r->server_id;
    auto heard_list = [&] { return heard.empty() ? std::string("none yet") : fmt::format("{}", fmt::join(heard, ", ")); };
    if (server_id.empty()) {
      if (heard.size() != 1)
        return reply_error(res, 400, "server_id", "name the server (servers heard on domain " + std::to_string(options.domain) + ": " + heard_list() + ")");
      server_id = heard.front();
    } else if (std::find(heard.begin(), heard.end(), server_id) == heard.end()) {
      return reply_error(res, 400, "server_id", "no server '" + server_id + "' heard on domain " + std::to_string(options.domain) +
                                                   " (servers heard: " + heard_list() + ")");
    }
    double wait_s = 0.0;
    if (req.has_param("wait")) {
      const auto w = req.get_param_value("wait");
      char* end = nullptr;
      wait_s = std::strtod(w.c_str(), &end);
      if (w.empty() || *end != '\0' || !(wait_s >= 0.0 && wait_s <= 3600.0))
        return reply_error(res, 400, "wait", "'" + w + "' is not a number of seconds 0-3600");
    }
    const auto sent = lane(server_id).send(*r, std::chrono::milliseconds(static_cast<int64_t>(options.wait_server_s * 1000)));
    if (sent.http != 202) return reply_error(res, sent.http, sent.http == 403 ? "role" : "server_id", sent.error);
    if (wait_s <= 0.0) return reply(res, 202, *log.get(sent.command_id));
    const auto rec = log.wait_settled(sent.command_id, std::chrono::milliseconds(static_cast<int64_t>(wait_s * 1000)));
    if (!rec) return reply_error(res, 500, "", "command " + sent.command_id + " fell out of the console's bounded history");
    reply(res, rec->value("settled", false) ? 200 : 202, *rec);
  }

  void stream(const httplib::Request& req, httplib::Response& res) {
    if (streams.load() >= options.max_streams)
      return reply_error(res, 503, "", fmt::format("{} event streams are open already (the most this console serves)", options.max_streams));
    uint64_t last = 0;
    bool resume = false;
    const auto id_text = req.get_header_value("Last-Event-ID");
    if (id_text.rfind(run + ".", 0) == 0) {
      const auto n = id_text.substr(run.size() + 1);
      if (!n.empty() && n.size() < 20 && n.find_first_not_of("0123456789") == std::string::npos) {
        last = std::stoull(n);
        resume = last <= journal.last_id();
      }
    }
    ++streams;
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Accel-Buffering", "no");
    auto position = std::make_shared<uint64_t>(last);
    auto fresh = std::make_shared<bool>(!resume);
    res.set_chunked_content_provider(
        "text/event-stream",
        [this, position, fresh](size_t, httplib::DataSink& sink) {
          auto write = [&](const std::string& s) { return sink.write(s.data(), s.size()); };
          if (*fresh) {  // a new stream, or one whose position the journal no longer holds
            *fresh = false;
            json snap = snapshot();
            *position = snap["last_id"].get<uint64_t>();
            return write(fmt::format("retry: 2000\nid: {}.{}\nevent: snapshot\ndata: {}\n\n", run, *position,
                                     snap.dump(-1, ' ', false, kReplaceInvalidUtf8)));
          }
          const auto r = journal.read(*position, 5s);
          if (journal.closed()) return false;
          if (r.gap) {
            *fresh = true;
            return true;
          }
          if (r.entries.empty()) return write(": keep-alive\n\n");  // finds a browser gone
          std::string out;
          for (const auto& e : r.entries) out += sse(run, e);
          *position = r.entries.back().id;
          return write(out);
        },
        [this](bool) { --streams; });
  }

  void routes() {
    http.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      res.set_header("X-Content-Type-Options", "nosniff");
      res.set_header("X-Frame-Options", "DENY");  // no page elsewhere frames the abort button
      if (!host_allowed(req.get_header_value("Host"), http_port)) {
        reply_error(res, 403, "Host", "'" + req.get_header_value("Host") + "' is not this console's address");
        return httplib::Server::HandlerResponse::Handled;
      }
      if (!authorised(req)) {
        res.set_header("WWW-Authenticate", "Bearer realm=\"sta-console-web\"");
        reply_error(res, 401, "token", "this console needs its access token (Authorization: Bearer, or open /?token=...)");
        return httplib::Server::HandlerResponse::Handled;
      }
      return httplib::Server::HandlerResponse::Unhandled;
    });
    http.Get("/", [this](const httplib::Request& req, httplib::Response& res) {
      if (options.token && req.has_param("token"))  // from here on the browser sends it itself
        res.set_header("Set-Cookie", "sta_token=" + req.get_param_value("token") + "; HttpOnly; SameSite=Strict; Path=/");
      res.set_header("Content-Security-Policy", "default-src 'self'; script-src 'unsafe-inline'; style-src 'unsafe-inline'");
      res.set_content(std::string(kPageHtml), "text/html; charset=utf-8");
    });
    http.Get("/api/state", [this](const httplib::Request&, httplib::Response& res) { reply(res, 200, snapshot()); });
    http.Get("/api/kinds", [](const httplib::Request&, httplib::Response& res) { reply(res, 200, dds::dictionary_json()); });
    http.Get("/api/commands", [this](const httplib::Request&, httplib::Response& res) {
      std::lock_guard lock(log.mutex());
      reply(res, 200, log.all_locked());
    });
    http.Get(R"(/api/commands/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
      const auto rec = log.get(req.matches[1]);
      if (!rec) return reply_error(res, 404, "id", "no command '" + std::string(req.matches[1]) + "' in this console's history");
      reply(res, 200, *rec);
    });
    http.Post("/api/commands", [this](const httplib::Request& req, httplib::Response& res) { post_command(req, res); });
    http.Get("/api/stream", [this](const httplib::Request& req, httplib::Response& res) { stream(req, res); });
    http.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
      std::string what = "unknown error";
      try {
        std::rethrow_exception(ep);
      } catch (const std::exception& e) {
        what = e.what();
      } catch (...) {
      }
      reply_error(res, 500, "", what);
    });
  }
  int http_port = 0;
};

WebConsole::WebConsole(Options options) : impl_(std::make_unique<Impl>(std::move(options))) {}
WebConsole::~WebConsole() {
  impl_->journal.close();  // ends the event streams
  impl_->http.stop();
}

void WebConsole::serve(const std::atomic<bool>& stop, const std::function<void(const std::string&)>& on_listening) {
  auto& h = impl_->http;
  const auto& o = impl_->options;
  // Bounded: 64 KiB of body, 10 s to send a request; threads for the streams and the rest.
  h.set_payload_max_length(64 * 1024);
  h.set_read_timeout(10s);
  h.set_write_timeout(10s);
  h.new_task_queue = [n = o.max_streams + 8] { return new httplib::ThreadPool(n); };
  impl_->routes();
  const int port = o.port == 0 ? h.bind_to_any_port(o.host) : (h.bind_to_port(o.host, o.port) ? o.port : -1);
  if (port < 0) throw std::runtime_error(fmt::format("cannot listen on {}:{} (in use, or not an address of this host)", o.host, o.port));
  impl_->http_port = port;
  on_listening(fmt::format("http://{}:{}/", o.host, port));
  std::atomic<bool> ended{false};  // listen_after_bind may also end on its own (an error)
  std::thread watcher([&] {
    while (!stop.load() && !ended.load()) std::this_thread::sleep_for(100ms);
    impl_->journal.close();
    h.stop();
  });
  h.listen_after_bind();
  ended.store(true);
  watcher.join();
}

}  // namespace sta::console::web
