#!/usr/bin/env bash
# Throw-away PKI for the TLS + access-control profile (tests and trials only).
#   deploy/zenoh/mkcerts.sh [OUT_DIR]        (default: ./certs)
# Makes: ca.pem/ca.key (CA), server.pem/.key (CN=localhost, SAN localhost + 127.0.0.1) and
# client certs host, trainer, robot, sim (CN = the name: the identity the router's ACL sees),
# plus other_ca.pem, a CA that signed nothing (for negative tests). Keys are unencrypted and
# valid 2 days: for production, issue certs from your own CA and keep keys readable by their
# process only.
set -euo pipefail
out=${1:-certs}
mkdir -p "$out"
cd "$out"
days=2
openssl req -x509 -newkey rsa:2048 -nodes -days "$days" -subj "/CN=hitab-swarm-test-ca" \
  -keyout ca.key -out ca.pem 2>/dev/null
sign() {  # sign NAME CN EXT_LINES...
  local name=$1 cn=$2
  shift 2
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$cn" -keyout "$name.key" -out "$name.csr" \
    2>/dev/null
  printf '%s\n' "$@" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days "$days" \
    -extfile "$name.ext" -out "$name.pem" 2>/dev/null
  rm -f "$name.csr" "$name.ext"
}
sign server localhost "subjectAltName=DNS:localhost,IP:127.0.0.1" "basicConstraints=CA:FALSE" \
  "keyUsage=digitalSignature,keyEncipherment" "extendedKeyUsage=serverAuth"
for who in host trainer robot sim; do
  sign "$who" "$who" "basicConstraints=CA:FALSE" "keyUsage=digitalSignature,keyEncipherment" \
    "extendedKeyUsage=clientAuth"
done
openssl req -x509 -newkey rsa:2048 -nodes -days "$days" -subj "/CN=other-ca" \
  -keyout other_ca.key -out other_ca.pem 2>/dev/null
chmod 600 ./*.key
echo "certificates in $(pwd): ca server host trainer robot sim other_ca"
