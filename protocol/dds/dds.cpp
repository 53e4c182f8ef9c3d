#include "protocol/dds/dds.hpp"

#include <cstring>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

namespace sta::dds {

DdsError::DdsError(const std::string& what, dds_return_t code)
    : std::runtime_error(what + ": " + dds_strretcode(code) + " (" + std::to_string(code) + ")"), code_(code) {}

dds_return_t check(dds_return_t rc, const std::string& what) {
  if (rc < 0) throw DdsError(what, rc);
  return rc;
}

dds_duration_t to_duration(std::chrono::nanoseconds d) { return d.count() < 0 ? 0 : static_cast<dds_duration_t>(d.count()); }

int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void Entity::reset() {
  // A child already deleted with its parent answers BAD_PARAMETER/ALREADY_DELETED: nothing to do.
  if (handle_ > 0) dds_delete(handle_);
  handle_ = 0;
}

Qos::Qos() : qos_(dds_create_qos()) {}
Qos::~Qos() {
  if (qos_ != nullptr) dds_delete_qos(qos_);
}
Qos& Qos::reliable(std::chrono::milliseconds max_blocking) {
  dds_qset_reliability(qos_, DDS_RELIABILITY_RELIABLE, to_duration(max_blocking));
  return *this;
}
Qos& Qos::best_effort() {
  dds_qset_reliability(qos_, DDS_RELIABILITY_BEST_EFFORT, 0);
  return *this;
}
Qos& Qos::volatile_durability() {
  dds_qset_durability(qos_, DDS_DURABILITY_VOLATILE);
  return *this;
}
Qos& Qos::transient_local() {
  dds_qset_durability(qos_, DDS_DURABILITY_TRANSIENT_LOCAL);
  return *this;
}
Qos& Qos::keep_last(int depth) {
  dds_qset_history(qos_, DDS_HISTORY_KEEP_LAST, depth);
  // Transient-local writers serve late joiners from this history.
  dds_qset_durability_service(qos_, 0, DDS_HISTORY_KEEP_LAST, depth, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED,
                              DDS_LENGTH_UNLIMITED);
  return *this;
}
Qos& Qos::keep_all() {
  dds_qset_history(qos_, DDS_HISTORY_KEEP_ALL, 0);
  return *this;
}
Qos& Qos::lifespan(std::chrono::nanoseconds d) {
  dds_qset_lifespan(qos_, d.count());
  return *this;
}
Qos& Qos::ignore_local() {
  dds_qset_ignorelocal(qos_, DDS_IGNORELOCAL_PARTICIPANT);
  return *this;
}

Qos& Qos::partition(const std::string& name) {
  dds_qset_partition1(qos_, name.c_str());
  return *this;
}

bool config_enables_security(const std::string& xml) {
  std::string text;
  for (size_t i = 0; i < xml.size();) {
    if (xml.compare(i, 4, "<!--") == 0) {
      const size_t end = xml.find("-->", i + 4);
      if (end == std::string::npos) break;
      i = end + 3;
    } else {
      text += xml[i++];
    }
  }
  for (const std::string tag : {"<Security", "<DDSSecurity"})
    for (size_t at = text.find(tag); at != std::string::npos; at = text.find(tag, at + 1)) {
      const char next = at + tag.size() < text.size() ? text[at + tag.size()] : '\0';
      if (next == '>' || next == ' ' || next == '\n' || next == '\t' || next == '\r') return true;
    }
  return false;
}

// One explicit domain per id and process: dds_create_domain refuses a second one.
class Domain {
 public:
  Domain(uint32_t id, std::string config) : config_(std::move(config)) {
    handle_ = Entity(check(dds_create_domain(id, config_.c_str()), "dds_create_domain " + std::to_string(id)));
  }
  [[nodiscard]] const std::string& config() const { return config_; }

 private:
  std::string config_;
  Entity handle_;
};

namespace {

std::string read_config(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw DdsError("cannot read Cyclone configuration '" + file + "'", DDS_RETCODE_BAD_PARAMETER);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::shared_ptr<Domain> acquire_domain(uint32_t id, const std::string& config_file) {
  static std::mutex mutex;
  static std::map<uint32_t, std::weak_ptr<Domain>> domains;
  const std::string config = read_config(config_file);
  std::lock_guard lock(mutex);
  if (auto existing = domains[id].lock()) {
    if (existing->config() != config)
      throw DdsError("domain " + std::to_string(id) + " already open in this process with another configuration than '" +
                         config_file + "'",
                     DDS_RETCODE_PRECONDITION_NOT_MET);
    return existing;
  }
  auto d = std::make_shared<Domain>(id, config);
  domains[id] = d;
  return d;
}

}  // namespace

Participant::Participant(uint32_t domain_id, const std::string& config_file)
    : domain_id_(domain_id), domain_(config_file.empty() ? nullptr : acquire_domain(domain_id, config_file)) {
  secure_ = domain_ != nullptr && config_enables_security(domain_->config());
  participant_ = Entity(check(dds_create_participant(domain_id, nullptr, nullptr),
                              "dds_create_participant on domain " + std::to_string(domain_id)));
}

SampleStore::~SampleStore() {
  for (void* s : samples_) dds_sample_free(s, desc_, DDS_FREE_ALL);
}

size_t SampleStore::take_locked(dds_entity_t reader, size_t max) {
  while (samples_.size() < max) {
    void* s = dds_alloc(desc_->m_size);
    std::memset(s, 0, desc_->m_size);
    samples_.push_back(s);
  }
  infos_.resize(samples_.size());
  // Caller-owned buffers: Cyclone reuses their strings and sequences when they are large enough.
  const dds_return_t n = check(dds_take(reader, samples_.data(), infos_.data(), max, static_cast<uint32_t>(max)), "dds_take");
  return static_cast<size_t>(n);
}

WaitSet::WaitSet(const Participant& p) : ws_(check(dds_create_waitset(p.handle()), "dds_create_waitset")) {}

void WaitSet::attach(dds_entity_t entity, dds_attach_t token) {
  check(dds_waitset_attach(ws_.handle(), entity, token), "dds_waitset_attach");
}

std::vector<dds_attach_t> WaitSet::wait(std::chrono::nanoseconds timeout) {
  std::vector<dds_attach_t> triggered(16);
  const dds_return_t n = check(dds_waitset_wait(ws_.handle(), triggered.data(), triggered.size(), to_duration(timeout)),
                               "dds_waitset_wait");
  triggered.resize(std::min(static_cast<size_t>(n), triggered.size()));
  return triggered;
}

GuardCondition::GuardCondition(const Participant& p)
    : gc_(check(dds_create_guardcondition(p.handle()), "dds_create_guardcondition")) {}
void GuardCondition::trigger() { check(dds_set_guardcondition(gc_.handle(), true), "dds_set_guardcondition"); }
void GuardCondition::reset() { check(dds_set_guardcondition(gc_.handle(), false), "dds_set_guardcondition"); }

bool wait_for_publication_match(dds_entity_t writer, uint32_t n, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    dds_publication_matched_status_t st{};
    check(dds_get_publication_matched_status(writer, &st), "dds_get_publication_matched_status");
    if (st.current_count >= n) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace sta::dds
