"""``swarm experiment fig5 --cluster``: the protocol's runs on a Dask distributed cluster.

The runs of a protocol are independent and seeded, so any Dask cluster can run them: a
scheduler started by hand on a lab's machines, one from ``dask ssh``, dask-jobqueue on Slurm,
the Dask Kubernetes operator, or ``local:N`` (a loopback ``LocalCluster`` of N processes).

What crosses the network, and what does not:

- **Code** is not shipped. Every worker has hitab-swarm installed (the same commit as the
  client); a task names :func:`run_on_worker` by its module path. Before its first run a worker
  proves it runs the same code: :func:`environment` (package version, a sha256 over the
  packages' sources and the hierarchy specs the runner reads, and the versions of python,
  numpy, numba, pymunk and msgpack) must equal the client's, or the worker is refused: the
  client prints why and retires it, and the run goes to another worker.
- **The behavior library** is shipped with every task as plain data: the library folder's
  ``<name>.v<N>.json`` files packed with msgpack, compressed, and named by the sha256 of those
  bytes. A worker checks the hash before it unpacks anything, then keeps one copy per hash in
  its local directory. No shared file system is needed.
- **Results** come back as the run's JSON text; only the client writes them, atomically
  (``experiment.store_run``), so nothing a worker does can leave a half-written file.

Dask itself pickles tasks and results between the client, the scheduler and the workers: the
cluster is a trusted environment (docs/cluster.md, security notes).

Faults: a worker that dies mid-run loses only that run; the scheduler reruns it on another
worker (Dask's ``allowed-failures`` bound, :data:`ALLOWED_FAILURES` for ``local:N``); a run
that raises is a :class:`~swarm_cli.experiment.Failure` like on one machine; the scheduler
going away stops the command with :class:`ClusterError` (finished runs stay on disk).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import logging
import os
import re
import shutil
import sys
import tempfile
import threading
import uuid
import zlib
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import CancelledError
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, TextIO

import msgpack

from swarm_cli.experiment import (
    RUN_FORMAT,
    Config,
    ExperimentError,
    Failure,
    Runner,
    Task,
    _jsonable,
    run_task,
)

__all__ = [
    "ALLOWED_FAILURES",
    "ClusterError",
    "ClusterSession",
    "LibraryPayload",
    "connect",
    "environment",
    "environment_differences",
    "library_for",
    "pack_library",
    "parse_cluster",
    "run_on_worker",
    "unpack_library",
]

#: How often a run may lose its worker before it counts as failed (``local:N``; a scheduler
#: you start yourself uses its own ``distributed.scheduler.allowed-failures``, default 3).
ALLOWED_FAILURES = 3
#: Seconds to wait for the scheduler to answer, and for the first worker to join it.
CONNECT_TIMEOUT = 30.0
WORKER_TIMEOUT = 120.0
# How often the client looks for workers that joined while every run out is still running.
_REFILL_S = 5.0

PAYLOAD_FORMAT = "hitab-swarm/library-payload/1"
# A library is ~0.2 MB of JSON; these bounds only stop a hostile or broken payload.
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
MAX_LIBRARY_FILES = 10_000
# The files Library.load reads (swarm_agent.library); nothing else is shipped or unpacked.
_LIBRARY_FILE = re.compile(r"^[A-Za-z_@][A-Za-z0-9_.:-]{0,63}\.v\d{1,9}\.json$")

_PACKAGES = ("swarm_agent", "controller_host", "sim_bridge", "swarm_cli")
_REPO = Path(__file__).resolve().parent.parent
# Results depend on these beyond our own code (pymunk's solver, numba's float kernels).
_DEPENDENCIES = ("numpy", "numba", "pymunk", "msgpack")


class ClusterError(ExperimentError):
    """The cluster cannot be reached, has no usable worker, or went away mid-protocol."""


# ---- what a worker must share with the client ----------------------------------------------
def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _code_hash(root: Path = _REPO) -> str:
    """sha256 over every source file of the four packages and the hierarchy specs, by path."""
    h = hashlib.sha256()
    files = [p for pkg in _PACKAGES for p in (root / pkg).rglob("*.py")]
    files += list((root / "deploy" / "hierarchies").glob("*.toml"))
    for p in sorted(files, key=lambda p: p.relative_to(root).as_posix()):
        if "__pycache__" in p.parts:
            continue
        data = p.read_bytes()
        h.update(f"{p.relative_to(root).as_posix()}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


@lru_cache(maxsize=1)
def environment() -> dict[str, str]:
    """What makes this process's runs bit-identical to another's: versions and a code hash."""
    env = {
        "hitab-swarm": _version("hitab-swarm"),
        "code": _code_hash(),
        "python": f"{sys.version_info.major}.{sys.version_info.minor}",
    }
    env.update({d: _version(d) for d in _DEPENDENCIES})
    return env


def environment_differences(mine: Mapping[str, str], theirs: Mapping[str, str]) -> list[str]:
    """Human-readable differences, ``name: worker X, client Y``; empty when they match."""
    out = []
    for k in sorted(set(mine) | set(theirs)):
        a, b = theirs.get(k, "missing"), mine.get(k, "missing")
        if a != b:
            if k == "code":
                a, b = a[:12], b[:12]
            out.append(f"{k} {a} on the worker, {b} on the client")
    return out


# ---- the behavior library as plain data ----------------------------------------------------
@dataclass(frozen=True, slots=True)
class LibraryPayload:
    """A library folder as bytes: zlib(msgpack({format, files})), named by its sha256."""

    digest: str
    data: bytes
    files: int

    def as_tuple(self) -> tuple[str, bytes]:
        """What a task carries: ``(digest, data)``."""
        return self.digest, self.data


def library_for(library_dir: str | Path | None) -> Path | None:
    """The library to ship: ``library_dir``, else the repository's trained one if present."""
    if library_dir is not None:
        return Path(library_dir)
    from swarm_cli.mining_batch import DEFAULT_LIBRARY

    return DEFAULT_LIBRARY if DEFAULT_LIBRARY.is_dir() else None


def pack_library(path: str | Path) -> LibraryPayload:
    """Pack the library files of ``path`` (``<name>.v<N>.json``) for shipping.

    Raises:
        ClusterError: ``path`` is not a folder, or holds no library file.
    """
    root = Path(path)
    if not root.is_dir():
        raise ClusterError(f"no behavior library at {root}")
    names = sorted(p.name for p in root.iterdir() if _LIBRARY_FILE.match(p.name) and p.is_file())
    if not names:
        raise ClusterError(f"behavior library {root} has no <name>.v<N>.json files")
    doc = {"format": PAYLOAD_FORMAT, "files": {n: (root / n).read_bytes() for n in names}}
    data = zlib.compress(msgpack.packb(doc, use_bin_type=True), 6)
    return LibraryPayload(hashlib.sha256(data).hexdigest(), data, len(names))


def unpack_library(digest: str, data: bytes, cache_root: str | Path) -> Path:
    """Check ``data`` against ``digest`` and unpack it once to ``cache_root/<digest>/``.

    Returns:
        The library folder (reused when this digest was unpacked before).

    Raises:
        ValueError: the hash does not match, or the payload is malformed (a file name that is
            not a library file, too many or too large files, not the payload format).
    """
    if not isinstance(data, bytes) or len(data) > MAX_PAYLOAD_BYTES:
        raise ValueError("library payload is not bytes or is too large")
    if not re.fullmatch(r"[0-9a-f]{64}", str(digest)):
        raise ValueError(f"library digest {digest!r} is not a sha256")
    got = hashlib.sha256(data).hexdigest()
    if got != digest:
        raise ValueError(f"library payload hash {got[:12]} differs from the client's {digest[:12]}")
    dest = Path(cache_root) / f"hitab-library-{digest}"
    if dest.is_dir():
        return dest
    z = zlib.decompressobj()
    raw = z.decompress(data, MAX_PAYLOAD_BYTES)
    if z.unconsumed_tail:
        raise ValueError("library payload unpacks to more than the size limit")
    doc = msgpack.unpackb(raw, raw=False, max_map_len=MAX_LIBRARY_FILES + 2)
    files = doc.get("files") if isinstance(doc, dict) else None
    if (
        not isinstance(doc, dict)
        or doc.get("format") != PAYLOAD_FORMAT
        or not isinstance(files, dict)
    ):
        raise ValueError(f"library payload is not {PAYLOAD_FORMAT}")
    for name, body in files.items():
        if (
            not isinstance(name, str)
            or not _LIBRARY_FILE.match(name)
            or not isinstance(body, bytes)
        ):
            raise ValueError(f"library payload holds a bad entry {str(name)[:80]!r}")
    Path(cache_root).mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".hitab-library-", dir=cache_root))
    try:
        for name, body in files.items():
            (tmp / name).write_bytes(body)
        os.replace(tmp, dest)  # a whole folder or none; another thread may have won the race
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not dest.is_dir():
            raise
    return dest


# ---- the worker side -----------------------------------------------------------------------
def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def _cache_root() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().local_directory)
    except (ImportError, ValueError):
        return tempfile.gettempdir()


def _task_data(task: Task) -> dict[str, Any]:
    c = task.config
    return {
        "map": c.map_name,
        "teams": c.teams,
        "behavior": c.behavior,
        "run": task.run,
        "seed": task.seed,
        "steps": task.steps,
        "sample_every": task.sample_every,
        "library_dir": task.library_dir,
    }


def _task_from(data: Mapping[str, Any], library_dir: str | None) -> Task:
    return Task(
        Config(str(data["map"]), int(data["teams"]), str(data["behavior"])),
        int(data["run"]),
        int(data["seed"]),
        int(data["steps"]),
        int(data["sample_every"]),
        library_dir,
    )


def run_on_worker(
    task: Mapping[str, Any],
    runner: str,
    expected: Mapping[str, str],
    library: tuple[str, bytes] | None,
) -> dict[str, Any]:
    """One run, on a Dask worker; every argument and the answer are plain data.

    Args:
        task: the run (map, teams, behavior, run, seed, steps, sample_every, library_dir).
        runner: ``module:function`` of the one-run function, imported here.
        expected: the client's :func:`environment`; a worker that differs refuses the run.
        library: ``(sha256, bytes)`` of the behavior library, or None to use ``library_dir``.

    Returns:
        ``{"status": "ok", "record": <the run's JSON text>}``, ``{"status": "failed",
        "error": ...}`` (the run raised) or ``{"status": "refused", "worker": ...,
        "reason": ...}`` (this worker cannot make runs identical to the client's).
    """
    diff = environment_differences(dict(expected), environment())
    if diff:
        return {"status": "refused", "worker": _worker_address(), "reason": "; ".join(diff)}
    library_dir = task.get("library_dir")
    if library is not None:
        try:
            library_dir = str(unpack_library(library[0], library[1], _cache_root()))
        except (ValueError, OSError, zlib.error) as e:
            reason = f"behavior library: {type(e).__name__}: {e}"
            return {"status": "refused", "worker": _worker_address(), "reason": reason}
    res = run_task(_task_from(task, library_dir), runner)
    if isinstance(res, Failure):
        return {"status": "failed", "error": res.error}
    try:
        text = json.dumps(res, default=_jsonable)
    except (TypeError, ValueError) as e:
        return {"status": "failed", "error": f"result is not JSON: {e}"}
    return {"status": "ok", "record": text}


# ---- the client side -----------------------------------------------------------------------
def parse_cluster(spec: str) -> tuple[str, int | str]:
    """``("local", N)`` for ``local:N``, ``("remote", address)`` for a scheduler address.

    Raises:
        ClusterError: ``local:`` without a positive worker count, or an empty address.
    """
    spec = spec.strip()
    if spec.startswith("local"):
        _, _, n = spec.partition(":")
        if not n.isdigit() or int(n) < 1:
            raise ClusterError(f"--cluster {spec!r}: want local:N with N >= 1 worker processes")
        return "local", int(n)
    if not spec or spec.endswith(":") or spec.startswith(":"):
        raise ClusterError(f"--cluster {spec!r}: want tcp://HOST:PORT or local:N")
    return "remote", spec if "://" in spec else f"tcp://{spec}"


def _runner_name(runner: str | Runner) -> str:
    if isinstance(runner, str):
        return runner
    mod, name = getattr(runner, "__module__", None), getattr(runner, "__qualname__", "")
    if not mod or "<" in name or mod == "__main__":
        raise ClusterError(f"runner {runner!r} is not importable by name on a worker")
    return f"{mod}:{name}"


class ClusterSession:
    """A connected Dask client that runs protocol tasks (see :func:`connect`).

    Attributes:
        address: the scheduler's address.
        dashboard: the Dask dashboard's URL, or None.
        slots: worker threads of the compatible workers when connected.
        retried: runs rerun after their worker died.
    """

    def __init__(
        self, client: Any, *, library: LibraryPayload | None, stream: TextIO | None
    ) -> None:
        self.client = client
        self.library = library
        self.stream = stream
        self.env = environment()
        self.address = str(client.scheduler.address)
        info = client.scheduler_info()
        self.dashboard: str | None = (
            client.dashboard_link if "dashboard" in info.get("services", {}) else None
        )
        self.slots = 0
        self.retried = 0
        self.refused: dict[str, str] = {}
        self._lock = threading.Lock()
        self._live: dict[str, Task] = {}

    # -- set-up ---------------------------------------------------------------------------
    def check_workers(self) -> None:
        """Wait for a worker, refuse (retire) incompatible ones, count the usable slots.

        Raises:
            ClusterError: no worker joined in time, or none runs the client's code.
        """
        try:
            self.client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except (TimeoutError, OSError) as e:
            raise ClusterError(
                f"no Dask worker joined {self.address} within {WORKER_TIMEOUT:.0f} s ({e}); "
                f"start some: dask worker {self.address} --nthreads 1"
            ) from None
        answers = self.client.run(environment, on_error="return")
        threads = self.client.nthreads()
        good = 0
        for addr, env in sorted(answers.items()):
            if not isinstance(env, dict):
                why = f"{type(env).__name__}: {env}" if isinstance(env, BaseException) else env
                self._refuse(addr, f"cannot run hitab-swarm ({why!s:.200})")
                continue
            diff = environment_differences(self.env, env)
            if diff:
                self._refuse(addr, "; ".join(diff))
                continue
            good += threads.get(addr, 1)
            if threads.get(addr, 1) > 1:
                self._note(
                    f"note: worker {addr} has {threads[addr]} threads; runs are CPU-bound "
                    "Python, so start workers with --nthreads 1 (and --nworkers N)"
                )
        if not good:
            raise ClusterError(
                f"no usable Dask worker at {self.address}: "
                + "; ".join(f"{a}: {r}" for a, r in self.refused.items())
            )
        self.slots = good

    def _refuse(self, worker: str, reason: str) -> None:
        first = worker not in self.refused
        self.refused[worker] = reason
        if first:
            self._note(
                f"refused worker {worker}: {reason}; install the client's hitab-swarm commit "
                "and dependencies there (docs/cluster.md)"
            )
            with contextlib.suppress(Exception):  # it may be gone already
                self.client.retire_workers(workers=[worker], close_workers=True)

    def _note(self, text: str) -> None:
        if self.stream is not None:
            # On a terminal, clear the progress line being redrawn in place first.
            tty = getattr(self.stream, "isatty", lambda: False)()
            with self._lock:
                self.stream.write(("\r\x1b[K" if tty else "") + text + "\n")
                self.stream.flush()

    def _on_event(self, event: tuple[float, Any]) -> None:
        # Runs on the client's event-loop thread: the scheduler's "all" topic.
        msg = event[1] if isinstance(event, tuple) and len(event) == 2 else None
        if not isinstance(msg, dict) or msg.get("action") != "remove-worker":
            return
        if msg.get("expected"):
            return  # retired (e.g. refused) or scaled down: its runs are not lost work
        with self._lock:
            lost = [self._live[k] for k in msg.get("processing-tasks", ()) if k in self._live]
            self.retried += len(lost)
        for t in lost:
            self._note(
                f"worker {msg.get('worker')} died running {t.config.name} run {t.run} seed "
                f"{t.seed}; Dask reruns it on another worker"
            )

    # -- running --------------------------------------------------------------------------
    def run(
        self,
        tasks: Sequence[Task],
        runner: str | Runner,
        settle: Callable[[Task, dict[str, Any] | Failure], None],
    ) -> None:
        """Run ``tasks`` on the cluster; ``settle(task, record or Failure)`` as each ends.

        At most one run per worker thread is out at a time: a worker then holds only the run
        it is running (a dying worker loses that one and no queued one), and runs go out in
        task order, so partial results cover every configuration early, as on one machine.

        Raises:
            ClusterError: the scheduler went away (the settled runs are kept), or no usable
                worker is left.
            KeyboardInterrupt: interrupted; the outstanding runs are cancelled.
        """
        from distributed import wait
        from distributed.scheduler import KilledWorker

        name = _runner_name(runner)
        lib = self.library.as_tuple() if self.library is not None else None
        waiting = deque(tasks)
        futures: dict[str, Any] = {}  # key -> future, for the runs that are out

        def top_up() -> None:
            room = max(1, self._usable_threads()) - len(futures)
            while waiting and room > 0:
                task = waiting.popleft()
                key = f"fig5-{task.config.name}-run{task.run:03d}-{uuid.uuid4().hex[:8]}"
                with self._lock:
                    self._live[key] = task
                futures[key] = self.client.submit(
                    run_on_worker, _task_data(task), name, self.env, lib, key=key, pure=False
                )
                room -= 1

        self.client.subscribe_topic("all", self._on_event)
        try:
            while waiting or futures:
                top_up()
                try:  # wake up now and then to give work to workers that joined since
                    done, _ = wait(
                        list(futures.values()), timeout=_REFILL_S, return_when="FIRST_COMPLETED"
                    )
                except TimeoutError:
                    continue
                for fut in done:
                    key = str(fut.key)
                    futures.pop(key, None)
                    with self._lock:
                        task = self._live.pop(key)
                    retry = self._settle_one(fut, task, settle, KilledWorker)
                    if retry:
                        waiting.appendleft(task)
        except (OSError, CancelledError) as e:  # a call to the scheduler failed
            if self.client.status != "running":
                raise self._lost() from None
            raise ClusterError(f"the Dask scheduler at {self.address}: {e}") from e
        except BaseException:
            if self.client.status == "running":
                with contextlib.suppress(Exception):
                    self.client.cancel(list(futures.values()))
            raise
        finally:
            with contextlib.suppress(Exception):
                self.client.unsubscribe_topic("all")
        if self.retried:
            self._note(f"{self.retried} run(s) were rerun after their worker died")

    def _settle_one(
        self,
        fut: Any,
        task: Task,
        settle: Callable[[Task, dict[str, Any] | Failure], None],
        killed: type[Exception],
    ) -> bool:
        """Settle one finished future; True when the run must go out again (refused)."""
        try:
            out = fut.result()
        except killed as e:
            n = getattr(e, "allowed_failures", ALLOWED_FAILURES) + 1
            settle(task, _fail(task, f"KilledWorker: its worker died {n} times while running it"))
            return False
        except CancelledError:
            if self.client.status != "running":
                raise self._lost() from None
            settle(task, _fail(task, "cancelled on the cluster"))
            return False
        except Exception as e:  # e.g. the worker could not import the task's function
            settle(task, _fail(task, f"{type(e).__name__}: {e}"))
            return False
        finally:
            fut.release()
        status = out.get("status") if isinstance(out, dict) else None
        if status == "ok":
            settle(task, _record(task, out.get("record")))
        elif status == "refused":
            self._refuse(str(out.get("worker")), str(out.get("reason")))
            if not self._usable_threads():
                raise ClusterError(
                    f"no usable Dask worker left at {self.address}: "
                    + "; ".join(f"{a}: {r}" for a, r in self.refused.items())
                )
            return True
        else:
            settle(task, _fail(task, str(out.get("error") if status else out)))
        return False

    def _usable_threads(self) -> int:
        return sum(n for w, n in self.client.nthreads().items() if w not in self.refused)

    def _lost(self) -> ClusterError:
        return ClusterError(f"the Dask scheduler at {self.address} went away (connection lost)")


def _fail(task: Task, error: str) -> Failure:
    return Failure(task.config.name, task.run, task.seed, error)


def _record(task: Task, text: Any) -> dict[str, Any] | Failure:
    """The worker's JSON record, checked to be the run that was asked for."""
    try:
        rec = json.loads(text)
    except (TypeError, ValueError) as e:
        return _fail(task, f"worker sent an unreadable result: {e}")
    want = {"format": RUN_FORMAT, "config": task.config.name, "run": task.run, "seed": task.seed}
    got = {k: rec.get(k) for k in want} if isinstance(rec, dict) else {}
    if got != want:
        return _fail(task, f"worker sent the result of {got}, want {want}")
    return rec


@contextlib.contextmanager
def connect(
    spec: str,
    *,
    library_dir: str | Path | None,
    stream: TextIO | None = sys.stderr,
) -> Iterator[ClusterSession]:
    """Connect to the scheduler ``spec`` names (or start ``local:N``) and check its workers.

    Args:
        spec: ``tcp://HOST:PORT`` (or ``HOST:PORT``) of a running ``dask scheduler``, or
            ``local:N`` for a loopback cluster of N single-threaded worker processes.
        library_dir: behavior library shipped with every task (None: none is shipped).
        stream: where notes (refused workers, reruns) go.

    Raises:
        ClusterError: bad ``spec``, unreachable scheduler, or no usable worker.
    """
    import dask
    from distributed import Client, LocalCluster

    kind, where = parse_cluster(spec)
    # Dask's own logging config says INFO; follow the command's level (-v) instead.
    logging.getLogger("distributed").setLevel(logging.getLogger().getEffectiveLevel())
    library = pack_library(library_dir) if library_dir is not None else None
    cluster = None
    with contextlib.ExitStack() as stack:
        if kind == "local":
            stack.enter_context(
                dask.config.set(
                    {
                        "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                    }
                )
            )
            cluster = LocalCluster(
                n_workers=int(where),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                scheduler_port=0,
                dashboard_address="127.0.0.1:0",
                # Runs' errors and worker deaths are reported by the command itself; what is
                # left is shutdown chatter (a heartbeat racing the scheduler's close).
                silence_logs=logging.CRITICAL,
            )
            stack.callback(cluster.close)
            client = Client(cluster)
        else:
            try:
                client = Client(str(where), timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as e:
                raise ClusterError(
                    f"cannot reach the Dask scheduler at {where}: {e} (is `dask scheduler` "
                    "running there, and is its port open to this machine?)"
                ) from None
        session = ClusterSession(client, library=library, stream=stream)
        stack.callback(_close_client, session)
        try:
            session.check_workers()
        except OSError as e:
            raise ClusterError(f"the Dask scheduler at {session.address}: {e}") from None
        yield session


def _close_client(session: ClusterSession) -> None:
    client = session.client
    if client.status != "running":
        # The scheduler is gone (the command says so): closing retries the connection and
        # would log a traceback for each failure.
        for name in ("distributed", "distributed.client"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    with contextlib.suppress(Exception):
        client.close(timeout=5)
