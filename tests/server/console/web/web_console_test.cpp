// `sta console-web` against a real `sta egsed` on the simulated hardware, both as processes,
// spoken to over HTTP with httplib::Client: the event stream, commands to their results, the
// request checks, token mode, and under DDS Security an observer's web console. Run in a
// private network namespace (DDS on fixed domains): docs/consoles.md, "The web console".
#include "protocol/dds/messages.hpp"
#include "server/console/web/web_console.hpp"
#include "tests/server/console/web/web_process.hpp"
#include "tests/server/daemon/egsed_server.hpp"
#include "tests/support/wait.hpp"

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <mutex>
#include <thread>

namespace sta::test {
namespace {

// The event stream, read on a thread into one string.
struct Stream {
  std::mutex mutex;
  std::string text;
  std::atomic<bool> stop{false};
  std::thread thread;
  explicit Stream(const Web& web, httplib::Headers headers = {}) {
    thread = std::thread([this, c = web.client(), headers]() mutable {
      c.Get("/api/stream", headers, [&](const char* data, size_t n) {
        std::lock_guard lock(mutex);
        text.append(data, n);
        return !stop.load();
      });
    });
  }
  ~Stream() {
    stop.store(true);  // the next keep-alive or sample ends the read
    thread.join();
  }
  bool has(const std::string& s) {
    std::lock_guard lock(mutex);
    return text.find(s) != std::string::npos;
  }
  std::string copy() {
    std::lock_guard lock(mutex);
    return text;
  }
  // The data of every `event: TYPE` received so far.
  std::vector<json> of(const std::string& type) {
    std::vector<json> out;
    const std::string t = copy();
    const std::string mark = "event: " + type + "\ndata: ";
    for (size_t at = t.find(mark); at != std::string::npos; at = t.find(mark, at + 1)) {
      const size_t b = at + mark.size(), e = t.find('\n', b);
      if (e != std::string::npos) out.push_back(json::parse(t.substr(b, e - b), nullptr, false));
    }
    return out;
  }
  // The last `limit` characters, for a failure message.
  std::string tail(size_t limit = 2000) {
    const std::string t = copy();
    return t.size() > limit ? t.substr(t.size() - limit) : t;
  }
};

TEST(WebConsole, TheEventStreamDeliversTheStatusOfTheRunningServer) {
  Server s("web-sse", 163);
  s.start();
  Web web(s.dir, "web", s.domain);
  Stream stream(web);
  // The stream opens with a snapshot, then pushes every Status as it comes (1 s heartbeat).
  EXPECT_TRUE(wait_until([&] { return stream.has("event: snapshot"); })) << stream.tail() << web.proc->err();
  EXPECT_TRUE(wait_until([&] { return stream.has("event: status") && stream.has("\"server_id\":\"egsed-web-sse\""); }))
      << stream.tail() << web.proc->err() << s.log();
  EXPECT_TRUE(wait_until([&] { return stream.has("event: telemetry"); })) << stream.tail();
  // The page itself is served from the binary.
  const auto page = web.client().Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("new EventSource(\"api/stream\")"), std::string::npos);
  const auto state = json::parse(web.client().Get("/api/state")->body);
  EXPECT_EQ(state["servers"]["egsed-web-sse"]["status"].value("state", ""), "idle") << state.dump();
  // A stream that reconnects with Last-Event-ID gets what it missed, not a new snapshot.
  // Ids are RUN.N (RUN: the console process's start).
  const auto last = state["last_id"].get<uint64_t>();
  const std::string first = stream.copy();
  const auto id_at = first.find("id: ") + 4;
  const std::string run = first.substr(id_at, first.find('.', id_at) - id_at);
  Stream resumed(web, {{"Last-Event-ID", run + "." + std::to_string(last)}});
  EXPECT_TRUE(wait_until([&] { return resumed.has("event: status"); })) << resumed.tail();
  EXPECT_FALSE(resumed.has("event: snapshot")) << resumed.tail();
  EXPECT_TRUE(resumed.has("id: " + run + "." + std::to_string(last + 1) + "\n")) << resumed.tail();
  // An id of another run (a console restarted since) gets a snapshot.
  Stream other(web, {{"Last-Event-ID", "1." + std::to_string(last)}});
  EXPECT_TRUE(wait_until([&] { return other.has("event: snapshot"); })) << other.tail();
}

TEST(WebConsole, PingAndGetStatusAreAnsweredWithAckAndResult) {
  Server s("web-cmd", 164);
  s.start();
  Web web(s.dir, "web", s.domain);
  Stream stream(web);
  // A server not heard yet is a bad server id, like any other.
  EXPECT_EQ(web.post(R"({"kind": "ping", "server_id": "egsed-web-cmd"})").first, 400);
  web.wait_for_server("egsed-web-cmd");
  const auto [code, ping] = web.post(R"({"kind": "ping", "server_id": "egsed-web-cmd"})");
  ASSERT_EQ(code, 200) << ping.dump() << web.proc->err() << s.log();
  EXPECT_EQ(ping.value("state", ""), "succeeded") << ping.dump();
  EXPECT_TRUE(ping["outcome"]["ack"].value("accepted", false)) << ping.dump();
  EXPECT_EQ(ping["outcome"]["result"].value("server_id", ""), "egsed-web-cmd") << ping.dump();
  EXPECT_TRUE(ping["outcome"]["result"].contains("pong")) << ping.dump();

  // Without a server_id: the only server on the domain. Without ?wait: 202 with the id, then
  // the stream shows it settle.
  const auto [code2, sent] = web.post(R"({"kind": "get_status"})", false);
  ASSERT_EQ(code2, 202) << sent.dump();
  const std::string id = sent.value("command_id", "");
  ASSERT_FALSE(id.empty()) << sent.dump();
  json rec;
  EXPECT_TRUE(wait_until([&] {
    rec = json::parse(web.client().Get("/api/commands/" + id)->body, nullptr, false);
    return rec.is_object() && rec.value("settled", false);
  })) << rec.dump();
  EXPECT_EQ(rec.value("state", ""), "succeeded") << rec.dump();
  EXPECT_EQ(rec["outcome"]["result"].value("state", ""), "idle") << rec.dump();
  // The stream showed it sent, then settled.
  auto states = [&] {
    std::vector<std::string> seen;
    for (const auto& c : stream.of("command"))
      if (c.value("command_id", "") == id) seen.push_back(c.value("state", ""));
    return seen;
  };
  EXPECT_TRUE(wait_until([&] { const auto seen = states(); return !seen.empty() && seen.back() == "succeeded"; })) << stream.tail();
  EXPECT_EQ(states().front(), "sent");
  // The stream also carries the domain's answers (every console's).
  EXPECT_TRUE(wait_until([&] {
    for (const auto& r : stream.of("result"))
      if (r.value("command_id", "") == id && r.value("outcome", "") == "succeeded") return true;
    return false;
  })) << stream.tail();
}

// The server dies under a running command: the console marks the server silent and the
// command lost with it (the CLI console's rule: 5 heartbeat periods), and says so on the stream.
TEST(WebConsole, AServerThatDiesMidCommandIsShownSilentAndItsCommandLost) {
  Server s("web-lost", 165);
  s.start();
  Web web(s.dir, "web", s.domain);
  web.wait_for_server("egsed-web-lost");
  Stream stream(web);
  const auto [code, sent] = web.post(R"({"kind": "approach", "params": {"target": "bit_carousel"}})", false);
  ASSERT_EQ(code, 202) << sent.dump();
  const std::string id = sent.value("command_id", "");
  auto record = [&] { return json::parse(web.client().Get("/api/commands/" + id)->body, nullptr, false); };
  ASSERT_TRUE(wait_until([&] { return record().value("state", "") == "accepted"; })) << record().dump();
  s.proc->signal(SIGKILL);
  EXPECT_EQ(s.proc->wait(30s), -SIGKILL);
  json rec;
  EXPECT_TRUE(wait_until([&] {
    rec = record();
    return rec.value("settled", false);
  })) << rec.dump();
  EXPECT_EQ(rec.value("state", ""), "lost") << rec.dump();
  EXPECT_NE(rec["outcome"].value("error", "").find("lost with the server"), std::string::npos) << rec.dump();
  EXPECT_TRUE(wait_until([&] {
    for (const auto& e : stream.of("server"))
      if (e.value("server_id", "") == "egsed-web-lost" && !e.value("alive", true)) return true;
    return false;
  })) << stream.tail();
  EXPECT_FALSE(json::parse(web.client().Get("/api/state")->body)["servers"]["egsed-web-lost"].value("alive", true));
}

TEST(WebConsole, ABadCommandBodyIs400NamingTheField) {
  Server s("web-bad", 166);
  s.start();
  Web web(s.dir, "web", s.domain);
  web.wait_for_server("egsed-web-bad");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"{not json", "body"},
      {R"(["ping"])", "body"},
      {R"({"params": {}})", "kind"},
      {R"({"kind": "fly"})", "kind"},
      {R"({"kind": "ping", "prams": {}})", "prams"},
      {R"({"kind": "ping", "params": [1]})", "params"},
      {R"({"kind": "set_exposure", "params": {"exposure_us": "long"}})", "params.exposure_us"},
      {R"({"kind": "set_exposure", "params": {}})", "params.exposure_us"},
      {R"({"kind": "move", "params": {"viewpoint": "far", "speed_m_s": -1}})", "params.speed_m_s"},
      {R"({"kind": "ping", "params": {"colour": 1}})", "params.colour"},
      {R"({"kind": "ping", "server_id": "egsed-elsewhere"})", "server_id"},
      {R"({"kind": "ping", "server_id": 7})", "server_id"},
  };
  for (const auto& [body, field] : cases) {
    const auto [code, j] = web.post(body);
    EXPECT_EQ(code, 400) << body << " -> " << j.dump();
    EXPECT_EQ(j.value("field", ""), field) << body << " -> " << j.dump();
    EXPECT_FALSE(j.value("error", "").empty()) << body;
  }
  EXPECT_NE(web.post(R"({"kind": "fly"})").second.value("error", "").find("unknown command kind 'fly'"), std::string::npos);
  EXPECT_NE(web.post(R"({"kind": "ping", "server_id": "egsed-elsewhere"})").second.value("error", "").find("egsed-web-bad"),
            std::string::npos);
  // Not JSON by its type (what a cross-site form sends), too big, a foreign Host header.
  EXPECT_EQ(web.post(R"({"kind": "ping"})", true, {}, "text/plain").first, 415);
  EXPECT_EQ(web.post(R"({"kind": "ping", "params": {"x": ")" + std::string(70000, 'a') + "\"}}").first, 413);
  auto c = web.client();
  const auto rebound = c.Get("/api/state", {{"Host", "evil.example:80"}});
  ASSERT_TRUE(rebound);
  EXPECT_EQ(rebound->status, 403);
  // None of them reached the server: it executed nothing.
  const auto st = web.wait_for_server("egsed-web-bad");
  EXPECT_EQ(st.value("commands_executed", -1), 0) << st.dump();
}

TEST(WebConsole, TokenModeRefusesARequestWithoutTheToken) {
  const fs::path dir = scratch_dir("web-token");
  const fs::path token = dir / "token";
  std::ofstream(token) << "s3cret-bench-token-0123456789\n";
  ::chmod(token.c_str(), 0600);
  Web web(dir, "web", 167, {"--token-file", token.string()});
  auto c = web.client();
  const auto none = c.Get("/api/state");
  ASSERT_TRUE(none);
  EXPECT_EQ(none->status, 401);
  EXPECT_EQ(json::parse(none->body).value("field", ""), "token") << none->body;
  EXPECT_EQ(c.Get("/api/state", {{"Authorization", "Bearer s3cret-bench-token-012345678"}})->status, 401);  // one short
  EXPECT_EQ(c.Get("/api/state", {{"Authorization", "Bearer s3cret-bench-token-0123456789x"}})->status, 401);
  EXPECT_EQ(c.Get("/")->status, 401);
  EXPECT_EQ(web.post(R"({"kind": "ping"})").first, 401);
  EXPECT_EQ(c.Get("/api/state", {{"Authorization", "Bearer s3cret-bench-token-0123456789"}})->status, 200);
  EXPECT_EQ(c.Get("/api/state", {{"Cookie", "a=b; sta_token=s3cret-bench-token-0123456789"}})->status, 200);
  // Opening the page with ?token= hands the browser a cookie for the API and the stream.
  const auto page = c.Get("/?token=s3cret-bench-token-0123456789");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->get_header_value("Set-Cookie").find("HttpOnly"), std::string::npos);

  // Off loopback only with --allow-remote and a token; a token others can read is refused.
  auto refused = [&](const std::vector<std::string>& args, const std::string& why) {
    std::vector<std::string> a = {"console-web", "--domain", "167"};
    a.insert(a.end(), args.begin(), args.end());
    Process p(a, (dir / "refused.out").string(), (dir / "refused.err").string());
    EXPECT_EQ(p.wait(30s), 2) << p.err();
    EXPECT_NE(p.err().find(why), std::string::npos) << p.err();
  };
  refused({"--listen", "0.0.0.0:0"}, "is not a loopback address");
  refused({"--listen", "0.0.0.0:0", "--token-file", token.string()}, "is not a loopback address");
  refused({"--listen", "0.0.0.0:0", "--allow-remote"}, "--allow-remote needs --token-file");
  refused({"--listen", "127.0.0.1:99999"}, "is not a port");
  const fs::path open_token = dir / "open-token";
  std::ofstream(open_token) << "s3cret-bench-token-0123456789\n";
  ::chmod(open_token.c_str(), 0644);
  refused({"--token-file", open_token.string()}, "others may read it");
}

// GET /api/stream as far as its status: a refused one's JSON body, or the first chunk of a
// stream that was served (the read then stops).
std::pair<int, std::string> open_stream(const Web& web) {
  int status = 0;
  std::string body;
  auto c = web.client();
  c.Get("/api/stream", {}, [&](const httplib::Response& r) { status = r.status; return true; },
        [&](const char* data, size_t n) {
          body.append(data, n);
          return status != 200;
        });
  return {status, body};
}

// At most 8 event streams at once (each holds an HTTP thread): the 9th is 503, naming why; a
// stream that closes makes room again.
TEST(WebConsole, ANinthEventStreamIs503) {
  const fs::path dir = scratch_dir("web-streams");
  Web web(dir, "web", 178);  // no server needed: a stream opens with the snapshot regardless
  std::vector<std::unique_ptr<Stream>> streams;
  for (int i = 0; i < 8; ++i) streams.push_back(std::make_unique<Stream>(web));
  for (auto& s : streams) ASSERT_TRUE(wait_until([&] { return s->has("event: snapshot"); })) << s->tail() << web.proc->err();
  const auto [code, body] = open_stream(web);
  EXPECT_EQ(code, 503) << body;
  const auto j = json::parse(body, nullptr, false);
  EXPECT_NE(j.value("error", "").find("8 event streams are open already"), std::string::npos) << body;
  // The page's own requests are not streams: still served.
  EXPECT_EQ(web.client().Get("/api/state")->status, 200);
  streams.pop_back();  // its read ends at the next keep-alive; the console sees it gone at the one after
  std::pair<int, std::string> again;
  EXPECT_TRUE(wait_until([&] { return (again = open_stream(web)).first == 200; })) << again.first << " " << again.second;
  EXPECT_NE(again.second.find("event: snapshot"), std::string::npos) << again.second;
  for (auto& s : streams) s->stop.store(true);  // all end at their next keep-alive, not one after another
}

// At most 64 commands per server wait for their answers at once: the server stopped (SIGSTOP,
// so nothing is acknowledged and each waits out its lifespan, 30 s), the 65th is 429 naming
// the server, and nothing of it is sent. Once the server runs again, they are all answered and
// the server takes commands again.
TEST(WebConsole, A65thCommandWaitingForItsServerIs429) {
  Server s("web-busy", 170);
  s.start();
  Web web(s.dir, "web", s.domain);
  web.wait_for_server("egsed-web-busy");
  ASSERT_EQ(web.post(R"({"kind": "ping"})").first, 200);  // the lane to it is up and matched
  s.proc->signal(SIGSTOP);
  for (int i = 0; i < 64; ++i) {
    const auto [code, j] = web.post(R"({"kind": "ping"})", false);
    ASSERT_EQ(code, 202) << i << ": " << j.dump();
  }
  const auto [code, j] = web.post(R"({"kind": "ping"})", false);
  s.proc->signal(SIGCONT);
  EXPECT_EQ(code, 429) << j.dump();
  EXPECT_EQ(j.value("field", ""), "server_id") << j.dump();
  EXPECT_NE(j.value("error", "").find("64 commands to egsed-web-busy are already waiting for their answers"), std::string::npos)
      << j.dump();
  json list;
  EXPECT_TRUE(wait_until([&] {
    list = json::parse(web.client().Get("/api/commands")->body, nullptr, false);
    return list.is_array() && std::all_of(list.begin(), list.end(), [](const json& c) { return c.value("state", "") == "succeeded"; });
  })) << list.dump();
  EXPECT_EQ(list.size(), 65u) << "the refused command was recorded";
  EXPECT_EQ(web.post(R"({"kind": "ping"})").first, 200);
}

// A command to a server heard on the domain whose command reader has not matched this
// console's lane within --wait-server is 503 naming the server (stopped here: it cannot answer
// discovery), and nothing is recorded; once it runs again, the lane matches and commands go.
TEST(WebConsole, ACommandToAServerNotMatchedInTimeIs503) {
  Server s("web-nomatch", 179);
  s.start();
  Web web(s.dir, "web", s.domain, {}, 2.0);
  web.wait_for_server("egsed-web-nomatch");
  s.proc->signal(SIGSTOP);
  const auto [code, j] = web.post(R"({"kind": "ping"})");
  s.proc->signal(SIGCONT);
  EXPECT_EQ(code, 503) << j.dump();
  EXPECT_EQ(j.value("field", ""), "server_id") << j.dump();
  EXPECT_NE(j.value("error", "").find("server egsed-web-nomatch: its command reader has not matched this console within 2 s"),
            std::string::npos)
      << j.dump();
  EXPECT_EQ(json::parse(web.client().Get("/api/commands")->body).size(), 0u) << "a refused command was recorded as sent";
  std::pair<int, json> ping;
  EXPECT_TRUE(wait_until([&] { return (ping = web.post(R"({"kind": "ping"})")).first == 200; })) << ping.second.dump();
}

// The web console's wall clock, offset by the LD_PRELOAD shim (wall_clock_step.cpp) by the
// int64 nanoseconds in `file`, which set() rewrites in place (the shim maps it).
struct ShiftedClock {
  fs::path file;
  explicit ShiftedClock(fs::path f, int64_t offset_ns = 0) : file(std::move(f)) { set(offset_ns); }
  void set(int64_t offset_ns) const {
    const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT, 0644);
    ASSERT_GE(fd, 0) << file;
    ASSERT_EQ(::pwrite(fd, &offset_ns, sizeof offset_ns, 0), static_cast<ssize_t>(sizeof offset_ns));
    ::close(fd);
  }
  // A web console on this clock: the shim is in the environment of its process only (it
  // inherits it at its start). Under STA_SANITIZE, ASan would refuse a preloaded library ahead
  // of its runtime: its order check is turned off.
  [[nodiscard]] std::unique_ptr<Web> start_web(const Server& s) const {
    const char* asan = std::getenv("ASAN_OPTIONS");
    const std::string asan_before = asan ? asan : "";
    setenv("ASAN_OPTIONS", (asan_before + (asan_before.empty() ? "" : ":") + "verify_asan_link_order=0").c_str(), 1);
    setenv("LD_PRELOAD", STA_WALL_CLOCK_STEP_SO, 1);
    setenv("STA_TEST_WALL_OFFSET_FILE", file.c_str(), 1);
    auto web = std::make_unique<Web>(s.dir, "web", s.domain);
    unsetenv("LD_PRELOAD");
    unsetenv("STA_TEST_WALL_OFFSET_FILE");
    if (asan) setenv("ASAN_OPTIONS", asan_before.c_str(), 1);
    else unsetenv("ASAN_OPTIONS");
    return web;
  }
};

// The console judges an unacknowledged command's age by its own steady clock: a forward step
// of its wall clock (NTP, a VM resumed) does not call "not delivered: it will not run" a
// command that the server then runs. The server is stopped, so the command waits unacked.
TEST(WebConsole, AWallClockStepDoesNotExpireACommandWaitingForItsServer) {
  Server s("web-clock", 181);
  s.start();
  const ShiftedClock clock(s.dir / "wall-offset");
  const auto started = clock.start_web(s);
  Web& web = *started;
  auto step = [&](int64_t offset_ns) { clock.set(offset_ns); };
  web.wait_for_server("egsed-web-clock");
  ASSERT_EQ(web.post(R"({"kind": "ping"})").first, 200);
  s.proc->signal(SIGSTOP);
  const auto [code, sent] = web.post(R"({"kind": "ping"})", false);
  ASSERT_EQ(code, 202) << sent.dump();
  const std::string id = sent.value("command_id", "");
  const int64_t lifespans4 = 4 * std::chrono::nanoseconds(dds::kCommandLifespan).count();
  step(lifespans4);
  // The step took: a command sent now is stamped four lifespans on.
  const auto [code2, later] = web.post(R"({"kind": "get_status"})", false);
  ASSERT_EQ(code2, 202) << later.dump();
  EXPECT_GT(later.value("sent_ns", int64_t{0}) - sent.value("sent_ns", int64_t{0}), lifespans4 - 10'000'000'000) << later.dump();
  // The console follows a waiting command every 50 ms: well within this window it would have
  // expired it, had it judged the age by the wall clock.
  observe_for(2s);
  auto record = [&] { return json::parse(web.client().Get("/api/commands/" + id)->body, nullptr, false); };
  EXPECT_EQ(record().value("state", ""), "sent") << record().dump();
  s.proc->signal(SIGCONT);
  json rec;
  EXPECT_TRUE(wait_until([&] { return (rec = record()).value("settled", false); })) << rec.dump();
  EXPECT_EQ(rec.value("state", ""), "succeeded") << "the server ran it: " << rec.dump();
}

// A console whose clock runs ahead of the server's still takes the server's answers as its
// command's (they echo its sent_ns): before the echo it compared the server's stamps with its
// own send time, dropped every answer and called the command expired after 31 s.
TEST(WebConsole, AConsoleClockAheadOfTheServersStillGetsItsAnswers) {
  Server s("web-ahead", 192);
  s.start();
  const ShiftedClock clock(s.dir / "wall-offset", 10'000'000'000);
  const auto web = clock.start_web(s);
  web->wait_for_server("egsed-web-ahead");
  const auto [code, j] = web->post(R"({"kind": "ping"})");
  EXPECT_EQ(code, 200) << j.dump();
  EXPECT_EQ(j.value("state", ""), "succeeded") << j.dump();
}

// Constant-time compare and the listen parser, without a process.
TEST(WebConsole, TokenCompareAndListenAddress) {
  EXPECT_TRUE(console::web::constant_time_equal("abc", "abc"));
  EXPECT_FALSE(console::web::constant_time_equal("abc", "abd"));
  EXPECT_FALSE(console::web::constant_time_equal("abc", "abcd"));
  EXPECT_FALSE(console::web::constant_time_equal("", "a"));
  std::string err;
  EXPECT_EQ(console::web::parse_listen("127.0.0.1:8080", err), std::make_pair(std::string("127.0.0.1"), 8080));
  EXPECT_FALSE(console::web::parse_listen("8080", err));
  EXPECT_FALSE(console::web::parse_listen("bench.example:80", err));
  EXPECT_NE(err.find("not an IPv4 address"), std::string::npos) << err;
  EXPECT_TRUE(console::web::is_loopback("127.0.0.2"));
  EXPECT_FALSE(console::web::is_loopback("10.0.0.1"));
}

// Under DDS Security the web console's participants hold the identity it was started with. An
// observer's web console sees the server but cannot command it: claiming the operator's role,
// its permissions refuse the Command writer (403 with the DDS error); as an observer it has no
// writer (403). The server executes nothing of it; an operator's web console then commands it.
TEST(WebConsoleSecurity, AnObserversMotionCommandIsNeverExecuted) {
  Server s("web-sec", 168);
  const fs::path pki = s.dir / "pki";
  const std::string script = "bash " + std::string(STA_SOURCE_DIR) + "/scripts/dds-security.sh " + pki.string() + " >/dev/null";
  ASSERT_EQ(std::system(script.c_str()), 0);
  const std::string secure_xml = std::string(STA_SOURCE_DIR) + "/config/dds/loopback-secure.xml";
  s.edit_config("  config: [^\\n]*loopback.xml", "  config: " + secure_xml + "\n  security: required");
  setenv("STA_DDS_SECURITY_DIR", pki.c_str(), 1);  // the XML's ${...}, read in every child
  setenv("STA_DDS_IDENTITY", "server", 1);
  s.start();
  const std::string move = R"({"kind": "move", "params": {"target": "bit_carousel", "viewpoint": "far"}, "server_id": "egsed-web-sec"})";
  json before;
  for (const char* role : {"operator", "observer"}) {
    setenv("STA_DDS_IDENTITY", "observer", 1);
    Web web(s.dir, std::string("observer-as-") + role, s.domain, {"--dds-config", secure_xml, "--role", role});
    before = web.wait_for_server("egsed-web-sec");
    ASSERT_TRUE(before.is_object());
    EXPECT_EQ(before.value("dds_security", "").rfind("on:", 0), 0u) << before.dump();
    const auto [code, j] = web.post(move);
    EXPECT_EQ(code, 403) << j.dump() << web.proc->err();
    EXPECT_NE(j.value("error", "").find(std::string(role) == "operator" ? "Not Allowed By Security" : "the observer role sends no commands"),
              std::string::npos)
        << j.dump();
    EXPECT_EQ(json::parse(web.client().Get("/api/commands")->body).size(), 0u) << "a refused command was recorded as sent";
  }
  setenv("STA_DDS_IDENTITY", "operator", 1);
  Web op(s.dir, "operator", s.domain, {"--dds-config", secure_xml, "--role", "operator"});
  op.wait_for_server("egsed-web-sec");
  const auto [code, set] = op.post(R"({"kind": "set_exposure", "params": {"exposure_us": 1000}, "server_id": "egsed-web-sec"})");
  EXPECT_EQ(code, 200) << set.dump() << op.proc->err();
  EXPECT_EQ(set.value("state", ""), "succeeded") << set.dump();
  json after;
  EXPECT_TRUE(wait_until([&] {
    after = json::parse(op.client().Get("/api/state")->body)["servers"]["egsed-web-sec"]["status"];
    return after.is_object() && after.value("commands_executed", 0) > before.value("commands_executed", 0);
  })) << after.dump();
  // The operator's set_exposure is all it executed (jobs count, immediate kinds do not): no
  // move came in (the server logs every command it takes: "command ID from CONSOLE (ROLE): KIND"),
  // and the arm never left idle.
  EXPECT_EQ(after.value("commands_executed", 0), before.value("commands_executed", 0) + 1) << after.dump();
  EXPECT_EQ(after.value("arm_state", ""), "idle") << after.dump();
  EXPECT_EQ(s.log().find("): move"), std::string::npos) << s.log();
  EXPECT_NE(s.log().find("(operator): set_exposure"), std::string::npos) << s.log();
}

}  // namespace
}  // namespace sta::test
