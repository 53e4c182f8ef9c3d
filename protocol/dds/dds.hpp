// A thin C++ layer over the Cyclone DDS C API: RAII handles, typed errors, typed topics.
// Each message type M has a TopicTraits<M> (protocol/dds/messages.hpp) that names its
// generated C type, its topic name, its QoS (qos() for readers, writer_qos() for writers)
// and converts between the two forms.
#pragma once

#include <dds/dds.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace sta::dds {

// Every failing dds_* call becomes a DdsError carrying the call, the code and Cyclone's text.
class DdsError : public std::runtime_error {
 public:
  DdsError(const std::string& what, dds_return_t code);
  [[nodiscard]] dds_return_t code() const { return code_; }

 private:
  dds_return_t code_;
};

// Throws DdsError when rc < 0; returns rc otherwise (entity handles are positive).
dds_return_t check(dds_return_t rc, const std::string& what);

dds_duration_t to_duration(std::chrono::nanoseconds d);
int64_t now_ns();  // wall clock (ns since the epoch), the stamp every sample carries

// Owns one entity handle; dds_delete on destruction deletes its children too.
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t handle) : handle_(handle) {}
  ~Entity() { reset(); }
  Entity(Entity&& o) noexcept : handle_(std::exchange(o.handle_, 0)) {}
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      reset();
      handle_ = std::exchange(o.handle_, 0);
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;

  [[nodiscard]] dds_entity_t handle() const { return handle_; }
  void reset();

 private:
  dds_entity_t handle_ = 0;
};

// Owned QoS object with the policies this project uses.
class Qos {
 public:
  Qos();
  ~Qos();
  Qos(Qos&& o) noexcept : qos_(std::exchange(o.qos_, nullptr)) {}
  Qos& operator=(Qos&& o) noexcept {
    std::swap(qos_, o.qos_);
    return *this;
  }
  Qos(const Qos&) = delete;
  Qos& operator=(const Qos&) = delete;

  Qos& reliable(std::chrono::milliseconds max_blocking = std::chrono::milliseconds(1000));
  Qos& best_effort();
  Qos& volatile_durability();
  Qos& transient_local();
  Qos& keep_last(int depth);
  Qos& keep_all();
  // Samples expire this long after they were written: dropped from the writer's history
  // (never sent to a reader that matches later) and from readers' caches.
  Qos& lifespan(std::chrono::nanoseconds d);
  // A reader that does not receive what its own participant writes (a server looking for
  // other servers on its own Status topic).
  Qos& ignore_local();
  // One partition (a reader or writer in it matches only endpoints in it; "" is the default).
  // Under DDS Security a partition is what permissions can restrict per role (docs/protocol.md).
  Qos& partition(const std::string& name);
  [[nodiscard]] const dds_qos_t* get() const { return qos_; }

 private:
  dds_qos_t* qos_;
};

// A DDS domain created with an explicit Cyclone configuration (XML text). Shared by every
// participant of the process on that domain id.
class Domain;

// Whether a Cyclone configuration (XML text) turns DDS Security on: a <Security> (or the older
// <DDSSecurity>) element outside comments.
bool config_enables_security(const std::string& xml);

class Participant {
 public:
  // config_file: a Cyclone XML file; empty = Cyclone's defaults (CYCLONEDDS_URI).
  Participant(uint32_t domain_id, const std::string& config_file);
  [[nodiscard]] dds_entity_t handle() const { return participant_.handle(); }
  [[nodiscard]] uint32_t domain_id() const { return domain_id_; }
  // DDS Security on for this participant (its configuration file says so).
  [[nodiscard]] bool secure() const { return secure_; }

 private:
  uint32_t domain_id_;
  bool secure_ = false;
  std::shared_ptr<Domain> domain_;
  Entity participant_;
};

template <class M>
struct TopicTraits;  // specialised per message in messages.hpp

template <class M>
class Topic {
 public:
  explicit Topic(const Participant& p)
      : topic_(check(dds_create_topic(p.handle(), TopicTraits<M>::descriptor(), TopicTraits<M>::name, nullptr, nullptr),
                     std::string("dds_create_topic ") + TopicTraits<M>::name)) {}
  [[nodiscard]] dds_entity_t handle() const { return topic_.handle(); }

 private:
  Entity topic_;
};

struct PublicationMatch {
  uint32_t current = 0;
  uint32_t total = 0;
};

template <class M>
class Writer {
 public:
  explicit Writer(const Participant& p) : Writer(p, TopicTraits<M>::writer_qos()) {}
  Writer(const Participant& p, const Qos& qos)
      : topic_(p), writer_(check(dds_create_writer(p.handle(), topic_.handle(), qos.get(), nullptr),
                                 std::string("dds_create_writer ") + TopicTraits<M>::name)) {}

  void write(const M& m) {
    auto sample = TopicTraits<M>::to_c(m);  // points into m; dds_write serialises it before returning
    check(dds_write(writer_.handle(), &sample.c), std::string("dds_write ") + TopicTraits<M>::name);
  }

  [[nodiscard]] PublicationMatch matched() const {
    dds_publication_matched_status_t st{};
    check(dds_get_publication_matched_status(writer_.handle(), &st), "dds_get_publication_matched_status");
    return {st.current_count, st.total_count};
  }
  // Waits until at least `n` readers match (the first samples can be lost to discovery races).
  bool wait_for_readers(uint32_t n, std::chrono::milliseconds timeout) const;
  [[nodiscard]] dds_entity_t handle() const { return writer_.handle(); }

 private:
  Topic<M> topic_;
  Entity writer_;
};

// The C samples a reader takes into, kept for the reader's life, so that Cyclone deserialises
// each sample into memory it has used before. A loan (dds_take with null buffers) has its
// contents freed when it is returned: every 10 MB image then landed in fresh pages, and their
// first-touch faults made one take cost about 50 times the copy itself on these machines
// (docs/protocol.md, sta_Image). One mutex: a reader may be taken from several threads.
class SampleStore {
 public:
  explicit SampleStore(const dds_topic_descriptor_t* desc) : desc_(desc) {}
  ~SampleStore();
  SampleStore(const SampleStore&) = delete;
  SampleStore& operator=(const SampleStore&) = delete;

  // Takes up to `max` samples and calls f(const void* c_sample) for each valid one (not for
  // disposals); returns how many were taken, valid or not.
  template <class F>
  size_t take(dds_entity_t reader, size_t max, F&& f) {
    std::lock_guard lock(mutex_);
    const size_t n = take_locked(reader, max);
    for (size_t i = 0; i < n; ++i)
      if (infos_[i].valid_data) f(static_cast<const void*>(samples_[i]));
    return n;
  }

 private:
  size_t take_locked(dds_entity_t reader, size_t max);
  const dds_topic_descriptor_t* desc_;
  std::mutex mutex_;
  std::vector<void*> samples_;
  std::vector<dds_sample_info_t> infos_;
};

class WaitSet {
 public:
  explicit WaitSet(const Participant& p);
  void attach(dds_entity_t entity, dds_attach_t token);
  // Returns the tokens of the triggered entities; empty on timeout.
  std::vector<dds_attach_t> wait(std::chrono::nanoseconds timeout);

 private:
  Entity ws_;
};

// Wakes a waitset from another thread (shutdown, new work).
class GuardCondition {
 public:
  explicit GuardCondition(const Participant& p);
  void trigger();
  void reset();
  [[nodiscard]] dds_entity_t handle() const { return gc_.handle(); }

 private:
  Entity gc_;
};

template <class M>
class Reader {
 public:
  explicit Reader(const Participant& p) : Reader(p, TopicTraits<M>::qos()) {}
  Reader(const Participant& p, const Qos& qos)
      : topic_(p),
        reader_(check(dds_create_reader(p.handle(), topic_.handle(), qos.get(), nullptr),
                      std::string("dds_create_reader ") + TopicTraits<M>::name)),
        condition_(check(dds_create_readcondition(reader_.handle(), DDS_ANY_STATE), "dds_create_readcondition")),
        waitset_(p),
        store_(std::make_unique<SampleStore>(TopicTraits<M>::descriptor())) {
    waitset_.attach(condition_.handle(), 0);
  }

  // Everything in the cache now, converted; invalid samples (disposals) are skipped.
  std::vector<M> take(size_t max = 64) {
    std::vector<M> out;
    store_->take(reader_.handle(), max, [&](const void* c) { out.push_back(TopicTraits<M>::from_c(*static_cast<const C*>(c))); });
    return out;
  }
  // Takes the oldest sample into `m`, reusing m's buffers (strings, image bytes): a consumer
  // that keeps `m` between calls copies each frame into warm memory. False when none is left.
  bool take_one(M& m) {
    for (;;) {
      bool got = false;
      if (store_->take(reader_.handle(), 1, [&](const void* c) {
            TopicTraits<M>::from_c(*static_cast<const C*>(c), m);
            got = true;
          }) == 0)
        return false;
      if (got) return true;  // otherwise a disposal was taken: look further
    }
  }
  // Blocks until the cache holds data (or the timeout).
  void wait(std::chrono::nanoseconds timeout) { waitset_.wait(timeout); }
  // Blocks until data arrives (or the timeout), then takes it.
  std::vector<M> wait_take(std::chrono::nanoseconds timeout, size_t max = 64) {
    auto got = take(max);
    if (!got.empty()) return got;
    wait(timeout);
    return take(max);
  }
  [[nodiscard]] dds_entity_t handle() const { return reader_.handle(); }
  // A read condition that stays triggered while the cache holds samples (for a shared WaitSet).
  [[nodiscard]] dds_entity_t condition() const { return condition_.handle(); }

 private:
  using C = typename TopicTraits<M>::C;
  Topic<M> topic_;
  Entity reader_;
  Entity condition_;
  WaitSet waitset_;
  std::unique_ptr<SampleStore> store_;  // on the heap: the Reader stays movable
};

bool wait_for_publication_match(dds_entity_t writer, uint32_t n, std::chrono::milliseconds timeout);

template <class M>
bool Writer<M>::wait_for_readers(uint32_t n, std::chrono::milliseconds timeout) const {
  return wait_for_publication_match(writer_.handle(), n, timeout);
}

}  // namespace sta::dds
