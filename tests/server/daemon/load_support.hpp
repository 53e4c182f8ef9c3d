// What the load and soak tests share: many consoles (each a DDS participant of its own, in
// this process) sending a mix of command kinds to one sta-egsed, an independent tally of every
// answer the server publishes, latency percentiles per kind, and a process's memory, file
// descriptors and threads read from /proc.
#pragma once

#include "protocol/dds/messages.hpp"
#include "server/console/client.hpp"

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

namespace sta::test {

inline std::string loopback_dds_config() { return std::string(STA_SOURCE_DIR) + "/config/dds/loopback.xml"; }

// One command a console sent, and what it saw of the answers (wall-clock ns).
struct Sent {
  std::string kind, id;
  int console = 0;
  int64_t sent_ns = 0, ack_ns = 0, result_ns = 0;
  bool accepted = false, timed_out = false, lost = false;
  std::string outcome, error;
};

struct Step {
  std::string kind;
  nlohmann::json params = nlohmann::json::object();
};

// Every CommandAck and CommandResult the server publishes, counted by command id, from a
// participant of its own with keep-all readers (a console keeps only the first answer of an
// id; this counts them all, so an answer published twice is seen).
class AnswerTally {
 public:
  explicit AnswerTally(uint32_t domain)
      : participant_(domain, loopback_dds_config()),
        acks_(participant_, dds::TopicTraits<dds::CommandAck>::qos().keep_all()),
        results_(participant_, dds::TopicTraits<dds::CommandResult>::qos().keep_all()),
        thread_([this] { loop(); }) {}
  ~AnswerTally() {
    stop_ = true;
    thread_.join();
  }
  AnswerTally(const AnswerTally&) = delete;
  AnswerTally& operator=(const AnswerTally&) = delete;

  struct Count {
    int acks = 0, results = 0, duplicates = 0;
  };
  [[nodiscard]] std::map<std::string, Count> counts() const {
    std::lock_guard lock(mutex_);
    return counts_;
  }
  [[nodiscard]] size_t answers_for(const std::set<std::string>& ids) const {
    std::lock_guard lock(mutex_);
    size_t n = 0;
    for (const auto& id : ids)
      if (const auto it = counts_.find(id); it != counts_.end()) n += static_cast<size_t>(it->second.acks + it->second.results);
    return n;
  }

 private:
  void loop() {
    while (!stop_) {
      auto a = acks_.wait_take(std::chrono::milliseconds(50), 4096);
      auto r = results_.take(4096);
      std::lock_guard lock(mutex_);
      for (const auto& x : a) {
        ++counts_[x.command_id].acks;
        counts_[x.command_id].duplicates += x.duplicate;
      }
      for (const auto& x : r) {
        ++counts_[x.command_id].results;
        counts_[x.command_id].duplicates += x.duplicate;
      }
    }
  }

  dds::Participant participant_;
  dds::Reader<dds::CommandAck> acks_;
  dds::Reader<dds::CommandResult> results_;
  mutable std::mutex mutex_;
  std::map<std::string, Count> counts_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// `consoles` consoles, each its own participant and thread, each sending `steps` commands one
// after the other (the next when the previous one is answered), all starting together once
// every console sees the server. plan(console, k) is the k-th command of a console; `done`
// (optional) counts the commands answered so far, for a caller sampling while they run.
inline std::vector<Sent> run_consoles(uint32_t domain, int consoles, int steps, const std::function<Step(int, int)>& plan,
                                      std::chrono::milliseconds answer_timeout, std::atomic<int>* done = nullptr) {
  std::vector<std::vector<Sent>> per(static_cast<size_t>(consoles));
  std::mutex m;
  std::condition_variable cv;
  int ready = 0, failed = 0;
  std::vector<std::thread> threads;
  for (int c = 0; c < consoles; ++c)
    threads.emplace_back([&, c] {
      console::Client client(domain, loopback_dds_config());
      const bool up = client.wait_for_server(std::chrono::seconds(120));
      {
        std::unique_lock lock(m);
        ++ready;
        failed += !up;
        cv.notify_all();
        cv.wait(lock, [&] { return ready == consoles; });
      }
      if (!up) return;
      auto& out = per[static_cast<size_t>(c)];
      for (int k = 0; k < steps; ++k) {
        const Step s = plan(c, k);
        Sent x;
        x.kind = s.kind;
        x.console = c;
        x.id = client.send(s.kind, s.params);
        x.sent_ns = client.sent_ns(x.id);
        const console::Outcome o = client.await(x.id, answer_timeout);
        x.ack_ns = o.ack_received_ns;
        x.result_ns = o.result_received_ns;
        x.accepted = o.ack && o.ack->accepted;
        x.timed_out = o.timed_out;
        x.lost = o.lost.has_value();
        x.outcome = o.result ? dds::to_string(o.result->outcome) : o.ack && !o.ack->accepted ? "rejected" : "none";
        x.error = o.result ? o.result->error : o.ack ? o.ack->reason : "";
        out.push_back(x);
        if (done) ++*done;
      }
    });
  for (auto& t : threads) t.join();
  if (failed > 0) throw std::runtime_error(fmt::format("{} of {} consoles never saw the server", failed, consoles));
  std::vector<Sent> all;
  for (auto& v : per) all.insert(all.end(), v.begin(), v.end());
  return all;
}

// The q-quantile (0-1) of v by the nearest-rank rule (p100 is the maximum).
inline double quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const auto rank = static_cast<size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::min(v.size() - 1, rank == 0 ? 0 : rank - 1)];
}

// Latency per kind (ms, from the console's send to its receipt): ack and result, p50 / p95 /
// p99 / max, as a Markdown table.
inline std::string latency_table(const std::vector<Sent>& sent) {
  std::map<std::string, std::pair<std::vector<double>, std::vector<double>>> by;
  for (const auto& s : sent) {
    auto& [ack, res] = by[s.kind];
    if (s.ack_ns > 0) ack.push_back(static_cast<double>(s.ack_ns - s.sent_ns) / 1e6);
    if (s.result_ns > 0) res.push_back(static_cast<double>(s.result_ns - s.sent_ns) / 1e6);
  }
  std::string t = "| kind | n | ack p50 / p95 / p99 / max [ms] | result p50 / p95 / p99 / max [ms] |\n|---|---|---|---|\n";
  auto cell = [](const std::vector<double>& v) {
    return fmt::format("{:.1f} / {:.1f} / {:.1f} / {:.1f}", quantile(v, 0.5), quantile(v, 0.95), quantile(v, 0.99), quantile(v, 1.0));
  };
  for (const auto& [kind, v] : by) t += fmt::format("| {} | {} | {} | {} |\n", kind, v.second.size(), cell(v.first), cell(v.second));
  return t;
}

// A process's resident memory, open file descriptors and threads, from /proc/PID.
struct ProcUsage {
  long rss_kb = -1;
  int fds = -1, threads = -1;
};
inline ProcUsage proc_usage(int pid) {
  ProcUsage u;
  const std::string base = "/proc/" + std::to_string(pid);
  std::ifstream status(base + "/status");
  std::string key;
  while (status >> key) {
    if (key == "VmRSS:") status >> u.rss_kb;
    else if (key == "Threads:") status >> u.threads;
    std::getline(status, key);
  }
  std::error_code ec;
  int n = 0;
  for (auto it = std::filesystem::directory_iterator(base + "/fd", ec); !ec && it != std::filesystem::directory_iterator();
       it.increment(ec))
    ++n;
  if (!ec) u.fds = n;
  return u;
}

}  // namespace sta::test
