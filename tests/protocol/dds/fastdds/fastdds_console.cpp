#include "tests/protocol/dds/fastdds/fastdds_console.hpp"
#include "tests/support/wait.hpp"

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <chrono>
#include <stdexcept>

namespace sta::fastdds {
namespace {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;

// The QoS of each topic as docs/consoles.md lists it (the server's are in
// protocol/dds/messages.cpp): a reader must ask no more than the server's writer offers.
struct TopicQos {
  bool reliable;
  bool transient_local;
  int depth;  // keep-last depth
};

fdds::DataReaderQos reader_qos(const TopicQos& t) {
  fdds::DataReaderQos q = fdds::DATAREADER_QOS_DEFAULT;
  q.reliability().kind = t.reliable ? fdds::RELIABLE_RELIABILITY_QOS : fdds::BEST_EFFORT_RELIABILITY_QOS;
  q.durability().kind = t.transient_local ? fdds::TRANSIENT_LOCAL_DURABILITY_QOS : fdds::VOLATILE_DURABILITY_QOS;
  q.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
  q.history().depth = t.depth;
  q.data_sharing().off();
  return q;
}

// A generated type registered without XTypes type information: Cyclone 0.10 drops a whole
// endpoint announcement that carries PID_TYPE_INFORMATION (0x75), silently, so nothing
// would match (shared/FIELD-NOTES.md, docs/consoles.md).
template <class PubSub>
fdds::TypeSupport plain_type() {
  fdds::TypeSupport t(new PubSub());
  t->auto_fill_type_information(false);
  t->auto_fill_type_object(false);
  return t;
}

template <class PubSub>
class InboxListener : public fdds::DataReaderListener {
 public:
  explicit InboxListener(Inbox<typename PubSub::type>& inbox) : inbox_(inbox) {}
  void on_data_available(fdds::DataReader* reader) override {
    typename PubSub::type sample;
    fdds::SampleInfo info;
    while (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data) inbox_.push(sample);
  }

 private:
  Inbox<typename PubSub::type>& inbox_;
};

}  // namespace

struct Console::Impl {
  fdds::DomainParticipant* participant = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::Publisher* publisher = nullptr;
  fdds::DataWriter* commands = nullptr;
  std::vector<std::unique_ptr<fdds::DataReaderListener>> listeners;

  fdds::Topic* topic(const char* name, fdds::TypeSupport type) {
    if (type.register_type(participant) != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error(std::string("fastdds: cannot register type for ") + name);
    fdds::Topic* t = participant->create_topic(name, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    if (!t) throw std::runtime_error(std::string("fastdds: cannot create topic ") + name);
    return t;
  }

  template <class PubSub>
  void subscribe(const char* name, const TopicQos& qos, Inbox<typename PubSub::type>& inbox) {
    fdds::Topic* t = topic(name, plain_type<PubSub>());
    auto listener = std::make_unique<InboxListener<PubSub>>(inbox);
    if (!subscriber->create_datareader(t, reader_qos(qos), listener.get()))
      throw std::runtime_error(std::string("fastdds: cannot create a reader of ") + name);
    listeners.push_back(std::move(listener));
  }

  ~Impl() {
    if (!participant) return;
    participant->delete_contained_entities();  // readers first: no listener runs after this
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  }
};

Console::Console(const ConsoleOptions& options) : impl_(std::make_unique<Impl>()), options_(options) {
  fdds::DomainParticipantQos pq = fdds::PARTICIPANT_QOS_DEFAULT;
  pq.name(options.console_id);
  pq.transport().use_builtin_transports = false;  // no shared memory, no default UDP on every interface
  auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
  udp->interfaceWhiteList.emplace_back("127.0.0.1");
  udp->receiveBufferSize = 4 * 1024 * 1024;  // images arrive as bursts of 62000-byte fragments
  udp->sendBufferSize = 1024 * 1024;
  pq.transport().user_transports.push_back(udp);
  pq.wire_protocol().participant_id = options.participant_id;
  for (int i = 0; i <= options.max_peer_index; ++i) {
    Locator_t peer;
    IPLocator::setIPv4(peer, 127, 0, 0, 1);
    peer.port = discovery_unicast_port(options.domain, i);
    pq.wire_protocol().builtin.initialPeersList.push_back(peer);
  }
  impl_->participant = fdds::DomainParticipantFactory::get_instance()->create_participant(options.domain, pq);
  if (!impl_->participant)
    throw std::runtime_error("fastdds: cannot create a participant on domain " + std::to_string(options.domain) +
                             " with participant id " + std::to_string(options.participant_id));
  impl_->subscriber = impl_->participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  impl_->publisher = impl_->participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  if (!impl_->subscriber || !impl_->publisher) throw std::runtime_error("fastdds: cannot create a publisher/subscriber");

  using namespace sta::dds;
  impl_->subscribe<StatusPubSubType>("sta_Status", {true, true, 1}, status);
  impl_->subscribe<TelemetryPubSubType>("sta_Telemetry", {false, false, 1}, telemetry);
  impl_->subscribe<EventPubSubType>("sta_Event", {true, true, 200}, events);
  impl_->subscribe<ImagePubSubType>("sta_Image", {true, false, 2}, images);
  impl_->subscribe<CommandAckPubSubType>("sta_CommandAck", {true, true, 256}, acks);
  impl_->subscribe<CommandResultPubSubType>("sta_CommandResult", {true, true, 256}, results);

  fdds::DataWriterQos wq = fdds::DATAWRITER_QOS_DEFAULT;
  wq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
  // As docs/consoles.md asks: transient-local with a 30 s lifespan (the server's reader asks
  // for transient-local, so a volatile writer would not match it).
  wq.durability().kind = fdds::TRANSIENT_LOCAL_DURABILITY_QOS;
  wq.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
  wq.history().depth = 64;
  wq.lifespan().duration = eprosima::fastrtps::Duration_t(30, 0);
  wq.data_sharing().off();
  impl_->commands =
      impl_->publisher->create_datawriter(impl_->topic("sta_Command", plain_type<CommandPubSubType>()), wq, nullptr);
  if (!impl_->commands) throw std::runtime_error("fastdds: cannot create the sta_Command writer");
}

Console::~Console() = default;

bool Console::wait_for_server(std::chrono::milliseconds timeout) {
  return sta::test::wait_until(
      [&] {
        fdds::PublicationMatchedStatus st;
        impl_->commands->get_publication_matched_status(st);
        return st.current_count > 0;
      },
      timeout, std::chrono::milliseconds(20));
}

std::string Console::send(const std::string& kind, const std::string& params_json) {
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  sta::dds::Command c;
  c.command_id(options_.console_id + ":" + std::to_string(std::chrono::duration_cast<std::chrono::nanoseconds>(now).count()) +
               ":" + std::to_string(++counter_));
  c.console_id(options_.console_id);
  c.kind(kind);
  c.params_json(params_json);
  c.sent_ns(std::chrono::duration_cast<std::chrono::nanoseconds>(now).count());
  if (!impl_->commands->write(&c)) throw std::runtime_error("fastdds: writing command " + c.command_id() + " failed");
  return c.command_id();
}

std::optional<sta::dds::CommandResult> Console::wait_result(const std::string& command_id,
                                                            std::chrono::milliseconds timeout) {
  return results.wait_for([&](const sta::dds::CommandResult& r) { return r.command_id() == command_id; }, timeout);
}

std::optional<sta::dds::CommandAck> Console::wait_ack(const std::string& command_id, std::chrono::milliseconds timeout) {
  return acks.wait_for([&](const sta::dds::CommandAck& a) { return a.command_id() == command_id; }, timeout);
}

}  // namespace sta::fastdds
