"""The live roster: which agents hold a liveliness token, with debounced changes.

The host's liveliness subscriber callback only queues ``(key, alive)`` pairs; the main loop
feeds them to :meth:`Roster.apply` and asks :meth:`Roster.poll` whether a settled change is
due. A change is settled once no token has appeared or vanished for ``debounce`` seconds (a
fleet starting up, or a flapping link, causes one rescale instead of dozens), but never later
than ``max_delay`` after the first unsettled change, so a steady trickle of joins cannot
postpone rescaling forever. A token that vanishes and comes back within the window is no
change at all.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from swarm_agent.wire import RejectCounter
from swarm_agent.wire.keys import KeyFormatError, parse_alive_key

__all__ = ["Roster", "RosterChange"]


@dataclass(frozen=True, slots=True)
class RosterChange:
    """A settled roster: every live agent's type, and what changed since the last one."""

    members: Mapping[str, str]  # agent id -> agent type
    joined: tuple[str, ...]
    left: tuple[str, ...]

    def ids_by_type(self) -> dict[str, list[str]]:
        """Agent ids per type, sorted (the order newcomers fill free slots in)."""
        out: dict[str, list[str]] = {}
        for aid in sorted(self.members, key=_natural):
            out.setdefault(self.members[aid], []).append(aid)
        return out


def _natural(aid: str) -> tuple[str, int, str]:
    """Sort ``infantry-10`` after ``infantry-9``."""
    head, _, tail = aid.rpartition("-")
    return (head, int(tail), "") if tail.isdigit() else (aid, -1, aid)


class Roster:
    """Live agents from liveliness samples, debounced.

    Args:
        fleet: only tokens of this fleet count; others are rejected (counted).
        debounce: seconds without any change before a change is reported.
        max_delay: report at the latest this long after the first pending change.
        rejects: where malformed keys are counted (kind ``alive``).
        clock: monotonic time source (tests pass a fake one).
    """

    def __init__(
        self,
        fleet: str,
        *,
        debounce: float = 0.5,
        max_delay: float | None = None,
        rejects: RejectCounter | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if debounce < 0:
            raise ValueError(f"debounce must be >= 0 s, got {debounce}")
        self.fleet = fleet
        self.debounce = float(debounce)
        self.max_delay = float(max_delay) if max_delay is not None else max(4 * debounce, 2.0)
        self.rejects = rejects if rejects is not None else RejectCounter()
        self.clock = clock
        self._live: dict[str, str] = {}  # what the tokens say now
        self._published: dict[str, str] = {}  # what the last settled change said
        self._first_pending: float | None = None
        self._last_change = 0.0

    @property
    def live(self) -> dict[str, str]:
        """Agent id -> type of every live token right now (undebounced)."""
        return dict(self._live)

    def is_live(self, aid: str) -> bool:
        """Whether ``aid`` holds a live token now (no copy: callable from a zenoh callback)."""
        return aid in self._live

    def apply(self, key: str, alive: bool) -> bool:
        """Apply one liveliness sample; returns False (and counts it) for a malformed key."""
        try:
            fleet, atype, aid = parse_alive_key(key)
        except KeyFormatError as exc:
            self.rejects.count("alive", "invalid", f"{key}: {exc}")
            return False
        if fleet != self.fleet:
            self.rejects.count("alive", "mismatch", f"{key}: not fleet {self.fleet!r}")
            return False
        known = self._live.get(aid)
        if alive:
            if known == atype:
                return True  # a duplicate (router + own get report the same token twice)
            if known is not None:
                # one id, two types: keep the first, the second is somebody's mistake
                self.rejects.count("alive", "duplicate", f"{key}: {aid} is already a {known}")
                return False
            self._live[aid] = atype
        else:
            if known != atype:
                return True  # the token of an id we rejected, or already gone
            del self._live[aid]
        now = self.clock()
        self._last_change = now
        if self._first_pending is None:
            self._first_pending = now
        return True

    def poll(self) -> RosterChange | None:
        """The settled roster if it differs from the last one reported, else None."""
        if self._first_pending is None:
            return None
        now = self.clock()
        quiet = now - self._last_change >= self.debounce
        overdue = now - self._first_pending >= self.max_delay
        if not (quiet or overdue):
            return None
        self._first_pending = None
        if self._live == self._published:
            return None  # came and went within the window
        return self.settle_now()

    def settle_now(self) -> RosterChange:
        """Report the live roster now, debounce or not (the host's start-up catch-up)."""
        self._first_pending = None
        before, after = self._published, dict(self._live)
        self._published = after
        return RosterChange(
            members=after,
            joined=tuple(sorted(set(after) - set(before), key=_natural)),
            left=tuple(sorted(set(before) - set(after), key=_natural)),
        )
