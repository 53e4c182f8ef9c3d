<?xml version="1.0" encoding="UTF-8"?>
<!-- Loopback-only Cyclone DDS configuration for tests and single-host use: nothing leaves
     127.0.0.1. Multicast is off on lo, so discovery uses the unicast peer with participant
     indices (20, not the default 9, so a test host can run about twenty participants).
     Large samples (5 MP 16-bit images, 10 MB): 4 MB socket buffers (this kernel's rmem_max),
     62000-byte fragments and a 16 MB writer history high-water mark; with the defaults,
     ddsperf moved 4 MB samples about 15 times slower (shared/FIELD-NOTES.md).
     WhcAdaptive off: the adaptive mark starts at 30 KiB and drops on every retransmit, and
     with it ddsperf moved 10 MB samples at a median 46/s against 73/s without (sta_Image about
     the same either way); NackDelay 10 ms instead of 100 ms: a lost fragment on loopback is
     asked for again at once instead of stalling the writer (docs/figures.md, bench-daemon). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
      <FragmentSize>62000B</FragmentSize>
    </General>
    <Discovery>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="4MB"/>
      <SocketSendBufferSize min="4MB"/>
      <Watermarks>
        <WhcHigh>16MB</WhcHigh>
        <WhcAdaptive>false</WhcAdaptive>
      </Watermarks>
      <NackDelay>10ms</NackDelay>
    </Internal>
    <Tracing>
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
