<?xml version="1.0" encoding="UTF-8"?>
<!-- Bench network: the EGSE server and the validation consoles on a dedicated wired LAN.
     Set the interface to the bench NIC (here "eth0"). Multicast discovery (SPDP) works on a
     switched bench LAN and needs no peer list; data stays unicast so that one slow console
     does not throttle the others through a shared multicast writer.
     Large samples: 62000-byte fragments (jumbo-frame friendly; IP fragments them on a
     1500-byte MTU), 4 MB socket buffers (raise net.core.rmem_max/wmem_max to at least that on
     every bench host), 16 MB writer history high-water mark for 10 MB images. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="eth0"/>
      </Interfaces>
      <AllowMulticast>spdp</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
      <FragmentSize>62000B</FragmentSize>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>
    </Discovery>
    <Internal>
      <SocketReceiveBufferSize min="4MB"/>
      <SocketSendBufferSize min="4MB"/>
      <Watermarks>
        <WhcHigh>16MB</WhcHigh>
      </Watermarks>
    </Internal>
    <Tracing>
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
