"""``swarm experiment fig5``: the paper's experiment protocol (Section 7, Table 1, Figure 5).

Maps small and large x one, two and four teams (Table 1) x the trained controller hierarchy and
the baseline of trained individual behaviors: 12 configurations, R runs of S steps each, run in
batch mode over the cores. Every finished run is written atomically to
``DIR/runs/<config>/<run>.json`` and skipped when the command is run again, so a long protocol
can be stopped and resumed. At the end the runs are summarised into ``results.json``,
``results.csv``, ``series.csv``, ``table.md`` and ``fig5.png``.

Seeds (paired design): run *i* of every configuration uses the world seed
``run_seed(BASE, i)``, so hierarchy and baseline runs of one map, team count and run index
start from the same deposits, archer spawn points and archer and team positions.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import json
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

if TYPE_CHECKING:
    from swarm_cli.cluster import ClusterSession

__all__ = [
    "BEHAVIORS",
    "DEFAULT_RUNNER",
    "MAP_NAMES",
    "PROFILES",
    "TEAM_COUNTS",
    "Config",
    "ExperimentError",
    "Failure",
    "Profile",
    "Protocol",
    "Report",
    "Runner",
    "Task",
    "build_protocol",
    "collect",
    "execute",
    "project_wall_time",
    "register",
    "run",
    "run_seed",
    "with_library_digest",
    "write_outputs",
]

Runner = Callable[..., dict[str, Any]]
"""``run_configuration(*, map_name, teams, behavior, steps, seed, sample_every, library_dir)``."""

DEFAULT_RUNNER = "swarm_cli.mining_batch:run_configuration"
"""Imported inside each worker, so this module never needs the trained behaviors itself."""

RUN_FORMAT = "hitab-swarm/fig5-run/1"
RESULTS_FORMAT = "hitab-swarm/fig5-results/1"
MAP_NAMES = ("small", "large")
TEAM_COUNTS = (1, 2, 4)
BEHAVIORS = ("hierarchy", "baseline", "random")
SCRIPTED = ("random",)
"""Behaviors the world scripts itself: they run no library."""


@dataclass(frozen=True, slots=True)
class Profile:
    """Size of a protocol run: runs per configuration, steps per run, series sampling."""

    runs: int
    steps: int
    sample_every: int


# How the profiles were sized. One core steps `swarm sim run --behavior random` at
# 740 / 463 steps/s (small map, 1 / 4 teams) and 577 / 365 steps/s (large map), measured
# 2025-12 on this 2-core machine. "quick" runs 12 configurations x 5 runs x 3,000 steps =
# 180,000 steps: ~3 min on 2 cores at those rates, and within the 15-minute budget as long as
# the learned behaviors keep >= 100 steps/s per core (180,000 / (2 x 900 s)). "paper" is the
# paper's 50 runs x 100,000 steps (6e7 steps: days here; resumable). "smoke" is for tests.
PROFILES: dict[str, Profile] = {
    "smoke": Profile(runs=2, steps=200, sample_every=50),
    "quick": Profile(runs=5, steps=3_000, sample_every=100),
    "paper": Profile(runs=50, steps=100_000, sample_every=1_000),
}

# Probe one run this long to project the wall time of a big protocol with no finished runs.
_PROBE_STEPS = 200
_PROBE_ABOVE_STEPS = 1_000_000


class ExperimentError(ValueError):
    """An invalid protocol, or an output directory holding runs of a different protocol."""


@dataclass(frozen=True, slots=True)
class Config:
    """One configuration: a map, a team count (Table 1 allocation) and a behavior."""

    map_name: str
    teams: int
    behavior: str

    @property
    def name(self) -> str:
        """Directory name under ``runs/``, e.g. ``large-2-hierarchy``."""
        return f"{self.map_name}-{self.teams}-{self.behavior}"

    @property
    def key(self) -> tuple[str, int, str]:
        """``(map, teams, behavior)``, the key used by the statistics."""
        return self.map_name, self.teams, self.behavior


@dataclass(frozen=True, slots=True)
class Task:
    """One run of one configuration."""

    config: Config
    run: int
    seed: int
    steps: int
    sample_every: int
    library_dir: str | None = None
    #: digest of the library the protocol runs (:meth:`Library.digest`), checked on resume
    library: str | None = None

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the runner."""
        return {
            "map_name": self.config.map_name,
            "teams": self.config.teams,
            "behavior": self.config.behavior,
            "steps": self.steps,
            "seed": self.seed,
            "sample_every": self.sample_every,
            "library_dir": self.library_dir,
        }

    def path(self, out_dir: str | Path) -> Path:
        """Where the finished run is stored."""
        return Path(out_dir) / "runs" / self.config.name / f"{self.run:03d}.json"


def run_seed(base: int, run: int) -> int:
    """World seed of run ``run``: a function of ``(base, run)`` only, shared by every
    configuration (paired design)."""
    return int(np.random.SeedSequence([base, run]).generate_state(1, np.uint32)[0])


@dataclass(frozen=True, slots=True)
class Protocol:
    """Configurations x runs, with the sizes and the seed rule."""

    configs: tuple[Config, ...]
    runs: int
    steps: int
    sample_every: int
    seed: int
    profile: str
    library_dir: str | None = None
    #: digest of the library at ``library_dir`` (set by :func:`with_library_digest`)
    library: str | None = None

    def tasks(self) -> list[Task]:
        """Every run, run index major so partial results cover all configurations early."""
        return [
            Task(
                c,
                i,
                run_seed(self.seed, i),
                self.steps,
                self.sample_every,
                self.library_dir,
                self.library,
            )
            for i in range(self.runs)
            for c in self.configs
        ]

    def to_dict(self) -> dict[str, Any]:
        """Plain description (goes into results.json)."""
        return {
            "profile": self.profile,
            "configs": [c.name for c in self.configs],
            "runs": self.runs,
            "steps": self.steps,
            "sample_every": self.sample_every,
            "seed": self.seed,
            "seed_rule": "run i uses numpy SeedSequence([seed, i]).generate_state(1, uint32)[0]"
            " for every configuration (paired design)",
            "library_dir": self.library_dir,
            "library": self.library,
        }


def with_library_digest(protocol: Protocol) -> Protocol:
    """``protocol`` knowing the digest of its library, so a resumed protocol refuses runs made
    with another one; unchanged when it runs no learned behavior.

    Raises:
        ExperimentError: the library cannot be loaded.
    """
    if all(c.behavior in SCRIPTED for c in protocol.configs):
        return protocol
    from swarm_cli.mining_batch import load_library

    try:
        lib = load_library(protocol.library_dir)
    except (OSError, ValueError) as e:
        raise ExperimentError(f"cannot load the library: {e}") from e
    return replace(protocol, library=lib.digest())


def build_protocol(
    profile: str = "quick",
    *,
    runs: int | None = None,
    steps: int | None = None,
    sample_every: int | None = None,
    maps: Sequence[str] = MAP_NAMES,
    teams: Sequence[int] = TEAM_COUNTS,
    behaviors: Sequence[str] = ("hierarchy", "baseline"),
    seed: int = 0,
    library_dir: str | None = None,
) -> Protocol:
    """A protocol from a profile with overrides.

    Raises:
        ExperimentError: unknown profile, map, team count or behavior; non-positive sizes; a
            step count that is not a multiple of the sampling interval; a negative seed.
    """
    if profile not in PROFILES:
        raise ExperimentError(f"unknown profile {profile!r} (known: {', '.join(PROFILES)})")
    base = PROFILES[profile]
    r = base.runs if runs is None else runs
    s = base.steps if steps is None else steps
    k = base.sample_every if sample_every is None else sample_every
    if r < 1 or s < 1 or k < 1:
        raise ExperimentError(f"runs, steps and sample_every must be >= 1 (got {r}, {s}, {k})")
    if s % k:
        raise ExperimentError(f"steps ({s}) must be a multiple of sample_every ({k})")
    if seed < 0:
        raise ExperimentError(f"seed must be >= 0, got {seed}")
    for kind, given, known in (
        ("map", maps, MAP_NAMES),
        ("team count", teams, TEAM_COUNTS),
        ("behavior", behaviors, BEHAVIORS),
    ):
        bad = [x for x in given if x not in known]
        if bad or not given:
            raise ExperimentError(
                f"unknown {kind} {bad[0]!r} (known: {', '.join(map(str, known))})"
                if bad
                else f"no {kind} given"
            )
    configs = tuple(
        Config(m, t, b)
        for m in dict.fromkeys(maps)
        for t in dict.fromkeys(teams)
        for b in dict.fromkeys(behaviors)
    )
    return Protocol(configs, r, s, k, seed, profile, library_dir)


# ---- storage -------------------------------------------------------------------------------
def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON-serializable: {type(o).__name__}")


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write, fsync, rename: a reader sees the old file or the whole new one, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(obj, f, default=_jsonable)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_run(task: Task, out_dir: str | Path) -> dict[str, Any] | None:
    """The stored run of ``task``, or None if there is none (or it is unreadable).

    Raises:
        ExperimentError: the stored run was made with another seed, step count or sampling.
    """
    p = task.path(out_dir)
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None  # rerun it; the new result replaces the file atomically
    if not isinstance(rec, dict) or rec.get("format") != RUN_FORMAT:
        return None
    want: dict[str, object] = {
        "seed": task.seed,
        "steps": task.steps,
        "sample_every": task.sample_every,
    }
    if task.library is not None and rec.get("library") is not None:
        want["library"] = task.library  # runs from before libraries were recorded pass
    got = {k: rec.get(k) for k in want}
    if got != want:
        raise ExperimentError(
            f"{p} was made with {got}, this protocol wants {want}: use another --out "
            "or the options that made it"
        )
    return rec


def _check_result(res: Any, task: Task) -> dict[str, Any]:
    if not isinstance(res, dict):
        raise TypeError(f"runner returned {type(res).__name__}, want dict")
    ser = res.get("series")
    if not isinstance(ser, dict) or "tick" not in ser or "ore" not in ser:
        raise ValueError("runner result has no series {'tick': [...], 'ore': [...]}")
    # Every run of a configuration must sample the same ticks, or they cannot be averaged.
    want = list(range(0, task.steps + 1, task.sample_every))
    if list(ser["tick"]) != want:
        raise ValueError(
            f"runner series ticks are {_short(ser['tick'])}, want 0, {task.sample_every}, ..., "
            f"{task.steps} ({len(want)} ticks)"
        )
    if len(ser["ore"]) != len(want):
        raise ValueError(f"runner series has {len(ser['ore'])} ore samples for {len(want)} ticks")
    if not isinstance(res.get("ore"), int | float) or not math.isfinite(float(res["ore"])):
        raise ValueError(f"runner result 'ore' is not a finite number: {res.get('ore')!r}")
    return res


def _short(xs: Sequence[Any]) -> str:
    xs = list(xs)
    return repr(xs) if len(xs) <= 6 else f"[{xs[0]}, {xs[1]}, ..., {xs[-1]}] ({len(xs)})"


def _resolve_runner(runner: str | Runner) -> Runner:
    if callable(runner):
        return runner
    mod, _, attr = runner.partition(":")
    if not mod or not attr:
        raise ExperimentError(f"runner must be 'module:function', got {runner!r}")
    fn = getattr(importlib.import_module(mod), attr, None)
    if not callable(fn):
        raise ExperimentError(f"{runner!r} is not a callable")
    return fn


@dataclass(frozen=True, slots=True)
class Failure:
    """A run that raised: its configuration, run index, seed and the error."""

    config: str
    run: int
    seed: int
    error: str


def run_task(task: Task, runner: str | Runner) -> dict[str, Any] | Failure:
    """Run one task (where it is called: a pool or Dask worker); any exception becomes a
    Failure. Returns the record to store; nothing is written."""
    try:
        fn = _resolve_runner(runner)  # lazy import, inside the worker
        t0 = time.perf_counter()
        res = _check_result(fn(**task.kwargs()), task)
        seconds = time.perf_counter() - t0
        return {
            **res,
            "format": RUN_FORMAT,
            "config": task.config.name,
            "map": task.config.map_name,
            "teams": task.config.teams,
            "behavior": task.config.behavior,
            "run": task.run,
            "seed": task.seed,
            "steps": task.steps,
            "sample_every": task.sample_every,
            "ore": float(res["ore"]),
            "seconds": float(res.get("seconds", seconds)),
        }
    except Exception as e:
        return _failure(task, e)


def _failure(task: Task, e: BaseException) -> Failure:
    tb = traceback.format_exception_only(type(e), e)[-1].strip()
    return Failure(task.config.name, task.run, task.seed, tb)


def store_run(task: Task, res: dict[str, Any] | Failure, out_dir: str | Path) -> Failure | None:
    """Write a finished run atomically (a Failure passes through); a write error is a Failure."""
    if isinstance(res, Failure):
        return res
    try:
        write_json_atomic(task.path(out_dir), res)
    except (OSError, TypeError, ValueError) as e:
        return _failure(task, e)
    return None


def _execute_task(task: Task, runner: str | Runner, out_dir: str) -> Failure | None:
    """Pool worker: run one task and store it."""
    return store_run(task, run_task(task, runner), out_dir)


# ---- execution -----------------------------------------------------------------------------
class Progress:
    """One plain-text line on a stream: done/total, failures, elapsed, ETA."""

    def __init__(self, total: int, stream: TextIO | None) -> None:
        self.total, self.stream = total, stream
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def advance(self, failed: bool = False) -> None:
        """One more run finished (or failed)."""
        self.done += 1
        self.failed += failed
        self._show()

    def _show(self) -> None:
        if self.stream is None:
            return
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else math.nan
        width = 24
        fill = width * self.done // max(self.total, 1)
        bar = "#" * fill + "." * (width - fill)
        fail = f" ({self.failed} failed)" if self.failed else ""
        line = (
            f"[{bar}] {self.done}/{self.total} runs{fail}  "
            f"elapsed {_hms(el)}  ETA {_hms(eta) if self.done else '?'}"
        )
        end = "" if self.tty and self.done < self.total else "\n"
        # On a terminal the line is redrawn in place; pad so a shorter line hides a longer one.
        self.stream.write(("\r" + line.ljust(72)) if self.tty else line)
        self.stream.write(end)
        self.stream.flush()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = round(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@dataclass(slots=True)
class Report:
    """What :func:`execute` did."""

    total: int
    skipped: int
    done: int = 0
    failures: list[Failure] = field(default_factory=list)


def pending(protocol: Protocol, out_dir: str | Path) -> tuple[list[Task], int]:
    """Tasks without a stored run, and how many are stored already."""
    todo = [t for t in protocol.tasks() if load_run(t, out_dir) is None]
    return todo, len(protocol.tasks()) - len(todo)


def execute(
    protocol: Protocol,
    out_dir: str | Path,
    *,
    jobs: int = 1,
    runner: str | Runner = DEFAULT_RUNNER,
    progress: TextIO | None = sys.stderr,
    cluster: ClusterSession | None = None,
) -> Report:
    """Run every task without a stored run; ``jobs`` > 1 uses spawned worker processes.

    With ``jobs`` = 1 the runs happen in this process (a callable runner need not pickle). With
    ``cluster`` (``swarm_cli.cluster.connect``) they run on its Dask workers and this process
    stores them; ``jobs`` is ignored. A run that raises is reported as a :class:`Failure` and
    the others go on.
    """
    todo, skipped = pending(protocol, out_dir)
    report = Report(total=len(todo) + skipped, skipped=skipped)
    bar = Progress(len(todo), progress)
    out = str(out_dir)

    def settle(fail: Failure | None) -> None:
        if fail is None:
            report.done += 1
        else:
            report.failures.append(fail)
        bar.advance(failed=fail is not None)

    if not todo:
        return report
    if cluster is not None:
        cluster.run(todo, runner, lambda task, res: settle(store_run(task, res, out)))
        return report
    if jobs <= 1 or len(todo) == 1:
        for task in todo:
            settle(_execute_task(task, runner, out))
        return report
    pool = ProcessPoolExecutor(
        max_workers=min(jobs, len(todo)),
        mp_context=get_context("spawn"),
        initializer=_ignore_sigint,
    )
    try:
        futures = {pool.submit(_execute_task, t, runner, out): t for t in todo}
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                settle(fut.result())
            except BrokenProcessPool:
                settle(Failure(task.config.name, task.run, task.seed, "worker process died"))
    except BaseException:
        # Stop now rather than after the running runs (minutes each in the paper profile):
        # they are rerun on resume. ProcessPoolExecutor.terminate_workers() is 3.14+ only.
        procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown drops it
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    pool.shutdown()
    return report


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole foreground process group; only the parent should handle it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _sigterm_as_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def project_wall_time(
    protocol: Protocol,
    todo: Sequence[Task],
    out_dir: str | Path,
    *,
    jobs: int,
    runner: str | Runner = DEFAULT_RUNNER,
    local: bool = True,
) -> tuple[float, str] | None:
    """Projected seconds for ``todo`` and how it was estimated, or None if not worth it.

    ``jobs`` runs at a time: processes on this machine (at most its CPUs) or, with ``local``
    False, the worker threads of a cluster.

    Uses seconds per step of the stored runs per configuration (the slowest known rate for
    configurations without one); with no stored runs and a large protocol it times a short
    run of the heaviest configuration (an upper bound for the lighter ones).
    """
    if not todo:
        return None
    rates: dict[str, list[float]] = {}
    for task in protocol.tasks():
        rec = load_run(task, out_dir)
        if rec is not None and rec.get("steps"):
            rates.setdefault(task.config.name, []).append(float(rec["seconds"]) / rec["steps"])
    how = f"from {sum(map(len, rates.values()))} finished runs"
    per_step = {k: float(np.mean(v)) for k, v in rates.items()}
    if not per_step:
        if sum(t.steps for t in todo) < _PROBE_ABOVE_STEPS:
            return None
        heavy = max(protocol.configs, key=lambda c: (c.map_name == "large", c.teams))
        probe = Task(
            heavy, 0, run_seed(protocol.seed, 0), _PROBE_STEPS, _PROBE_STEPS, protocol.library_dir
        )
        t0 = time.perf_counter()
        try:
            _resolve_runner(runner)(**probe.kwargs())
        except Exception as e:
            print(f"warning: timing probe failed ({e}); no projection", file=sys.stderr)
            return None
        per_step = {heavy.name: (time.perf_counter() - t0) / _PROBE_STEPS}
        how = f"from a {_PROBE_STEPS}-step probe of {heavy.name} (upper bound)"
    slowest = max(per_step.values())
    work = sum(t.steps * per_step.get(t.config.name, slowest) for t in todo)
    cpus = (os.cpu_count() or 1) if local else jobs
    return work / max(1, min(jobs, len(todo), cpus)), how


# ---- outputs -------------------------------------------------------------------------------
def collect(protocol: Protocol, out_dir: str | Path) -> list[dict[str, Any]]:
    """Every stored run of the protocol, in task order."""
    runs = (load_run(t, out_dir) for t in protocol.tasks())
    return [r for r in runs if r is not None]


def figure_title(protocol: Protocol, finished: int) -> str:
    """fig5.png's title: the protocol, and how many of its runs the lines hold when a
    resumable profile is part-way (its legend gives n per line)."""
    label = f"{protocol.profile}: {protocol.runs} runs x {protocol.steps} steps"
    total = len(protocol.tasks())
    if finished < total:
        label += f" ({finished} of {total} runs finished)"
    return label


def write_outputs(
    protocol: Protocol, runs: Sequence[dict[str, Any]], out_dir: str | Path
) -> list[Path]:
    """results.json, results.csv, series.csv, table.md, occupancy.json / .md and fig5.png."""
    from swarm_cli import experiment_stats as st

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ordered = sorted(runs, key=lambda r: (st.config_order(_key(r)), r["run"]))
    written = [out / "results.json", out / "results.csv", out / "series.csv", out / "table.md"]
    results = {"format": RESULTS_FORMAT, "protocol": protocol.to_dict(), "runs": ordered}
    write_json_atomic(written[0], results)

    st.write_results_csv(written[1], ordered)
    final, summaries = st.group_runs(ordered)
    st.write_series_csv(written[2], summaries)
    p = protocol
    intro = (
        f"{len(p.configs)} configurations x {p.runs} runs x {p.steps} steps, base seed {p.seed} "
        f"({len(ordered)} of {len(p.tasks())} runs finished). Paired design: run i of every "
        "configuration uses the world seed derived from (base seed, i)."
    )
    title = f"Figure 5 protocol: {p.profile} profile"
    written[3].write_text(st.report_markdown(title, intro, final), encoding="utf-8")
    written += write_occupancy(ordered, out)

    try:
        from swarm_cli.experiment_plot import plot_fig5
    except ImportError as e:  # matplotlib is the optional 'experiments' extra
        print(f"warning: no fig5.png ({e}); pip install 'hitab-swarm[experiments]'")
        return written
    maps = list(dict.fromkeys(c.map_name for c in p.configs))
    written.append(plot_fig5(summaries, out / "fig5.png", maps=maps,
                             title=figure_title(p, len(ordered))))  # fmt: skip
    return written


def _key(r: dict[str, Any]) -> tuple[str, int, str]:
    return str(r["map"]), int(r["teams"]), str(r["behavior"])


#: (role, behavior) pairs whose share `occupancy.md` puts in its first table: did the
#: formation form (leaders in DefendPost, Mining in AlignDefensive), did the gate open (Mining
#: in M_Mine: the excavator told to mine), did the baseline infantry leave their wandering.
_OCCUPANCY_HEADLINE = (
    ("infantry (formation leader)", "DefendPost"),
    ("Mining", "AlignDefensive"),
    ("Mining", "M_Mine"),
    ("excavator", "Mine"),
    ("infantry", "Wander"),
    ("infantry", "Attack"),
)


def write_occupancy(runs: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """occupancy.json (mean share of ticks per role and behavior path, per configuration) and
    occupancy.md (the headline shares, then every path above 1%); nothing without occupancy."""
    from swarm_cli import experiment_stats as st
    from swarm_cli.occupancy import aggregate, share_of

    by_cfg: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in runs:
        if isinstance(r.get("occupancy"), dict):
            by_cfg.setdefault(_key(r), []).append(r["occupancy"])
    if not by_cfg:
        return []
    keys = sorted(by_cfg, key=st.config_order)
    agg = {"-".join(map(str, k)): aggregate(by_cfg[k]) for k in keys}
    paths = [out / "occupancy.json", out / "occupancy.md"]
    write_json_atomic(paths[0], {"runs": {c: len(by_cfg[k]) for c, k in zip(agg, keys)}, **agg})
    head = " | ".join(f"{role}: {b}" for role, b in _OCCUPANCY_HEADLINE)
    lines = [
        "# Occupancy: share of ticks per role in each behavior path (mean over runs)",
        "",
        "A path runs from the agent's top behavior down to the atomic one, state/behavior",
        "alternating (swarm_cli/occupancy.py). Formation leaders are Defense group 1's infantry.",
        "",
        f"| configuration | runs | {head} |",
        "|---|---:|" + "---:|" * len(_OCCUPANCY_HEADLINE),
    ]
    for c, k in zip(agg, keys):
        cells = []
        for role, b in _OCCUPANCY_HEADLINE:
            cells.append(f"{100 * share_of(agg[c], role, b):.1f}%" if role in agg[c] else "")
        lines.append(f"| {c} | {len(by_cfg[k])} | " + " | ".join(cells) + " |")
    for c in agg:
        lines += ["", f"## {c}", "", "| role | path | share |", "|---|---|---:|"]
        for role, ps in agg[c].items():
            for path, v in ps.items():
                if v >= 0.01:
                    lines.append(f"| {role} | `{path}` | {100 * v:.1f}% |")
    paths[1].write_text("\n".join(lines) + "\n", encoding="utf-8")
    return paths


# ---- CLI -----------------------------------------------------------------------------------
_EPILOG = """example:
  swarm experiment fig5 --profile quick --jobs 2
  swarm experiment fig5 --profile smoke --maps small --teams 1 --out /tmp/fig5-smoke
  swarm experiment fig5 --profile paper          # days; stop with Ctrl-C, rerun to resume
  swarm experiment fig5 --profile paper --cluster tcp://10.0.0.5:8786   # docs/cluster.md
  swarm experiment fig5 --profile quick --cluster local:2
"""


def _csv_list(kind: Callable[[str], Any]) -> Callable[[str], list[Any]]:
    def parse(text: str) -> list[Any]:
        try:
            return [kind(x.strip()) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a comma-separated list: {text!r}") from None

    return parse


def register(subparsers: Any) -> None:
    """Add ``experiment`` with the subcommand ``fig5``."""
    exp = subparsers.add_parser(
        "experiment",
        help="run the paper's experiment protocols",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    sub = exp.add_subparsers(dest="experiment_command", metavar="EXPERIMENT")
    exp.set_defaults(func=lambda args: (exp.print_help(), 2)[1])
    p = sub.add_parser(
        "fig5",
        help="Figure 5 / Table 1: hierarchy vs baseline, 2 maps x 1/2/4 teams",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    sizes = ", ".join(f"{k}={v.runs}x{v.steps}" for k, v in PROFILES.items())
    p.add_argument(
        "--profile", choices=list(PROFILES), default="quick", help=f"runs x steps: {sizes}"
    )
    p.add_argument("--runs", type=int, help="runs per configuration (overrides the profile)")
    p.add_argument("--steps", type=int, help="steps per run (overrides the profile)")
    p.add_argument("--sample-every", type=int, metavar="K", help="ore series interval")
    p.add_argument(
        "--out", metavar="DIR", help="output directory (default docs/results/fig5-PROFILE)"
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run on Dask instead of --jobs: tcp://HOST:8786 (a dask scheduler) or local:N "
        "(N worker processes here); pip install 'hitab-swarm[cluster]', see docs/cluster.md",
    )
    p.add_argument("--maps", type=_csv_list(str), default=list(MAP_NAMES), help="small,large")
    p.add_argument("--teams", type=_csv_list(int), default=list(TEAM_COUNTS), help="1,2,4")
    p.add_argument(
        "--behaviors",
        type=_csv_list(str),
        default=["hierarchy", "baseline"],
        help=f"comma list of {', '.join(BEHAVIORS)}",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed; run i uses seed f(BASE, i)")
    p.add_argument("--library", metavar="DIR", help="trained behavior library for the runner")
    p.add_argument(
        "--runner",
        default=DEFAULT_RUNNER,
        metavar="MODULE:FUNC",
        help="one-run function (default %(default)s)",
    )
    p.set_defaults(func=run)


def _check_runner_exists(runner: str) -> None:
    # Finds the module without importing it (workers import it): fail once, not once per run.
    mod = runner.partition(":")[0]
    try:
        found = importlib.util.find_spec(mod) is not None
    except (ImportError, ValueError):
        found = False
    if not found or ":" not in runner:
        raise ExperimentError(f"runner {runner!r}: no module {mod!r} (want 'module:function')")


def run(args: argparse.Namespace) -> int:
    """``swarm experiment fig5``."""
    with contextlib.ExitStack() as stack:  # holds the Dask client with --cluster
        return _run(args, stack)


def _open_cluster(
    spec: str, library_dir: str | None, stack: contextlib.ExitStack
) -> ClusterSession:
    try:
        from swarm_cli import cluster
    except ImportError as e:  # dask is the optional 'cluster' extra
        msg = f"--cluster needs Dask ({e}): pip install 'hitab-swarm[cluster]'"
        raise ExperimentError(msg) from None
    print(f"connecting to the Dask cluster {spec} ...", flush=True)
    session = stack.enter_context(
        cluster.connect(spec, library_dir=cluster.library_for(library_dir))
    )
    if session.dashboard:
        print(f"Dask dashboard: {session.dashboard}")
    return session


def _run(args: argparse.Namespace, stack: contextlib.ExitStack) -> int:
    try:
        protocol = build_protocol(
            args.profile,
            runs=args.runs,
            steps=args.steps,
            sample_every=args.sample_every,
            maps=args.maps,
            teams=args.teams,
            behaviors=args.behaviors,
            seed=args.seed,
            library_dir=args.library,
        )
        protocol = with_library_digest(protocol)
        out = Path(args.out or f"docs/results/fig5-{args.profile}")
        _check_runner_exists(args.runner)
        todo, done = pending(protocol, out)
        # Nothing to run needs no cluster (a finished protocol rebuilds its outputs here).
        session = (
            _open_cluster(args.cluster, args.library, stack) if args.cluster and todo else None
        )
    except ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    jobs = max(1, args.jobs) if session is None else session.slots
    where = "process(es)" if session is None else f"Dask worker thread(s) at {session.address}"
    print(
        f"fig5 {protocol.profile}: {len(protocol.configs)} configurations x {protocol.runs} runs "
        f"x {protocol.steps} steps; {done} finished in {out}, {len(todo)} to run on "
        f"{min(jobs, max(len(todo), 1))} {where}"
    )
    proj = project_wall_time(
        protocol, todo, out, jobs=jobs, runner=args.runner, local=session is None
    )
    if proj is not None:
        days = f" = {proj[0] / 86400:.1f} days" if proj[0] > 86400 else ""
        print(f"projected wall time: {_hms(proj[0])}{days} ({proj[1]}); resumable: Ctrl-C, rerun")
    sys.stdout.flush()
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # `kill` = Ctrl-C
    try:
        report = execute(protocol, out, jobs=jobs, runner=args.runner, cluster=session)
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished runs are in {out}/runs, rerun to resume", file=sys.stderr)
        return 130
    except ExperimentError as e:  # the cluster went away mid-protocol
        print(f"\nerror: {e}; finished runs are in {out}/runs, rerun to resume", file=sys.stderr)
        return 3
    finally:
        signal.signal(signal.SIGTERM, previous)
    runs = collect(protocol, out)
    if runs:
        for path in write_outputs(protocol, runs, out):
            print(f"wrote {path}")
    order = {c.name: i for i, c in enumerate(protocol.configs)}
    for f in sorted(report.failures, key=lambda f: (f.run, order.get(f.config, 0))):
        print(f"FAILED {f.config} run {f.run} seed {f.seed}: {f.error}", file=sys.stderr)
    print(f"{report.done} run(s) done, {report.skipped} skipped, {len(report.failures)} failed")
    return 1 if report.failures else 0
