"""``swarm experiment fig5 --cluster`` on real Dask processes over loopback.

A ``dask scheduler`` (127.0.0.1, free ports, dashboard on loopback) and ``dask worker``
processes run the smoke profile (small map, one team: 2 configurations x 2 runs x 200 steps)
with the real mining runner; the results must equal, field for field (timings aside), a run of
the same protocol in this process. One worker is SIGKILLed mid-run, the scheduler is killed
mid-protocol, a worker with other code is refused, and ``local:N`` runs a crashing runner.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest

from swarm_cli import cluster as cl
from swarm_cli import experiment as ex
from swarm_cli.mining_batch import DEFAULT_LIBRARY

from .harness import REPO, SWARM, Proc, Procs, free_tcp_port, wait_until

pytestmark = pytest.mark.integration

DASK = (sys.executable, "-m", "dask")
RUNNERS = "tests.integration.cluster_runners"
TIMING = ("seconds", "steps_per_s")  # the only fields that may differ between two runs
ARGS = ["experiment", "fig5", "--profile", "smoke", "--maps", "small", "--teams", "1"]
START_TIMEOUT = 90.0  # a worker imports numpy, numba and Dask on a loaded 2-core machine
RUN_TIMEOUT = 300.0


def _protocol() -> ex.Protocol:
    return ex.build_protocol("smoke", maps=["small"], teams=[1])


def _records(out: Path) -> dict[str, dict[str, Any]]:
    recs = {}
    for p in sorted((out / "runs").rglob("*.json")):
        rec = json.loads(p.read_text(encoding="utf-8"))  # every stored file is whole JSON
        recs[p.relative_to(out).as_posix()] = {k: v for k, v in rec.items() if k not in TIMING}
    return recs


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The smoke protocol run here, in this process (the local path)."""
    out = tmp_path_factory.mktemp("local")
    report = ex.execute(_protocol(), out, jobs=1, progress=None)
    assert (report.done, report.failures) == (4, [])
    return _records(out)


def _scheduler(procs: Procs, name: str = "scheduler") -> tuple[str, int, Proc]:
    port, dash = free_tcp_port(), free_tcp_port()
    cmd = [*DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--dashboard-address", f"127.0.0.1:{dash}"]
    proc = procs.spawn(cmd, name)
    proc.wait_for_line("Scheduler at:", START_TIMEOUT)
    return f"tcp://127.0.0.1:{port}", dash, proc


def _worker_cmd(address: str, name: str, scratch: Path) -> list[str]:
    return [
        *DASK, "worker", address, "--name", name, "--nthreads", "1", "--no-nanny",
        "--host", "127.0.0.1", "--no-dashboard", "--local-directory", str(scratch / name),
    ]  # fmt: skip


def _workers(procs: Procs, address: str, names: list[str], env: dict[str, str]) -> list[Proc]:
    scratch = procs.log_dir or Path("/tmp")
    ws = [procs.spawn(_worker_cmd(address, n, scratch), n, env=env) for n in names]
    for w in ws:
        w.wait_for_line("Registered to:", START_TIMEOUT)
    return ws


@pytest.fixture
def markers(tmp_path: Path) -> Iterator[Path]:
    d = tmp_path / "markers"
    d.mkdir()
    yield d
    (d / "release").touch()  # a held run still waiting finishes instead of idling


def _held(markers: Path, config: str, run: int) -> dict[str, str]:
    return {
        "HITAB_TEST_MARKERS": str(markers),
        "HITAB_TEST_HOLD": f"{config}-{ex.run_seed(0, run)}",
    }


def _pid_file(markers: Path, config: str, run: int) -> Path:
    return markers / f"{config}-{ex.run_seed(0, run)}.pid"


def test_a_worker_killed_mid_run_loses_only_that_run(
    procs: Procs, tmp_path: Path, markers: Path, reference: dict[str, dict[str, Any]]
) -> None:
    address, dash, _ = _scheduler(procs)
    held = ("small-1-hierarchy", 0)
    workers = _workers(procs, address, ["w1", "w2"], _held(markers, *held))
    out = tmp_path / "out"
    cmd = [*SWARM, *ARGS, "--out", str(out), "--cluster", address]
    command = procs.spawn([*cmd, "--runner", f"{RUNNERS}:held_runner"], "fig5")

    pid_file = _pid_file(markers, *held)
    assert wait_until(pid_file.exists, RUN_TIMEOUT), command.log()
    victim = int(pid_file.read_text())
    assert victim in {w.popen.pid for w in workers}  # --no-nanny: the worker runs the run
    os.kill(victim, signal.SIGKILL)

    assert command.popen.wait(RUN_TIMEOUT) == 0, command.log()
    log = command.log()
    assert f"Dask dashboard: http://127.0.0.1:{dash}/status" in log
    assert f"died running small-1-hierarchy run 0 seed {ex.run_seed(0, 0)}" in log
    assert "1 run(s) were rerun after their worker died" in log
    assert "4 run(s) done, 0 skipped, 0 failed" in log
    assert "[" + "#" * 24 + "] 4/4 runs" in log and "ETA" in log
    assert _records(out) == reference  # bit-identical to the local run, timings aside
    assert not list(out.rglob("*.tmp"))

    # Resumable: everything is on disk, so a rerun does nothing (and needs no cluster).
    again = subprocess.run(
        [*SWARM, *ARGS, "--out", str(out), "--jobs", "1"],
        capture_output=True, text=True, cwd=REPO, timeout=RUN_TIMEOUT,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert again.returncode == 0 and "0 run(s) done, 4 skipped, 0 failed" in again.stdout


def test_the_scheduler_going_away_stops_the_command_and_keeps_finished_runs(
    procs: Procs, tmp_path: Path, markers: Path, reference: dict[str, dict[str, Any]]
) -> None:
    address, _, scheduler = _scheduler(procs)
    held = ("small-1-hierarchy", 1)  # the third run: the two before it can finish first
    _workers(procs, address, ["w1"], _held(markers, *held))
    out = tmp_path / "out"
    cmd = [*SWARM, *ARGS, "--out", str(out), "--cluster", address]
    command = procs.spawn([*cmd, "--runner", f"{RUNNERS}:held_runner"], "fig5")

    assert wait_until(_pid_file(markers, *held).exists, RUN_TIMEOUT), command.log()
    scheduler.popen.send_signal(signal.SIGKILL)

    assert command.popen.wait(RUN_TIMEOUT) == 3, command.log()
    log = command.log()
    assert f"the Dask scheduler at {address} went away" in log
    assert f"finished runs are in {out}/runs, rerun to resume" in log
    stored = _records(out) if (out / "runs").exists() else {}
    assert len(stored) < 4 and all(reference[k] == v for k, v in stored.items())
    assert not list(out.rglob("*.tmp"))  # nothing half-written

    # Resume on this machine: only the missing runs run, and the whole set is the reference.
    report = ex.execute(_protocol(), out, jobs=1, progress=None)
    assert (report.skipped, report.done) == (len(stored), 4 - len(stored))
    assert _records(out) == reference


def _stale_worker(procs: Procs, address: str, tmp_path: Path, name: str) -> Proc:
    """A worker running the packages as of "another commit": one file differs."""
    other = tmp_path / "other"
    if not other.exists():
        for pkg in ("swarm_agent", "controller_host", "sim_bridge", "swarm_cli"):
            shutil.copytree(REPO / pkg, other / pkg, ignore=shutil.ignore_patterns("__pycache__"))
        with open(other / "swarm_cli" / "experiment.py", "a", encoding="utf-8") as f:
            f.write("\n# another version\n")
    log_path = tmp_path / "logs" / f"{name}.log"
    with open(log_path, "wb") as fh:  # not procs.spawn: that puts this checkout on the path
        popen = subprocess.Popen(
            _worker_cmd(address, name, tmp_path),
            stdout=fh, stderr=subprocess.STDOUT, cwd=tmp_path, start_new_session=True,
            env={**os.environ, "PYTHONPATH": str(other), "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
    stale = Proc(name, popen, log_path)
    procs.procs.append(stale)
    stale.wait_for_line("Registered to:", START_TIMEOUT)
    return stale


def test_a_worker_with_other_code_is_refused(
    procs: Procs, tmp_path: Path, markers: Path, reference: dict[str, dict[str, Any]]
) -> None:
    address, _, _ = _scheduler(procs)
    _stale_worker(procs, address, tmp_path, "stale1")
    out = tmp_path / "out"
    res = subprocess.run(
        [*SWARM, *ARGS, "--out", str(out), "--cluster", address],
        capture_output=True, text=True, cwd=REPO, timeout=RUN_TIMEOUT,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert res.returncode == 2, res.stdout + res.stderr
    mine = cl.environment()["code"][:12]
    assert "refused worker tcp://127.0.0.1:" in res.stderr
    assert f"on the worker, {mine} on the client" in res.stderr
    assert "no usable Dask worker" in res.stderr
    assert not out.exists()

    # A stale worker joining mid-protocol is refused on its first run, which goes elsewhere.
    held = ("small-1-hierarchy", 0)
    _workers(procs, address, ["good"], _held(markers, *held))
    cmd = [*SWARM, *ARGS, "--out", str(out), "--cluster", address]
    command = procs.spawn([*cmd, "--runner", f"{RUNNERS}:held_runner"], "fig5")
    assert wait_until(_pid_file(markers, *held).exists, RUN_TIMEOUT), command.log()
    _stale_worker(procs, address, tmp_path, "stale2")  # the good one is busy: it gets a run
    command.wait_for_line("refused worker", RUN_TIMEOUT)
    (markers / "release").touch()
    assert command.popen.wait(RUN_TIMEOUT) == 0, command.log()
    assert "4 run(s) done, 0 skipped, 0 failed" in command.log()
    assert _records(out) == reference


def test_local_cluster_reports_a_crashing_run_and_finishes_the_others(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarm_cli.main import main

    argv = [*ARGS, "--teams", "1,2", "--out", str(tmp_path), "--cluster", "local:2"]
    assert main([*argv, "--runner", f"{RUNNERS}:crashing_runner"]) == 1
    cap = capsys.readouterr()
    assert "Dask dashboard: http://127.0.0.1:" in cap.out
    assert "on 2 Dask worker thread(s) at tcp://127.0.0.1:" in cap.out
    seed = ex.run_seed(0, 1)
    for name in ("small-1-baseline", "small-2-baseline"):
        assert f"FAILED {name} run 1 seed {seed}: RuntimeError: simulated crash" in cap.err
    assert len(list((tmp_path / "runs").rglob("*.json"))) == 8 - 2
    assert "6 run(s) done, 0 skipped, 2 failed" in cap.out


# ---- the worker's checks, without processes --------------------------------------------------
def _task_data() -> dict[str, Any]:
    t = _protocol().tasks()[0]
    return {
        "map": t.config.map_name, "teams": t.config.teams, "behavior": t.config.behavior,
        "run": t.run, "seed": t.seed, "steps": t.steps, "sample_every": t.sample_every,
        "library_dir": None,
    }  # fmt: skip


def test_a_worker_refuses_another_package_version_or_library() -> None:
    env = cl.environment()
    lib = cl.pack_library(DEFAULT_LIBRARY)
    runner = f"{RUNNERS}:fake_runner"
    ok = cl.run_on_worker(_task_data(), runner, env, lib.as_tuple())
    assert ok["status"] == "ok" and json.loads(ok["record"])["seed"] == _task_data()["seed"]

    older = {**env, "hitab-swarm": "0.0.9"}
    res = cl.run_on_worker(_task_data(), runner, older, lib.as_tuple())
    assert res["status"] == "refused"
    assert f"hitab-swarm {env['hitab-swarm']} on the worker, 0.0.9 on the client" in res["reason"]

    other = cl.LibraryPayload("0" * 64, lib.data, lib.files)  # bytes of another library
    res = cl.run_on_worker(_task_data(), runner, env, other.as_tuple())
    assert res["status"] == "refused" and "differs from the client's 000000000000" in res["reason"]


def test_library_payload_round_trips_and_rejects_hostile_names(tmp_path: Path) -> None:
    lib = cl.pack_library(DEFAULT_LIBRARY)
    got = cl.unpack_library(lib.digest, lib.data, tmp_path)
    names = sorted(p.name for p in DEFAULT_LIBRARY.glob("*.v*.json"))
    assert sorted(p.name for p in got.iterdir()) == names and lib.files == len(names)
    for n in names:
        assert (got / n).read_bytes() == (DEFAULT_LIBRARY / n).read_bytes()
    assert cl.unpack_library(lib.digest, lib.data, tmp_path) == got  # unpacked once per hash

    import hashlib
    import zlib

    doc = {"format": cl.PAYLOAD_FORMAT, "files": {"../escape.v1.json": b"{}"}}
    data = zlib.compress(msgpack.packb(doc, use_bin_type=True))
    with pytest.raises(ValueError, match=re.escape("bad entry '../escape.v1.json'")):
        cl.unpack_library(hashlib.sha256(data).hexdigest(), data, tmp_path / "x")
    assert not (tmp_path / "escape.v1.json").exists()
    with pytest.raises(ValueError, match="not a sha256"):
        cl.unpack_library("../../etc", data, tmp_path)


@pytest.mark.parametrize("spec", ["local", "local:0", "local:x", "", ":8786", "host:"])
def test_bad_cluster_addresses_are_refused_by_name(spec: str) -> None:
    with pytest.raises(cl.ClusterError, match="--cluster"):
        cl.parse_cluster(spec)
    assert cl.parse_cluster("10.0.0.5:8786") == ("remote", "tcp://10.0.0.5:8786")
    assert cl.parse_cluster("local:3") == ("local", 3)
