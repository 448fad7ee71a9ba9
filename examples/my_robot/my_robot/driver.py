"""``point_robot``: a driver for toy robots, simulated inside the agent process.

Each robot is a point on a plane with a speed limit. It sees one beacon (anywhere within
``vision``) and nothing else. A real driver would talk to motors and sensors here; everything
hitab-swarm needs from it is the :class:`~swarm_agent.hardware.Hardware` interface: robots,
``read`` a :class:`~swarm_agent.hardware.SensorFrame`, ``write`` an
:class:`~swarm_agent.hardware.ActuatorFrame`, ``close``.

Driver options (``--driver-arg KEY=VALUE``, or ``driver_args`` in a fleet spec): ``beacon_x``,
``beacon_y`` (default 40, 30), ``x0``, ``y0``, ``spacing`` (robot k starts at
``(x0 + spacing * k, y0)``, default 0, 0, 10), ``speed`` (units per tick, default 2),
``vision`` (default 1000).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import numpy as np

from my_robot.domain import BEACON, DOMAIN, ROVER
from swarm_agent.drivers import DriverOptions
from swarm_agent.hardware import ActuatorFrame, HardwareBase, Robot, SensorFrame

__all__ = ["BEACON_WID", "PointRobotDriver"]

BEACON_WID = 100_000
"""The beacon's world id (robots' world ids are their index k)."""
_INDEXED = re.compile(r"^.*-(\d{1,9})$")


def _number(args: Mapping[str, str], key: str, default: float) -> float:
    try:
        v = float(args.get(key, default))
    except ValueError:
        raise ValueError(f"--driver-arg {key}={args.get(key)!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"--driver-arg {key} must be finite")
    return v


class PointRobotDriver(HardwareBase):
    """Point robots: position += velocity (clamped to ``speed``) per tick; one beacon seen.

    Robots are ``--id``s (world id k from an id ending in ``-k``) or ``--count`` of them named
    ``rover-<k>`` from ``--skip``. The agent paces the ticks (``clocked = False``).
    """

    clocked = False

    def __init__(self, options: DriverOptions) -> None:
        kind = options.agent_type or "rover"
        if kind != "rover":
            raise ValueError(f"point_robot drives rovers, not {kind!r}")
        if options.robot_ids:
            ids = list(options.robot_ids)
            wids = []
            for k, rid in enumerate(ids):
                m = _INDEXED.match(rid)
                wids.append(int(m.group(1)) if m else options.skip + k)
        else:
            n = max(1, options.count)
            wids = [options.skip + k for k in range(n)]
            ids = [f"{options.id_prefix or 'rover-'}{w}" for w in wids]
        if len(set(wids)) != len(wids):
            raise ValueError(f"robot ids {ids} give the same world id twice")
        a = options.args
        self.beacon = np.array([_number(a, "beacon_x", 40.0), _number(a, "beacon_y", 30.0)])
        self.speed = _number(a, "speed", 2.0)
        self.vision = _number(a, "vision", 1000.0)
        x0, y0, spacing = _number(a, "x0", 0.0), _number(a, "y0", 0.0), _number(a, "spacing", 10)
        if self.speed <= 0 or self.vision <= 0:
            raise ValueError("--driver-arg speed and vision must be > 0")
        self._robots = [Robot(i, "rover", w) for i, w in zip(ids, wids)]
        n = len(ids)
        self.frame = SensorFrame.empty(n, DOMAIN.columns)  # none: the generic readings only
        self.frame.ids = np.array(wids, dtype=np.int64)
        self.frame.type[:] = ROVER
        self.frame.pos = np.column_stack((x0 + spacing * self.frame.ids, np.full(n, y0)))
        self._perceive()
        self.closed = False

    # -- what the agent calls ---------------------------------------------------------------
    def robots(self) -> list[Robot]:
        """The robots this driver moves, in row order."""
        return list(self._robots)

    def robot_ids(self) -> list[int]:
        """World ids, in row order."""
        return [r.wid for r in self._robots]

    def attributes(self) -> dict[str, np.ndarray]:
        """Each robot's cruise speed, so behaviors never ask for more."""
        return {"speed": np.full(len(self._robots), self.speed)}

    def read(self, timeout: float) -> SensorFrame | None:
        """The current state (never blocks)."""
        return self.frame

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Move every robot by its commanded velocity (at most ``speed``), one tick on."""
        if tick != self.frame.tick:
            return  # a command for another tick: the newest wins, this one is late
        vel = np.nan_to_num(np.asarray(act.vel, dtype=np.float64), nan=0.0, posinf=0.0,
                            neginf=0.0)  # fmt: skip
        sp = np.hypot(vel[:, 0], vel[:, 1])
        vel = vel * np.where(sp > self.speed, self.speed / np.maximum(sp, 1e-300), 1.0)[:, None]
        f = self.frame
        moving = np.hypot(vel[:, 0], vel[:, 1]) > 1e-9
        face = np.asarray(act.face, dtype=np.float64)
        heading = np.where(np.isfinite(face), face, np.arctan2(vel[:, 1], vel[:, 0]))
        f.heading = np.where(moving | np.isfinite(face), heading, f.heading)
        f.heading = np.mod(f.heading + math.pi, 2 * math.pi) - math.pi
        f.pos = f.pos + vel
        f.vel = vel
        f.tick += 1
        self._perceive()

    def close(self) -> None:
        """Nothing to stop: the robots are simulated."""
        self.closed = True

    # -- the toy world ----------------------------------------------------------------------
    def _perceive(self) -> None:
        f = self.frame
        rel = self.beacon[None, :] - f.pos
        dist = np.hypot(rel[:, 0], rel[:, 1])
        rows = np.flatnonzero(dist <= self.vision)
        f.p_owner = rows.astype(np.int64)
        f.p_type = np.full(len(rows), BEACON, dtype=np.int64)
        f.p_id = np.full(len(rows), BEACON_WID, dtype=np.int64)
        f.p_rel = rel[rows].copy()
        f.p_dist = dist[rows].copy()
        f.p_flags = np.zeros(len(rows), dtype=np.int64)


assert DOMAIN.percepts[ROVER] == "rover" and DOMAIN.percepts[BEACON] == "beacon"
