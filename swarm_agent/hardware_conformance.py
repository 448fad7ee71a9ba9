"""A conformance suite any robot driver runs against itself (like the domain suite,
:mod:`swarm_agent.domains.conformance`).

``check_driver(make_driver)`` builds the driver, reads and writes a few ticks, and raises
:class:`DriverConformanceError` naming the member and the rule it broke:

* interface: every member of :class:`~swarm_agent.hardware.Hardware` is there (``clocked`` a
  bool, the methods callable);
* robots: at least one; ids and types valid wire names, ids unique; ``robot_ids()`` equals the
  robots' world ids in row order; world ids unique;
* frames: ``read`` gives a :class:`~swarm_agent.hardware.SensorFrame` (or None, within at most
  ``reads`` tries) with one row per robot, ``ids`` equal to ``robot_ids()``, every per-robot
  column of shape (n,) or (n, 2) and of its dtype, finite poses and velocities, headings in
  [-pi, pi]; perception CSR-consistent (all ``p_*`` of one length, ``p_owner`` sorted within
  [0, n), finite relative positions, ``p_dist`` equal to their length); every ``extra`` column
  (n,) of an int, bool or float dtype;
* domain (when given): the frames' type codes are the robots' types in ``domain.percepts``;
  percept types are codes of the domain; ``extra`` holds exactly the domain's columns, each of
  its kind;
* ticks: after a ``write`` the next frame's tick is larger (for drivers that advance on a write,
  ``advances=True``) and never smaller;
* robustness: a write for a stale tick, NaN headings (face along the velocity) and an
  all-zero frame are accepted without raising;
* motion (``kinematic=True``): commanding a velocity moves every robot along it;
* optional parts: ``attributes()`` is None or (n,) finite non-negative arrays of ``speed`` and
  (with a domain) the domain's ``attributes``; ``world_size()`` None or two finite positive numbers;
  ``known_ids()`` a map of valid ids to ints that agrees with ``robots()`` on the driver's own;
* close: ``close()`` returns.

``make_driver()`` must build a fresh driver each call (the suite builds one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np

from swarm_agent.drivers import HARDWARE_MEMBERS
from swarm_agent.hardware import COLUMN_DTYPES, ActuatorFrame, FrameError, Hardware, SensorFrame
from swarm_agent.plugins import Domain
from swarm_agent.robot_runtime import attribute_names
from swarm_agent.wire.keys import KeyFormatError, validate_id, validate_type

__all__ = ["DriverConformanceError", "DriverReport", "check_driver"]

_ROW1 = {
    "type": "i", "team": "i", "heading": "f", "health": "f", "max_health": "f",
    "disabled": "b", "ids": "i",
}  # fmt: skip
_ROW2 = ("pos", "vel")
_PERCEPT = {"p_owner": "i", "p_type": "i", "p_id": "i", "p_dist": "f", "p_flags": "i"}


class DriverConformanceError(AssertionError):
    """A driver broke a conformance rule; the message names the member and the rule."""


@dataclass(frozen=True, slots=True)
class DriverReport:
    """What was checked (so a test can assert the suite saw frames)."""

    robots: int
    frames: int
    percepts: int
    writes: int


def _fail(part: str, rule: str) -> NoReturn:
    raise DriverConformanceError(f"{part}: {rule}")


def _read(hw: Any, tries: int, timeout: float) -> SensorFrame:
    for _ in range(tries):
        f = hw.read(timeout)
        if f is not None:
            if not isinstance(f, SensorFrame):
                _fail("read", f"returned {type(f).__name__}, not SensorFrame or None")
            return f
    _fail("read", f"no frame in {tries} reads of {timeout} s")


def _check_frame(f: SensorFrame, n: int, wids: list[int], domain: Domain | None,
                 types: list[str]) -> int:  # fmt: skip
    part = f"read (tick {f.tick})"
    if not isinstance(f.tick, int | np.integer) or int(f.tick) < 0:
        _fail(part, f"tick must be a non-negative int, got {f.tick!r}")
    for name, kind in _ROW1.items():
        a = getattr(f, name)
        if not isinstance(a, np.ndarray) or a.shape != (n,) or a.dtype.kind != kind:
            desc = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
            _fail(part, f"{name} must be ({n},) of kind {kind!r}, got {desc}")
    for name in _ROW2:
        a = getattr(f, name)
        if not isinstance(a, np.ndarray) or a.shape != (n, 2) or a.dtype.kind != "f":
            _fail(part, f"{name} must be ({n}, 2) float")
        if not np.isfinite(a).all():
            _fail(part, f"{name} has non-finite values")
    if not isinstance(f.extra, dict):
        _fail(part, f"extra must be a dict of columns, got {type(f.extra).__name__}")
    for name, a in f.extra.items():
        if (
            not isinstance(a, np.ndarray)
            or a.shape != (n,)
            or a.dtype not in COLUMN_DTYPES.values()
        ):
            desc = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
            _fail(part, f"extra column {name!r} must be ({n},) int64, bool or float64, got {desc}")
    if f.ids.tolist() != wids:
        _fail(part, f"frame ids {f.ids.tolist()} differ from robot_ids() {wids}")
    if not np.isfinite(f.heading).all() or np.any(np.abs(f.heading) > math.pi + 1e-9):
        _fail(part, "heading must be finite radians in [-pi, pi]")
    m = len(f.p_owner)
    for name, kind in _PERCEPT.items():
        a = getattr(f, name)
        if not isinstance(a, np.ndarray) or a.shape != (m,) or a.dtype.kind != kind:
            _fail(part, f"{name} must be ({m},) of kind {kind!r} like p_owner")
    if f.p_rel.shape != (m, 2) or f.p_rel.dtype.kind != "f":
        _fail(part, f"p_rel must be ({m}, 2) float")
    if m:
        if np.any(np.diff(f.p_owner) < 0) or f.p_owner.min() < 0 or f.p_owner.max() >= n:
            _fail(part, "p_owner must be sorted robot rows in [0, n)")
        if not np.isfinite(f.p_rel).all():
            _fail(part, "p_rel has non-finite values")
        if not np.allclose(f.p_dist, np.hypot(f.p_rel[:, 0], f.p_rel[:, 1]), atol=1e-6):
            _fail(part, "p_dist must be the length of p_rel")
    if domain is not None:
        want = [domain.type_code(t) if t in domain.percepts else -1 for t in types]
        if f.type.tolist() != want:
            _fail(part, f"type codes {f.type.tolist()} are not the robots' types {types} in "
                  f"domain {domain.name!r} ({want})")  # fmt: skip
        if m and (f.p_type.min() < 0 or f.p_type.max() >= len(domain.percepts)):
            _fail(part, f"percept type codes outside domain {domain.name!r}'s percepts")
        try:
            f.check_columns(domain.columns)
        except FrameError as exc:
            _fail(part, f"domain {domain.name!r}: {exc}")
    return m


def _check_optional(hw: Any, n: int, robots: list[Any], domain: Domain | None) -> None:
    known = attribute_names(domain)
    attrs = hw.attributes()
    if attrs is not None:
        try:
            items = dict(attrs).items()
        except (TypeError, ValueError):
            _fail("attributes", "must return None or a mapping")
        for name, v in items:
            if domain is None and not (isinstance(name, str) and name.isidentifier()):
                _fail("attributes", f"attribute names must be identifiers, got {name!r}")
            if domain is not None and name not in known:
                _fail("attributes", f"unknown attribute {name!r} of domain {domain.name!r} "
                      f"(known: {known})")  # fmt: skip
            a = np.asarray(v, dtype=np.float64)
            if a.shape != (n,) or not np.isfinite(a).all() or np.any(a < 0):
                _fail("attributes", f"{name} must be ({n},) finite and >= 0")
    size = hw.world_size()
    if size is not None:
        if len(size) != 2 or not all(isinstance(x, int | float) and math.isfinite(x) and x > 0
                                     for x in size):  # fmt: skip
            _fail("world_size", f"must be None or two finite positive numbers, got {size!r}")
    known = hw.known_ids()
    try:
        pairs = dict(known).items()
    except (TypeError, ValueError):
        _fail("known_ids", "must return a mapping of agent id to world id")
    for aid, wid in pairs:
        try:
            validate_id(aid, "known id")
        except KeyFormatError as exc:
            _fail("known_ids", str(exc))
        if not isinstance(wid, int | np.integer):
            _fail("known_ids", f"world id of {aid!r} must be an int, got {wid!r}")
    for r in robots:
        if r.id in known and int(known[r.id]) != int(r.wid):
            _fail("known_ids", f"{r.id} maps to {known[r.id]}, robots() says {r.wid}")


def check_driver(
    make_driver: Callable[[], Any],
    *,
    domain: Domain | None = None,
    ticks: int = 4,
    reads: int = 50,
    read_timeout: float = 0.2,
    advances: bool = True,
    kinematic: bool = False,
    speed: float = 0.5,
    step: Callable[[], None] | None = None,
) -> DriverReport:
    """Run the conformance rules on a driver built by ``make_driver()``; raise on the first
    violation.

    Args:
        make_driver: builds the driver (e.g. ``lambda: MyDriver(DriverOptions(count=2))``).
        domain: the domain its frames are of (checks type codes).
        ticks: write/read rounds.
        reads: tries per frame; read_timeout: seconds per try.
        advances: the driver's tick increases after each write (simulated drivers; a real
            robot whose clock is its own may pass False: ticks must then not go back).
        kinematic: check that a commanded velocity moves each robot along it.
        speed: the velocity (units per tick) commanded for that check.
        step: called after each write (e.g. to step a batch world that owns the clock).
    """
    hw = make_driver()
    try:
        missing = [m for m in HARDWARE_MEMBERS if not hasattr(hw, m)]
        if missing:
            _fail("interface", f"lacks {missing} (subclass swarm_agent.hardware.HardwareBase)")
        if not isinstance(hw.clocked, bool):
            _fail("clocked", f"must be a bool, got {hw.clocked!r}")
        if not isinstance(hw, Hardware):
            _fail("interface", "is not a swarm_agent.hardware.Hardware")
        robots = list(hw.robots())
        if not robots:
            _fail("robots", "the driver controls no robot")
        for r in robots:
            try:
                validate_id(r.id, "robot id")
                validate_type(r.type, "robot type")
            except (AttributeError, KeyFormatError) as exc:
                _fail("robots", f"bad robot description ({exc})")
        if len({r.id for r in robots}) != len(robots):
            _fail("robots", "ids are not unique")
        n = len(robots)
        wids = [int(r.wid) for r in robots]
        if len(set(wids)) != n:
            _fail("robots", "world ids are not unique")
        if [int(w) for w in hw.robot_ids()] != wids:
            _fail("robot_ids", f"{hw.robot_ids()} differs from the robots' world ids {wids}")
        if domain is not None and domain.agent_types:
            stray = sorted({r.type for r in robots} - set(domain.agent_types))
            if stray:
                _fail("robots", f"types {stray} are not robot types of domain {domain.name!r}")
        types = [r.type for r in robots]
        _check_optional(hw, n, robots, domain)
        frames = percepts = writes = 0
        f = _read(hw, reads, read_timeout)
        percepts += _check_frame(f, n, wids, domain, types)
        frames += 1
        for t in range(ticks):
            act = ActuatorFrame.zeros(n)
            if kinematic:
                ang = np.linspace(-math.pi, math.pi, n, endpoint=False) + 0.25
                act.vel[:] = speed * np.column_stack((np.cos(ang), np.sin(ang)))
            if t == 1:
                act.face[:] = np.nan  # face along the velocity
            before = f.pos.copy()
            tick = int(f.tick)
            hw.write(tick, act)
            if t == 2:
                hw.write(tick - 1, ActuatorFrame.zeros(n))  # a stale tick: accepted, ignored
            writes += 1
            if step is not None:
                step()
            f2 = _read(hw, reads, read_timeout)
            percepts += _check_frame(f2, n, wids, domain, types)
            frames += 1
            if int(f2.tick) < tick or (advances and int(f2.tick) <= tick):
                rule = "must advance after a write" if advances else "must not go back"
                _fail("read", f"tick {f2.tick} after writing tick {tick}: the tick {rule}")
            if kinematic:
                moved = np.einsum("ij,ij->i", f2.pos - before, act.vel)
                if np.any(moved <= 0):
                    rows = np.flatnonzero(moved <= 0).tolist()
                    _fail("write", f"robots {rows} did not move along the commanded velocity")
            f = f2
    finally:
        close = getattr(hw, "close", None)
        if callable(close):
            close()
    return DriverReport(n, frames, percepts, writes)
