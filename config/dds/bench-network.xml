<?xml version="1.0" encoding="UTF-8"?>
<!-- Bench network: the EGSE server and the validation consoles on a dedicated wired LAN.
     Set the interface to the bench NIC (here "eth0"). Multicast discovery (SPDP) works on a
     switched bench LAN and needs no peer list; data stays unicast so that one slow console
     does not throttle the others through a shared multicast writer.
     Large samples: 62000-byte fragments (jumbo-frame friendly; IP fragments them on a
     1500-byte MTU), 4 MB socket buffers (raise net.core.rmem_max/wmem_max to at least that on
     every bench host), 16 MB writer history high-water mark for 10 MB images.
     DDS Security is ON here (docs/protocol.md, "Security"): only participants holding an identity
     signed by the bench CA join, and each role may write only what its permissions allow. -->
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
    <!-- DDS Security: every participant authenticates with its identity from
         scripts/dds-security.sh OUT_DIR (STA_DDS_SECURITY_DIR = OUT_DIR, STA_DDS_IDENTITY =
         server | operator | sequencer | observer); governance and permissions are signed by
         the CA there. The plugins ship in Debian's libddsc0debian folder (STA_DDS_SECURITY_LIB). -->
    <Security>
      <Authentication>
        <Library path="${STA_DDS_SECURITY_LIB:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_auth.so"
                 initFunction="init_authentication" finalizeFunction="finalize_authentication"/>
        <IdentityCA>file:${STA_DDS_SECURITY_DIR}/ca/ca.pem</IdentityCA>
        <IdentityCertificate>file:${STA_DDS_SECURITY_DIR}/${STA_DDS_IDENTITY}/cert.pem</IdentityCertificate>
        <PrivateKey>file:${STA_DDS_SECURITY_DIR}/${STA_DDS_IDENTITY}/key.pem</PrivateKey>
      </Authentication>
      <AccessControl>
        <Library path="${STA_DDS_SECURITY_LIB:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_ac.so"
                 initFunction="init_access_control" finalizeFunction="finalize_access_control"/>
        <PermissionsCA>file:${STA_DDS_SECURITY_DIR}/ca/ca.pem</PermissionsCA>
        <Governance>file:${STA_DDS_SECURITY_DIR}/governance.p7s</Governance>
        <Permissions>file:${STA_DDS_SECURITY_DIR}/${STA_DDS_IDENTITY}/permissions.p7s</Permissions>
      </AccessControl>
      <Cryptographic>
        <Library path="${STA_DDS_SECURITY_LIB:-/usr/lib/x86_64-linux-gnu/libddsc0debian}/libdds_security_crypto.so"
                 initFunction="init_crypto" finalizeFunction="finalize_crypto"/>
      </Cryptographic>
    </Security>
    <Tracing>
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
