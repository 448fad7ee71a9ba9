"""The live roster: which agents hold a liveliness token *and* publish states, debounced.

An agent is a member only while it holds a liveliness token and its states keep arriving: a
token alone (anyone on the network can declare one) makes it *pending*, and the number of
pending ids is bounded (the oldest is forgotten first, counted). A member whose newest state is
more than ``stale_after`` older than another member's -- a hung process (SIGSTOP), a link that
went silent without closing, while the others keep publishing -- leaves at once, without
waiting for the Zenoh lease to drop its token; its next state brings it back. When *every*
member goes silent the roster drops nobody by state age: the world is paused (a lockstep sim
waiting for a robot, a finished run, the host's own link down) and the lease decides.

The host's callbacks only queue ``(key, alive)`` pairs and states; the main loop feeds them to
:meth:`Roster.apply` and :meth:`Roster.heard`, and asks :meth:`Roster.poll` whether a settled
change is due. A change is settled once no member has joined or left for ``debounce`` seconds
(a fleet starting up, or a flapping link, causes one rescale instead of dozens), but never
later than ``max_delay`` after the first unsettled change, so a steady trickle of joins cannot
postpone rescaling forever. A member that leaves and comes back within the window is no change
at all. A stale member's departure is reported at the next poll (its silence already lasted
``stale_after``).
"""

from __future__ import annotations

import time
from collections import OrderedDict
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
    """Live agents from liveliness samples and state arrivals, debounced.

    Args:
        fleet: only tokens of this fleet count; others are rejected (counted).
        debounce: seconds without any change before a change is reported.
        max_delay: report at the latest this long after the first pending change.
        stale_after: a member whose newest state is this many seconds older than another
            member's leaves (0: never by state age). Agents publish a state every tick (10 Hz
            by default): it must be well above their tick period.
        max_pending: tokens without a state kept at most (the oldest is forgotten, counted
            ``alive/evicted``).
        rejects: where malformed keys are counted (kind ``alive``).
        clock: monotonic time source (tests pass a fake one).
    """

    def __init__(
        self,
        fleet: str,
        *,
        debounce: float = 0.5,
        max_delay: float | None = None,
        stale_after: float = 1.0,
        max_pending: int = 1024,
        rejects: RejectCounter | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if debounce < 0:
            raise ValueError(f"debounce must be >= 0 s, got {debounce}")
        if stale_after < 0:
            raise ValueError(f"stale_after must be >= 0 s, got {stale_after}")
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        self.fleet = fleet
        self.debounce = float(debounce)
        self.max_delay = float(max_delay) if max_delay is not None else max(4 * debounce, 2.0)
        self.stale_after = float(stale_after)
        self.max_pending = int(max_pending)
        self.rejects = rejects if rejects is not None else RejectCounter()
        self.clock = clock
        self._live: dict[str, str] = {}  # members now: token and fresh states
        self._pending: OrderedDict[str, str] = OrderedDict()  # token, no (fresh) state yet
        self._seen: dict[str, float] = {}  # member -> when its newest state arrived
        self._published: dict[str, str] = {}  # what the last settled change said
        self._first_pending: float | None = None
        self._last_change = 0.0
        self._urgent = False  # a stale member left: report at the next poll
        #: members dropped because their states stopped while others' kept coming
        self.stale_drops = 0
        #: pending tokens forgotten to keep the bound
        self.evicted = 0

    @property
    def live(self) -> dict[str, str]:
        """Agent id -> type of every member right now (undebounced)."""
        return dict(self._live)

    @property
    def pending(self) -> dict[str, str]:
        """Agent id -> type of every token still waiting for a state."""
        return dict(self._pending)

    def type_of(self, aid: str) -> str | None:
        """The type of a member's or a pending id's token (None: no token known)."""
        return self._live.get(aid) or self._pending.get(aid)

    def is_live(self, aid: str) -> bool:
        """Whether ``aid`` holds a token we know of now, member or pending (no copy: callable
        from a zenoh callback): its states are worth decoding."""
        return aid in self._live or aid in self._pending

    def apply(self, key: str, alive: bool) -> bool:
        """Apply one liveliness sample; returns False (and counts it) for a rejected key."""
        try:
            fleet, atype, aid = parse_alive_key(key)
        except KeyFormatError as exc:
            self.rejects.count("alive", "invalid", f"{key}: {exc}")
            return False
        if fleet != self.fleet:
            self.rejects.count("alive", "mismatch", f"{key}: not fleet {self.fleet!r}")
            return False
        known = self._live.get(aid) or self._pending.get(aid)
        if alive:
            if known == atype:
                return True  # a duplicate (router + own get report the same token twice)
            if known is not None:
                # one id, two types: keep the first, the second is somebody's mistake
                self.rejects.count("alive", "duplicate", f"{key}: {aid} is already a {known}")
                return False
            self._add_pending(aid, atype)
            return True
        if known != atype:
            return True  # the token of an id we rejected, or already gone
        self._pending.pop(aid, None)
        if aid in self._live:
            self._leave(aid)
        return True

    def heard(self, aid: str, atype: str) -> bool:
        """A valid state of ``aid`` (a ``atype``) arrived now; True if it is or became a member.

        A state without a token, or of another type than the token's, admits nobody."""
        now = self.clock()
        if self._live.get(aid) == atype:
            self._seen[aid] = now
            return True
        if self._pending.get(aid) != atype:
            return False
        del self._pending[aid]
        self._live[aid] = atype
        self._seen[aid] = now
        self._changed(now)
        return True

    def check_stale(self) -> list[str]:
        """Drop members whose states stopped while others' keep arriving; returns them.

        They stay pending (their token is still there): their next state brings them back."""
        if self.stale_after <= 0 or not self._seen:
            return []
        # stale = others kept publishing for stale_after after its last state: when everyone
        # goes silent (a paused world, our own link) nobody is newer, so nobody is dropped --
        # not even the one that happened to stop a tick before the rest
        newest = max(self._seen.values())
        gone = [aid for aid, t in self._seen.items() if newest - t > self.stale_after]
        for aid in gone:
            atype = self._live[aid]
            self._leave(aid)
            self._add_pending(aid, atype)
            self.stale_drops += 1
        if gone:
            self._urgent = True
        return gone

    def _add_pending(self, aid: str, atype: str) -> None:
        self._pending[aid] = atype
        self._pending.move_to_end(aid)
        while len(self._pending) > self.max_pending:
            old, _ = self._pending.popitem(last=False)
            self.evicted += 1
            self.rejects.count("alive", "evicted", f"{old}: over {self.max_pending} pending ids")

    def _leave(self, aid: str) -> None:
        del self._live[aid]
        self._seen.pop(aid, None)
        self._changed(self.clock())

    def _changed(self, now: float) -> None:
        self._last_change = now
        if self._first_pending is None:
            self._first_pending = now

    def poll(self) -> RosterChange | None:
        """The settled roster if it differs from the last one reported, else None."""
        if self._first_pending is None:
            return None
        now = self.clock()
        quiet = now - self._last_change >= self.debounce
        overdue = now - self._first_pending >= self.max_delay
        if not (quiet or overdue or self._urgent):
            return None
        self._first_pending = None
        self._urgent = False
        if self._live == self._published:
            return None  # came and went within the window
        return self.settle_now()

    def settle_now(self) -> RosterChange:
        """Report the live roster now, debounce or not (the host's start-up catch-up)."""
        self._first_pending = None
        self._urgent = False
        before, after = self._published, dict(self._live)
        self._published = after
        return RosterChange(
            members=after,
            joined=tuple(sorted(set(after) - set(before), key=_natural)),
            left=tuple(sorted(set(before) - set(after), key=_natural)),
        )
