"""A fleet's PKI and per-identity Zenoh configs: ``swarm certs`` and ``swarm up``'s secure default.

Modelled on rmw_zenoh's security tools, which turn each ROS enclave (a node's keys and its
permitted topics) into a Zenoh config with TLS paths and an access-control list: here every
*process* of a fleet is an identity. It gets a certificate signed by the fleet CA whose common
name (CN) is the identity's name, and a client config presenting that certificate. The routers'
config holds one ACL subject per identity (``cert_common_names``) with exactly the keys that
process may use, derived from :func:`access_for`:

- ``robot-<id>`` (one agent process; it may host several robots): put its robots' ``state`` and
  ``actuate``/``sensors`` keys and declare their liveliness tokens, nothing of other robots;
- ``sim``: put sensors, clock and snapshots, serve ``sim/<world>/info``; it cannot command;
- ``host``: put the command keys (cmd, role, hierarchy, host tick, library, controller states,
  training events) and serve the host's queryables; it cannot forge robot states or sensors;
- ``trainer`` and ``console``: ask the host (training ops, catalogue, library ops) and read;
  they cannot put training events or commands;
- ``record`` and ``up`` (swarm up's own status session): read only;
- ``router-<name>``: the fleet's routers, which route everything between themselves (each router
  enforces the ACL on its own clients, so every router of a fleet runs the same ACL).

Every key is bound to the fleet's and the world's names (``swarm/<fleet>/...``), so a
certificate of one fleet is useless in another fleet sharing the routers.

Certificates (ECDSA P-256, PKCS#8 keys, mode 0600) are made with the ``cryptography`` package
when it is installed (``pip install 'hitab-swarm[secure]'``) and with the ``openssl`` command
otherwise (docs/decisions.md: why both). Existing files are reused; a missing or expiring one is
made anew.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "Access",
    "CertError",
    "FleetPki",
    "Identity",
    "RouterSite",
    "access_for",
    "acl_config",
    "agent_chunks",
    "client_config",
    "dumps_config",
    "ensure_pki",
    "fleet_configs",
    "fleet_identities",
    "register",
    "render_fleet",
    "router_config",
    "run",
]

CA_DAYS = 3650
LEAF_DAYS = 825
RENEW_BEFORE_S = 86400  # a certificate expiring within a day is made anew
ROLES = ("router", "host", "sim", "robot", "trainer", "console", "record", "up")
_NAME_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")

EPILOG = """\
examples:
  swarm certs deploy/fleets/small.toml --out certs/small                  # one machine
  swarm certs deploy/fleets/small.toml --out certs/small \\
      --router base=10.0.0.1 --router robots=10.0.0.2 --port 7448           # two machines
  swarm certs deploy/fleets/small.toml --out certs/small --backend openssl

Then on each machine: swarm router --config DIR/configs/router-<name>.json5, and every process
with its own client config, e.g. swarm host ... --zenoh-config DIR/configs/host.json5
(docs/deploy.md section 4).
"""


class CertError(RuntimeError):
    """Certificates could not be made or read (the message names the file or the tool)."""


@dataclass(frozen=True, slots=True)
class Identity:
    """One process of a fleet: its certificate CN / file stem, role and (agents) robots."""

    name: str
    role: str
    robots: tuple[tuple[str, str], ...] = ()  # (type, id) of the robots an agent process hosts

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"identity role {self.role!r} is not one of {ROLES}")
        if not _NAME_RE.fullmatch(self.name):
            raise ValueError(f"identity name {self.name!r} must match {_NAME_RE.pattern}")


@dataclass(frozen=True, slots=True)
class RouterSite:
    """A router of the fleet: its name, the address other machines reach it by, its port."""

    name: str
    host: str = "127.0.0.1"
    port: int = 7448


@dataclass(frozen=True, slots=True)
class Access:
    """Key expressions an identity may use, by kind of use (turned into ACL rules)."""

    put: tuple[str, ...] = ()  # publish (put/delete)
    read: tuple[str, ...] = ()  # subscribe and receive
    query: tuple[str, ...] = ()  # get, receive replies
    serve: tuple[str, ...] = ()  # declare a queryable, receive queries, reply
    token: tuple[str, ...] = ()  # declare liveliness tokens
    watch: tuple[str, ...] = ()  # liveliness subscribers and liveliness gets


@dataclass(frozen=True, slots=True)
class FleetPki:
    """Where one fleet's certificates and rendered configs are."""

    root: Path  # ca.pem, ca.key, <identity>.pem/.key
    configs: dict[str, Path] = field(default_factory=dict)  # identity name -> client config
    routers: dict[str, Path] = field(default_factory=dict)  # router name -> router config

    def config(self, name: str) -> Path:
        """The client config of identity ``name`` (KeyError names the known ones)."""
        if name not in self.configs:
            raise KeyError(f"no identity {name!r} (known: {sorted(self.configs)})")
        return self.configs[name]


# ---------------------------------------------------------------------------------------------
# identities and what each may do


def agent_chunks(spec: Any) -> list[tuple[Any, list[str]]]:
    """The agent processes of a fleet spec: ``(group, robot ids)`` per process, in start order."""
    out = []
    for g in spec.agents:
        ids = g.ids()
        for i in range(0, len(ids), g.per_process):
            out.append((g, ids[i : i + g.per_process]))
    return out


def robot_identity_name(first_id: str) -> str:
    """``robot-<first robot id>`` (an id is at most 64 characters; a CN here too)."""
    return f"robot-{first_id}"[:64]


def fleet_identities(spec: Any, routers: Sequence[RouterSite] = (RouterSite("router"),)
                     ) -> list[Identity]:  # fmt: skip
    """Every identity of ``spec``: its routers, host, sim (if any), trainer, console, record,
    ``up``, and one per agent process (with the robots it hosts)."""
    out = [Identity(f"router-{r.name}" if r.name != "router" else "router", "router")
           for r in routers]  # fmt: skip
    out.append(Identity("host", "host"))
    if spec.sim is not None:
        out.append(Identity("sim", "sim"))
    for role in ("trainer", "console", "record", "up"):
        out.append(Identity(role, role))
    for g, ids in agent_chunks(spec):
        out.append(Identity(robot_identity_name(ids[0]), "robot", tuple((g.type, i) for i in ids)))
    return out


def access_for(ident: Identity, fleet: str, world: str | None) -> Access:
    """The keys ``ident`` may use in fleet ``fleet`` (and simulated world ``world``)."""
    f = f"swarm/{fleet}"
    w = f"sim/{world}" if world else None
    sim_read = (f"{w}/**",) if w else ()
    if ident.role == "router":
        everything = (f"{f}/**", *sim_read)
        return Access(put=everything, read=everything, query=everything, serve=everything,
                      token=everything, watch=everything)  # fmt: skip
    if ident.role == "host":
        return Access(
            put=(f"{f}/agent/*/cmd", f"{f}/agent/*/role", f"{f}/hierarchy", f"{f}/tick",
                 f"{f}/library/**", f"{f}/controller/*/state", f"{f}/train/*/event"),
            read=(f"{f}/**", *((f"{w}/snapshot",) if w else ())),  # episodes keep the world
            query=(f"{f}/**",),
            serve=(f"{f}/hierarchy", f"{f}/library/**", f"{f}/controller/*/state",
                   f"{f}/host/**", f"{f}/train/*/op"),
            watch=(f"{f}/alive/**",),
        )  # fmt: skip
    if ident.role == "sim":
        if w is None:
            raise ValueError("a sim identity needs the world's name")
        return Access(put=(f"{w}/robot/*/sensors", f"{w}/clock", f"{w}/snapshot"),
                      read=(f"{w}/robot/*/actuate",), serve=(f"{w}/info",))  # fmt: skip
    if ident.role == "robot":
        own_put: list[str] = []
        own_token: list[str] = []
        for rtype, rid in ident.robots:
            own_put.append(f"{f}/agent/{rid}/state")
            own_token.append(f"{f}/alive/{rtype}/{rid}")
            if w:
                own_put += [f"{w}/robot/{rid}/actuate", f"{w}/robot/{rid}/sensors"]
        read = [f"{f}/agent/*/cmd", f"{f}/agent/*/role", f"{f}/tick", f"{f}/hierarchy",
                f"{f}/library/**", f"{f}/agent/*/state"]  # fmt: skip
        query = [f"{f}/hierarchy", f"{f}/library/**"]
        if w:
            read += [f"{w}/robot/*/sensors", f"{w}/clock"]
            query.append(f"{w}/info")
        return Access(put=tuple(own_put), read=tuple(read), query=tuple(query),
                      token=tuple(own_token), watch=(f"{f}/alive/**",))  # fmt: skip
    if ident.role in ("trainer", "console"):
        query = [f"{f}/train/*/op", f"{f}/host/**", f"{f}/hierarchy", f"{f}/library/**",
                 f"{f}/controller/*/state"]  # fmt: skip
        read = [f"{f}/**"]
        if w:
            query.append(f"{w}/info")
            read.append(f"{w}/snapshot")
        return Access(read=tuple(read), query=tuple(query), watch=(f"{f}/alive/**",))
    # record, up: observers
    return Access(read=(f"{f}/**", *sim_read), query=(f"{f}/**", *sim_read),
                  watch=(f"{f}/alive/**",))  # fmt: skip


# (kind of use) -> [(flow, messages)]: what the router must let in from the identity and send
# out to it for that use to work (declarations travel the other way from the data).
_USES: dict[str, list[tuple[str, list[str]]]] = {
    "put": [("ingress", ["put", "delete"])],
    "read": [("ingress", ["declare_subscriber"]), ("egress", ["put", "delete"])],
    "query": [("ingress", ["query"]), ("egress", ["reply"])],
    "serve": [("ingress", ["declare_queryable", "reply"]), ("egress", ["query"])],
    "token": [("ingress", ["liveliness_token"])],
    "watch": [("ingress", ["declare_liveliness_subscriber", "liveliness_query"]),
              ("egress", ["liveliness_token", "reply"])],
}  # fmt: skip


def acl_config(identities: Sequence[Identity], fleet: str, world: str | None) -> dict[str, Any]:
    """The routers' ``access_control`` section: default deny, one subject and policy per
    identity (its certificate CN), rules generated from :func:`access_for`."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    roots = [f"swarm/{fleet}/**"] + ([f"sim/{world}/**"] if world else [])
    for ident in identities:
        acc = access_for(ident, fleet, world)
        mine: list[str] = []
        for use, flows in _USES.items():
            exprs = list(dict.fromkeys(getattr(acc, use)))
            if not exprs:
                continue
            for flow, messages in flows:
                rid = f"{ident.name}:{use}:{flow}"
                rules.append({"id": rid, "permission": "allow", "flows": [flow],
                              "messages": messages, "key_exprs": exprs})  # fmt: skip
                mine.append(rid)
        if acc.put or acc.query:
            # Who subscribes to or serves what reaches publishers and queriers as declarations
            # whose key expressions may be wildcards (``agent/*/state``); a rule must include a
            # declaration to allow it, so these are allowed on the fleet's whole namespace:
            # they carry no data, and without them a publisher never learns of its subscribers.
            messages = (["declare_subscriber"] if acc.put else []) + (
                ["declare_queryable"] if acc.query else [])  # fmt: skip
            rid = f"{ident.name}:declarations:egress"
            rules.append({"id": rid, "permission": "allow", "flows": ["egress"],
                          "messages": messages, "key_exprs": roots})  # fmt: skip
            mine.append(rid)
        subjects.append({"id": ident.name, "cert_common_names": [ident.name]})
        if mine:
            policies.append({"rules": mine, "subjects": [ident.name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}  # fmt: skip


# ---------------------------------------------------------------------------------------------
# configs


def _tls(root: Path, name: str, *, listen: bool) -> dict[str, Any]:
    tls: dict[str, Any] = {
        "root_ca_certificate": str(root / "ca.pem"),
        "enable_mtls": True,
        "connect_certificate": str(root / f"{name}.pem"),
        "connect_private_key": str(root / f"{name}.key"),
    }
    if listen:
        tls["listen_certificate"] = str(root / f"{name}.pem")
        tls["listen_private_key"] = str(root / f"{name}.key")
    return tls


def router_config(root: Path, router: Identity, *, listen: Sequence[str],
                  connect: Sequence[str], acl: dict[str, Any],
                  lease_ms: int | None = None) -> dict[str, Any]:  # fmt: skip
    """A router's config: TLS + mTLS listener(s), links to other routers, the fleet's ACL."""
    conf: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "adminspace": {"enabled": False},
        "timestamping": {"enabled": True},
        "transport": {
            "link": {"tls": _tls(root, router.name, listen=True)},
            "shared_memory": {"enabled": False},
        },
        "access_control": acl,
    }
    if connect:
        # retry quickly: a router that lost its link to another machine rejoins within ~1 s
        conf["connect"] = {"endpoints": list(connect),
                           "retry": {"period_init_ms": 250, "period_max_ms": 1000,
                                     "period_increase_factor": 2}}  # fmt: skip
    if lease_ms is not None:
        conf["transport"]["link"]["tx"] = {"lease": lease_ms, "keep_alive": 4}
    return conf


def client_config(root: Path, ident: Identity, connect: Sequence[str],
                  lease_ms: int | None = None) -> dict[str, Any]:  # fmt: skip
    """A process's config: client of its router over TLS, presenting its own certificate."""
    conf: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": _tls(root, ident.name, listen=False)},
            "shared_memory": {"enabled": False},
        },
    }
    if lease_ms is not None:
        conf["transport"]["link"]["tx"] = {"lease": lease_ms, "keep_alive": 4}
    return conf


def dumps_config(value: Any, indent: str = "") -> str:
    """JSON (valid JSON5) with one line per ACL rule, subject or policy: reviewable by eye."""
    if isinstance(value, dict) and value:
        inner = indent + "  "
        items = [f"{inner}{json.dumps(k)}: {dumps_config(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        inner = indent + "  "
        return "[\n" + ",\n".join(inner + json.dumps(v) for v in value) + "\n" + indent + "]"
    return json.dumps(value)


def _write_json(path: Path, value: dict[str, Any], header: str) -> None:
    text = "// " + header + "\n" + dumps_config(value) + "\n"
    _atomic_write(path, text.encode(), 0o644)


def fleet_configs(spec: Any, root: Path, routers: Sequence[RouterSite] = (),
                  *, listen_host: str | None = None, lease_ms: int | None = None
                  ) -> tuple[list[Identity], dict[str, dict[str, Any]]]:  # fmt: skip
    """Every identity of ``spec`` and its Zenoh config (certificates looked for in ``root``).

    ``routers``: the fleet's routers; the first is the hub the others connect to. With one
    router every process connects to it; with several, each to its own machine's router
    (``tls/127.0.0.1:<port>``). ``listen_host``: where routers listen (default ``0.0.0.0`` with
    several routers, else the router's host).
    """
    routers = tuple(routers) or (RouterSite("router"),)
    if len({r.name for r in routers}) != len(routers):
        raise CertError("router names must differ")
    idents = fleet_identities(spec, routers)
    acl = acl_config(idents, spec.fleet, spec.world if spec.sim is not None else None)
    hub = routers[0]
    docs: dict[str, dict[str, Any]] = {}
    for ri, r in zip((i for i in idents if i.role == "router"), routers):
        lh = listen_host or (r.host if len(routers) == 1 else "0.0.0.0")
        connect = [] if r is hub else [f"tls/{_url_host(hub.host)}:{hub.port}"]
        docs[ri.name] = router_config(root, ri, listen=[f"tls/{_url_host(lh)}:{r.port}"],
                                      connect=connect, acl=acl, lease_ms=lease_ms)  # fmt: skip
    local = len(routers) > 1 or hub.host in ("0.0.0.0", "::")  # a wildcard is no address
    connect = [f"tls/{'127.0.0.1' if local else _url_host(hub.host)}:{hub.port}"]
    for ident in idents:
        if ident.role != "router":
            docs[ident.name] = client_config(root, ident, connect, lease_ms)
    return idents, docs


def render_fleet(spec: Any, out: Path, routers: Sequence[RouterSite] = (),
                 *, listen_host: str | None = None, backend: str | None = None,
                 lease_ms: int | None = None) -> FleetPki:  # fmt: skip
    """Certificates (made if missing) and one config per identity of ``spec`` under ``out``
    (``out/configs/<identity>.json5``); see :func:`fleet_configs` for ``routers``."""
    routers = tuple(routers) or (RouterSite("router"),)
    idents, docs = fleet_configs(spec, out, routers, listen_host=listen_host, lease_ms=lease_ms)
    router_idents = [i for i in idents if i.role == "router"]
    hosts = {ri.name: (r.host,) for ri, r in zip(router_idents, routers)}
    ensure_pki(out, idents, router_hosts=hosts, backend=backend)
    cfg_dir = out / "configs"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    pki = FleetPki(out)
    site = {ri.name: r.name for ri, r in zip(router_idents, routers)}
    for ident in idents:
        path = cfg_dir / f"{ident.name}.json5"
        _write_json(
            path,
            docs[ident.name],
            f"{ident.role} identity {ident.name} of fleet {spec.fleet} (swarm certs)",
        )
        if ident.role == "router":
            pki.routers[site[ident.name]] = path
        else:
            pki.configs[ident.name] = path
    return pki


def _url_host(host: str) -> str:
    try:
        return f"[{host}]" if ipaddress.ip_address(host).version == 6 else host
    except ValueError:
        return host


# ---------------------------------------------------------------------------------------------
# certificates


def _atomic_write(path: Path, data: bytes, mode: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _sans(hosts: Sequence[str]) -> list[tuple[str, str]]:
    out = [("dns", "localhost"), ("ip", "127.0.0.1")]
    for h in hosts:
        try:
            item = ("ip", str(ipaddress.ip_address(h)))
        except ValueError:
            item = ("dns", h)
        if item not in out:
            out.append(item)
    return out


class _Crypto:
    """Certificates with the ``cryptography`` package."""

    name = "cryptography"

    def __init__(self) -> None:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

        self.x509, self.hashes, self.ser, self.ec = x509, hashes, serialization, ec
        self.eku, self.oid = ExtendedKeyUsageOID, NameOID

    def _key(self, path: Path) -> Any:
        key = self.ec.generate_private_key(self.ec.SECP256R1())
        pem = key.private_bytes(self.ser.Encoding.PEM, self.ser.PrivateFormat.PKCS8,
                                self.ser.NoEncryption())  # fmt: skip
        _atomic_write(path, pem, 0o600)
        return key

    def _name(self, cn: str) -> Any:
        return self.x509.Name([self.x509.NameAttribute(self.oid.COMMON_NAME, cn)])

    def make_ca(self, key_path: Path, cert_path: Path, cn: str) -> None:
        x = self.x509
        key = self._key(key_path)
        now = dt.datetime.now(dt.UTC)
        cert = (
            x.CertificateBuilder().subject_name(self._name(cn)).issuer_name(self._name(cn))
            .public_key(key.public_key()).serial_number(x.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=CA_DAYS))
            .add_extension(x.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                      content_commitment=False, key_encipherment=False,
                                      data_encipherment=False, key_agreement=False,
                                      encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
            .sign(key, self.hashes.SHA256())
        )  # fmt: skip
        _atomic_write(cert_path, cert.public_bytes(self.ser.Encoding.PEM), 0o644)

    def make_leaf(self, ca_key: Path, ca_cert: Path, key_path: Path, cert_path: Path, cn: str,
                  sans: list[tuple[str, str]] | None) -> None:  # fmt: skip
        x = self.x509
        ca = x.load_pem_x509_certificate(ca_cert.read_bytes())
        signer = self.ser.load_pem_private_key(ca_key.read_bytes(), None)
        key = self._key(key_path)
        now = dt.datetime.now(dt.UTC)
        usages = [self.eku.CLIENT_AUTH] + ([self.eku.SERVER_AUTH] if sans else [])
        b = (
            x.CertificateBuilder().subject_name(self._name(cn)).issuer_name(ca.subject)
            .public_key(key.public_key()).serial_number(x.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=LEAF_DAYS))
            .add_extension(x.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                      content_commitment=False, key_encipherment=False,
                                      data_encipherment=False, key_agreement=False,
                                      encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x.ExtendedKeyUsage(usages), critical=False)
            .add_extension(x.AuthorityKeyIdentifier.from_issuer_public_key(ca.public_key()),
                           critical=False)
        )  # fmt: skip
        if sans:
            names = [x.IPAddress(ipaddress.ip_address(v)) if k == "ip" else x.DNSName(v)
                     for k, v in sans]  # fmt: skip
            b = b.add_extension(x.SubjectAlternativeName(names), critical=False)
        cert = b.sign(signer, self.hashes.SHA256())
        _atomic_write(cert_path, cert.public_bytes(self.ser.Encoding.PEM), 0o644)

    def expires_soon(self, cert_path: Path) -> bool:
        cert = self.x509.load_pem_x509_certificate(cert_path.read_bytes())
        left = cert.not_valid_after_utc - dt.datetime.now(dt.UTC)
        return left.total_seconds() < RENEW_BEFORE_S


class _OpenSSL:
    """Certificates with the ``openssl`` command (when ``cryptography`` is not installed)."""

    name = "openssl"

    def __init__(self) -> None:
        exe = shutil.which("openssl")
        if exe is None:
            raise CertError("the openssl command is not on PATH")
        self.exe = exe

    def _run(self, *args: str) -> None:
        r = subprocess.run([self.exe, *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise CertError(f"openssl {args[0]} failed: {r.stderr.strip()[-400:]}")

    def _key(self, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.new")
        old = os.umask(0o077)
        try:
            self._run("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256",
                      "-out", str(tmp))  # fmt: skip
        finally:
            os.umask(old)
        os.chmod(tmp, 0o600)
        os.replace(tmp, path)

    def make_ca(self, key_path: Path, cert_path: Path, cn: str) -> None:
        self._key(key_path)
        self._run("req", "-x509", "-new", "-key", str(key_path), "-sha256", "-days",
                  str(CA_DAYS), "-subj", f"/CN={cn}", "-addext",
                  "basicConstraints=critical,CA:TRUE,pathlen:0", "-addext",
                  "keyUsage=critical,digitalSignature,keyCertSign,cRLSign",
                  "-out", str(cert_path))  # fmt: skip

    def make_leaf(self, ca_key: Path, ca_cert: Path, key_path: Path, cert_path: Path, cn: str,
                  sans: list[tuple[str, str]] | None) -> None:  # fmt: skip
        self._key(key_path)
        ext = [
            "basicConstraints=critical,CA:FALSE",
            "keyUsage=critical,digitalSignature",
            "extendedKeyUsage=" + ("serverAuth,clientAuth" if sans else "clientAuth"),
        ]
        if sans:
            ext.append("subjectAltName=" + ",".join(f"{'IP' if k == 'ip' else 'DNS'}:{v}"
                                                    for k, v in sans))  # fmt: skip
        with tempfile.TemporaryDirectory() as td:
            csr, extf = Path(td) / "req.csr", Path(td) / "req.ext"
            extf.write_text("\n".join(ext) + "\n")
            self._run("req", "-new", "-key", str(key_path), "-subj", f"/CN={cn}", "-out", str(csr))
            self._run(
                "x509",
                "-req",
                "-in",
                str(csr),
                "-CA",
                str(ca_cert),
                "-CAkey",
                str(ca_key),
                "-set_serial",
                str(int.from_bytes(os.urandom(8), "big")),
                "-sha256",
                "-days",
                str(LEAF_DAYS),
                "-extfile",
                str(extf),
                "-out",
                str(cert_path),
            )

    def expires_soon(self, cert_path: Path) -> bool:
        # These files are ours (made with CA_DAYS / LEAF_DAYS), so their age tells their expiry
        # without one openssl process per file at every `swarm up` (~0.15 s each).
        days = CA_DAYS if cert_path.name == "ca.pem" else LEAF_DAYS
        age = time.time() - cert_path.stat().st_mtime
        return age > days * 86400 - RENEW_BEFORE_S


def _backend(name: str | None) -> _Crypto | _OpenSSL:
    if name not in (None, "cryptography", "openssl"):
        raise CertError(f"unknown certificate backend {name!r} (cryptography or openssl)")
    if name in (None, "cryptography"):
        try:
            return _Crypto()
        except ImportError:
            if name == "cryptography":
                raise CertError("the cryptography package is not installed "
                                "(pip install 'hitab-swarm[secure]')") from None  # fmt: skip
    try:
        return _OpenSSL()
    except CertError:
        raise CertError(
            "cannot make certificates: neither the cryptography package "
            "(pip install 'hitab-swarm[secure]') nor the openssl command is available; "
            "install one, or run an unauthenticated fleet with --insecure"
        ) from None


def ensure_pki(root: Path, identities: Sequence[Identity], *,
               router_hosts: Mapping[str, Sequence[str]] | None = None,
               backend: str | None = None) -> list[str]:  # fmt: skip
    """Make the fleet CA and a certificate per identity under ``root`` unless present and not
    about to expire; returns the names made. Routers' certificates also serve TLS (SANs:
    localhost, 127.0.0.1 and ``router_hosts[name]``)."""
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(root, 0o700)
    be: _Crypto | _OpenSSL | None = None

    def need(pem: Path, key: Path) -> bool:
        nonlocal be
        if not (pem.exists() and key.exists()):
            return True
        be = be or _backend(backend)
        try:
            return be.expires_soon(pem)
        except (ValueError, OSError):
            return True  # unreadable: make it anew

    made: list[str] = []
    ca_pem, ca_key = root / "ca.pem", root / "ca.key"
    fresh_ca = need(ca_pem, ca_key)
    if fresh_ca:
        be = be or _backend(backend)
        be.make_ca(ca_key, ca_pem, f"hitab-swarm fleet CA {root.resolve().name}")
        made.append("ca")
    for ident in identities:
        pem, key = root / f"{ident.name}.pem", root / f"{ident.name}.key"
        if not fresh_ca and not need(pem, key):
            continue
        be = be or _backend(backend)
        sans = _sans((router_hosts or {}).get(ident.name, ())) if ident.role == "router" else None
        be.make_leaf(ca_key, ca_pem, key, pem, ident.name, sans)
        made.append(ident.name)
    return made


# ---------------------------------------------------------------------------------------------
# CLI


def _router_arg(text: str) -> RouterSite:
    name, sep, host = text.partition("=")
    if not sep or not _NAME_RE.fullmatch(name) or not host or "/" in host:
        raise argparse.ArgumentTypeError(
            f"--router {text!r}: expected NAME=HOST (e.g. base=10.0.0.1)"
        )
    return RouterSite(name, host)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``certs`` subcommand."""
    p = subparsers.add_parser(
        "certs",
        help="make a fleet's CA, one certificate per process and their Zenoh configs",
        description=__doc__.split("\n\n")[0],
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("fleetspec", help="fleet spec TOML (deploy/fleets/*.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="where certificates and configs go")
    p.add_argument(
        "--router",
        action="append",
        type=_router_arg,
        default=[],
        metavar="NAME=HOST",
        help="a router and the address other machines reach it by (repeatable; the "
        "first is the hub the others connect to; default: one on 127.0.0.1)",
    )
    p.add_argument("--port", type=int, default=7448, help="the routers' TLS port (default 7448)")
    p.add_argument(
        "--lease-ms",
        type=int,
        default=None,
        metavar="MS",
        help="link lease: a silent link loss is noticed after this long (Zenoh's default "
        "10000; lower it for links between machines)",
    )
    p.add_argument(
        "--backend",
        choices=("cryptography", "openssl"),
        default=None,
        help="how certificates are made (default: cryptography if installed)",
    )
    p.set_defaults(func=run)  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """``swarm certs``."""
    from swarm_cli.fleet import FleetSpecError, load_fleet

    try:
        spec = load_fleet(args.fleetspec)
    except FleetSpecError as exc:
        print(f"swarm certs: {exc}", file=sys.stderr)
        return 2
    if args.lease_ms is not None and args.lease_ms < 100:
        print(f"swarm certs: --lease-ms {args.lease_ms} is below 100 ms", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536:
        print(f"swarm certs: --port {args.port} is not a TCP port", file=sys.stderr)
        return 2
    routers = [RouterSite(r.name, r.host, args.port) for r in args.router] or [
        RouterSite("router", "127.0.0.1", args.port)]  # fmt: skip
    try:
        pki = render_fleet(spec, Path(args.out), routers, backend=args.backend,
                           lease_ms=args.lease_ms)  # fmt: skip
    except CertError as exc:
        print(f"swarm certs: {exc}", file=sys.stderr)
        return 1
    print(f"fleet {spec.fleet}: CA and certificates in {pki.root}")
    for name, path in pki.routers.items():
        print(f"  router {name}: swarm router --config {path}")
    for name, path in pki.configs.items():
        print(f"  {name}: --zenoh-config {path}")
    return 0
