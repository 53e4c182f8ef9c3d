#!/usr/bin/env bash
# Makes a TEST public-key infrastructure for DDS Security (Cyclone's auth/access-control/crypto
# plugins) in OUT_DIR: one CA (identity CA and permissions CA at once), the signed governance,
# and for each identity an EC P-256 key, a certificate and its signed permissions:
#   server     publishes every topic but sta_Command, reads sta_Command in the role partitions
#   operator   writes sta_Command in partition sta.operator (every kind), reads the answers
#   sequencer  writes sta_Command in partition sta.sequencer (the server limits its kinds)
#   observer   reads Status, Telemetry, Event, Image and the results; writes nothing
# The server tells operator from sequencer by the partition the command arrives in; only the
# permissions of that role allow writing there (docs/protocol.md, "Security").
# Idempotent: what exists is kept (a second run changes nothing); --force remakes everything.
# Not for flight or a shared network: the CA key lies beside the certificates, unencrypted.
#
# usage: scripts/dds-security.sh [--force] [--days N] OUT_DIR
set -euo pipefail

usage() { echo "usage: $0 [--force] [--days N] OUT_DIR" >&2; exit 2; }
force=0
days=3650
out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --force) force=1 ;;
    --days) [ $# -ge 2 ] || usage; days="$2"; shift ;;
    -h|--help) usage ;;
    -*) echo "$0: unknown option '$1'" >&2; usage ;;
    *) [ -z "$out" ] || usage; out="$1" ;;
  esac
  shift
done
[ -n "$out" ] || usage
case "$days" in ''|*[!0-9]*) echo "$0: --days: '$days' is not a number of days" >&2; exit 2 ;; esac
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 1; }

mkdir -p "$out"
out="$(cd "$out" && pwd)"
[ "$force" = 1 ] && rm -rf "${out:?}/ca" "$out/governance.xml" "$out/governance.p7s" \
  "$out/server" "$out/operator" "$out/sequencer" "$out/observer"

org="O=STA Vision EGSE test,C=NL"
ca_dn="CN=STA EGSE test CA,$org"
roles="server operator sequencer observer"
# Permissions validity: the certificates' (not_before and not_after in UTC).
not_before="$(date -u +%Y-%m-%dT%H:%M:%S)"
not_after="$(date -u -d "+$days days" +%Y-%m-%dT%H:%M:%S)"

# One CA; identities and permissions documents are signed by it.
mkdir -p "$out/ca"
if [ ! -s "$out/ca/ca.pem" ]; then
  openssl ecparam -name prime256v1 -genkey -noout -out "$out/ca/ca.key" 2>/dev/null
  openssl req -x509 -new -key "$out/ca/ca.key" -sha256 -days "$days" -subj "/$(echo "$ca_dn" | tr ',' '/')" \
    -out "$out/ca/ca.pem.tmp"
  mv "$out/ca/ca.pem.tmp" "$out/ca/ca.pem"
fi

sign() {  # sign XML P7S: an S/MIME text signature, as the access-control plugin expects
  openssl smime -sign -text -in "$1" -out "$2.tmp" -signer "$out/ca/ca.pem" -inkey "$out/ca/ca.key"
  mv "$2.tmp" "$2"
}

# Domains 0-230: Cyclone's access-control plugin refuses a governance naming 231 or 232
# ("Can not parse governance file").
# Governance: nobody joins unauthenticated; discovery, liveliness and every message are
# encrypted and authenticated; reading and writing each sta_ topic needs the permission.
if [ ! -s "$out/governance.p7s" ]; then
  cat > "$out/governance.xml" <<'EOF'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>230</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>sta_*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
  sign "$out/governance.xml" "$out/governance.p7s"
fi

dn_of() { echo "CN=sta-$1,$org"; }

# <publish>/<subscribe> blocks of a role. Partitions: the role partition for its commands,
# "*" (every partition, the default one included) where the role may read.
all_answers="<topic>sta_CommandAck</topic><topic>sta_CommandResult</topic><topic>sta_Progress</topic><topic>sta_Status</topic><topic>sta_Telemetry</topic><topic>sta_Localization</topic><topic>sta_Event</topic><topic>sta_Image</topic>"
any_partition="<partitions><partition>*</partition></partitions>"
grants_of() {
  case "$1" in
    server)
      echo "<publish><topics>$all_answers</topics>$any_partition</publish>"
      echo "<subscribe><topics><topic>sta_Command</topic></topics><partitions><partition>sta.operator</partition><partition>sta.sequencer</partition></partitions></subscribe>"
      echo "<subscribe><topics><topic>sta_Status</topic></topics>$any_partition</subscribe>" ;;
    operator|sequencer)
      echo "<publish><topics><topic>sta_Command</topic></topics><partitions><partition>sta.$1</partition></partitions></publish>"
      echo "<subscribe><topics>$all_answers</topics>$any_partition</subscribe>" ;;
    observer)
      echo "<subscribe><topics>$all_answers</topics>$any_partition</subscribe>" ;;
  esac
}

for role in $roles; do
  d="$out/$role"
  mkdir -p "$d"
  dn="$(dn_of "$role")"
  if [ ! -s "$d/cert.pem" ]; then
    openssl ecparam -name prime256v1 -genkey -noout -out "$d/key.pem" 2>/dev/null
    openssl req -new -key "$d/key.pem" -subj "/$(echo "$dn" | tr ',' '/')" -out "$d/req.csr"
    openssl x509 -req -in "$d/req.csr" -CA "$out/ca/ca.pem" -CAkey "$out/ca/ca.key" -CAcreateserial \
      -sha256 -days "$days" -out "$d/cert.pem.tmp" 2>/dev/null
    rm -f "$d/req.csr"
    mv "$d/cert.pem.tmp" "$d/cert.pem"
    rm -f "$d/permissions.p7s"  # a new certificate needs its permissions signed again
  fi
  if [ ! -s "$d/permissions.p7s" ]; then
    {
      echo '<?xml version="1.0" encoding="UTF-8"?>'
      echo '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">'
      echo "<permissions><grant name=\"sta_$role\">"
      echo "<subject_name>$dn</subject_name>"
      echo "<validity><not_before>$not_before</not_before><not_after>$not_after</not_after></validity>"
      echo "<allow_rule><domains><id_range><min>0</min><max>230</max></id_range></domains>"
      grants_of "$role"
      echo "</allow_rule><default>DENY</default></grant></permissions></dds>"
    } > "$d/permissions.xml"
    sign "$d/permissions.xml" "$d/permissions.p7s"
  fi
done
echo "DDS Security test PKI in $out (CA, governance, identities: $roles)"
