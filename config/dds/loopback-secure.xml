<?xml version="1.0" encoding="UTF-8"?>
<!-- loopback.xml with DDS Security on: the security tests and a single-host bench that wants
     the roles. Transport settings as loopback.xml (see its comment); nothing leaves 127.0.0.1. -->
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
