"""The fleet PKI and per-identity configs (swarm_cli/certs.py) and how ``swarm up`` uses them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm_cli.certs import (
    Identity,
    RouterSite,
    access_for,
    ensure_pki,
    fleet_identities,
    render_fleet,
)
from swarm_cli.fleet import load_fleet
from swarm_cli.main import main
from swarm_cli.up import plan, secure_endpoint

REPO = Path(__file__).resolve().parents[1]
SMALL = REPO / "deploy" / "fleets" / "small.toml"
BACKENDS = ["cryptography"] + (["openssl"] if shutil.which("openssl") else [])


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_identity_gets_a_certificate_signed_by_the_fleet_ca(tmp_path: Path, backend: str
                                                                  ) -> None:  # fmt: skip
    idents = [Identity("router", "router"), Identity("host", "host"),
              Identity("robot-r1", "robot", (("archer", "r1"),))]  # fmt: skip
    made = ensure_pki(tmp_path, idents, router_hosts={"router": ["10.0.0.7", "base.local"]},
                      backend=backend)  # fmt: skip
    assert made == ["ca", "router", "host", "robot-r1"]
    ca = _cert(tmp_path / "ca.pem")
    for name in ("router", "host", "robot-r1"):
        cert = _cert(tmp_path / f"{name}.pem")
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert (tmp_path / f"{name}.key").stat().st_mode & 0o777 == 0o600
    san = _cert(tmp_path / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert set(san.value.get_values_for_type(x509.DNSName)) == {"localhost", "base.local"}
    assert {str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)} == {
        "127.0.0.1", "10.0.0.7"}  # fmt: skip
    eku = _cert(tmp_path / "host.pem").extensions.get_extension_for_class(x509.ExtendedKeyUsage)
    assert list(eku.value) == [ExtendedKeyUsageOID.CLIENT_AUTH]  # a client cannot serve TLS
    # reused on the next start; a lost certificate is made anew, signed by the same CA
    assert ensure_pki(tmp_path, idents, backend=backend) == []
    (tmp_path / "host.pem").unlink()
    assert ensure_pki(tmp_path, idents, backend=backend) == ["host"]
    _cert(tmp_path / "host.pem").verify_directly_issued_by(ca)


def test_a_robot_identity_may_put_only_its_own_keys() -> None:
    ident = Identity("robot-infantry-0", "robot", (("infantry", "infantry-0"),
                                                   ("infantry", "infantry-1")))  # fmt: skip
    acc = access_for(ident, "f1", "w1")
    assert set(acc.put) == {
        "swarm/f1/agent/infantry-0/state", "swarm/f1/agent/infantry-1/state",
        "sim/w1/robot/infantry-0/actuate", "sim/w1/robot/infantry-0/sensors",
        "sim/w1/robot/infantry-1/actuate", "sim/w1/robot/infantry-1/sensors",
    }  # fmt: skip
    assert set(acc.token) == {"swarm/f1/alive/infantry/infantry-0",
                              "swarm/f1/alive/infantry/infantry-1"}  # fmt: skip
    assert not acc.serve
    host = access_for(Identity("host", "host"), "f1", "w1")
    assert "swarm/f1/agent/*/cmd" in host.put
    assert not any(k.endswith("/state") and "/agent/" in k for k in host.put)
    assert not any(k.startswith("sim/") for k in host.put)
    sim = access_for(Identity("sim", "sim"), "f1", "w1")
    assert not any(k.startswith("swarm/") or k.endswith("actuate") for k in sim.put)
    trainer = access_for(Identity("trainer", "trainer"), "f1", "w1")
    assert not trainer.put and "swarm/f1/train/*/op" in trainer.query


def test_rendered_configs_load_and_bind_each_process_to_its_router(tmp_path: Path) -> None:
    spec = load_fleet(SMALL)
    pki = render_fleet(spec, tmp_path, [RouterSite("base", "10.0.0.1", 7500),
                                        RouterSite("cell", "10.0.0.2", 7500)],
                       lease_ms=3000)  # fmt: skip
    names = {i.name for i in fleet_identities(spec, [RouterSite("base"), RouterSite("cell")])}
    assert set(pki.configs) | {"router-base", "router-cell"} == names
    base = json.loads(pki.routers["base"].read_text().split("\n", 1)[1])
    cell = json.loads(pki.routers["cell"].read_text().split("\n", 1)[1])
    assert "connect" not in base and cell["connect"]["endpoints"] == ["tls/10.0.0.1:7500"]
    assert base["listen"]["endpoints"] == ["tls/0.0.0.0:7500"]
    assert base["access_control"] == cell["access_control"]  # every router enforces the same
    subjects = {s["id"] for s in base["access_control"]["subjects"]}
    assert {"robot-excavator-0", "robot-spotter-0", "sim", "host", "router-cell"} <= subjects
    for path in [*pki.configs.values(), *pki.routers.values()]:
        zenoh.Config.from_file(str(path))  # zenoh accepts every rendered file
    robot = json.loads(pki.config("robot-spotter-0").read_text().split("\n", 1)[1])
    assert robot["connect"]["endpoints"] == ["tls/127.0.0.1:7500"]  # its own machine's router
    tls = robot["transport"]["link"]["tls"]
    assert tls["connect_certificate"] == str(tmp_path / "robot-spotter-0.pem")
    assert robot["transport"]["link"]["tx"]["lease"] == 3000


def test_swarm_up_gives_every_process_its_own_identity_unless_insecure(tmp_path: Path) -> None:
    spec = load_fleet(SMALL)
    endpoint = "tcp/127.0.0.1:7599"
    pki = render_fleet(spec, tmp_path / "pki", [secure_endpoint(endpoint)])
    secure = {p.name: p.cmd for p in plan(spec, endpoint, tmp_path, pki=pki)}
    assert "--listen" not in secure["router"]  # it would replace the TLS listener
    router_cfg = json.loads(pki.routers["router"].read_text().split("\n", 1)[1])
    assert router_cfg["listen"]["endpoints"] == ["tls/127.0.0.1:7599"]
    for name, cmd in secure.items():
        if name == "router":
            continue
        cfg = Path(cmd[cmd.index("--zenoh-config") + 1])
        assert "--connect" not in cmd
        want = {"host": "host", "sim": "sim"}.get(name, f"robot-{name.split()[-1]}")
        assert cfg == pki.config(want), (name, cfg)
    insecure = {p.name: p.cmd for p in plan(spec, endpoint, tmp_path)}
    assert insecure["router"][-2:] == ("--listen", endpoint)
    assert all("--connect" in c for n, c in insecure.items() if n != "router")
    with pytest.raises(ValueError, match="not tcp/HOST:PORT"):
        secure_endpoint("udp/127.0.0.1:7447")


def test_swarm_certs_cli_writes_the_files_and_refuses_bad_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "certs"
    assert main(["certs", str(SMALL), "--out", str(out), "--router", "a=10.1.0.1"]) == 0
    printed = capsys.readouterr().out
    assert "swarm router --config" in printed and "robot-infantry-1" in printed
    assert (out / "robot-infantry-1.pem").exists() and (out / "configs/router-a.json5").exists()
    with pytest.raises(SystemExit):
        main(["certs", str(SMALL), "--out", str(out), "--router", "no-host"])
    assert "expected NAME=HOST" in capsys.readouterr().err
    assert main(["certs", str(SMALL), "--out", str(out), "--lease-ms", "5"]) == 2


def test_the_shipped_profile_is_what_swarm_certs_renders_for_the_small_fleet() -> None:
    from swarm_cli.certs import fleet_configs

    _, docs = fleet_configs(load_fleet(SMALL), Path("certs"),
                            [RouterSite("router", "127.0.0.1", 7448)])  # fmt: skip
    zdir = REPO / "deploy" / "zenoh"
    for name, identity in (("router-tls-acl.json5", "router"), ("client-tls.json5", "console")):
        text = "\n".join(
            x for x in (zdir / name).read_text().splitlines() if not x.startswith("//")
        )
        assert json.loads(text) == docs[identity], f"{name} is stale: rerender it (see its header)"
