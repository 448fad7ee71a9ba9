#!/usr/bin/env bash
# The fleet PKI and per-identity configs of deploy/fleets/small.toml, as shipped in this folder
# (router-tls-acl.json5, client-tls.json5): `swarm certs` with the output in ./certs.
#   cd deploy/zenoh && ./mkcerts.sh [OUT_DIR]          (default: certs)
#   FLEETSPEC=path/to/fleet.toml ./mkcerts.sh certs      (another fleet)
# Makes ca.pem/ca.key (the fleet CA), router.pem/.key (TLS server + client, SAN localhost,
# 127.0.0.1) and one certificate per process: host, sim, trainer, console, record, up and
# robot-<id> per agent process (CN = the identity the router's ACL sees), plus
# OUT_DIR/configs/<identity>.json5. Existing files are reused. For several machines see
# `swarm certs --help` and docs/deploy.md section 4.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
out=${1:-certs}
spec=${FLEETSPEC:-$repo/deploy/fleets/small.toml}
if command -v swarm >/dev/null 2>&1; then
  exec swarm certs "$spec" --out "$out" --port 7448
fi
PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}" exec python3 -m swarm_cli.main certs "$spec" \
  --out "$out" --port 7448
