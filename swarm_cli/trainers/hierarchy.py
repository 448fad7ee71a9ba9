"""Demonstrators for the mining hierarchy (paper §6), bottom-up.

The paper's Realign and StayOnCircle HFAs are called ``RealignLeader`` and ``KeepOnCircle``
here, because the atomic behaviors they are built on already carry the paper's names.

Individual behaviors first (formation leaders, support agents, excavator, spotters), each taught
on one robot of a one-team scene and copied to its type; then the joint behaviors (data); then
the controllers, one level at a time: Support, Defense, Mining (InitILeaders, AlignILeaders,
SurroundExcavators, Excavate, MineOre), Locating and MultiMine, each taught by switching joint
behaviors while watching group features.

The gate (paper section 6): the excavator attaches and holds (Prospect) while the team forms up
around it (SupportForm, SurroundExcavators); Excavate starts the mining (Dig, DefGuard) when the
Mining composite DefenseAligned says the formation is complete, or after FORM_TIMEOUT ticks.

Targets with hierarchy context (paper §3, HITAB.md): the Excavator is ``level=1, subpath=1[*]``
from a formation leader; the peer leaders are ``level=1, subpath=0[*:1[*]]``; the formation
leader is ``level=1, subpath=1[*]`` from a support agent; the Locating team's spotters are
``level=1, subpath=1[*]`` from the excavator.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from controller_host.controllers import (
    JointBehavior,
    JointGroup,
    composite_feature,
    group_feature,
)
from swarm_agent.engine import Runner
from swarm_agent.hfa import DONE, HFA, FeatureSpec, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef, ground, hier, param
from swarm_cli.trainers.harness import KEEP, Lesson, LessonReport, Scene, teach

__all__ = ["JOINTS", "hierarchy_lessons", "train_hierarchy"]

CAT, CONT, TOR = FeatureKind.CATEGORICAL, FeatureKind.CONTINUOUS, FeatureKind.TOROIDAL
RADIUS = 60.0  # formation radius around the excavator
EXCAVATOR = hier(1, "1[*]")  # from a formation leader (Defense group 1)
PEER = hier(1, "0[*:1[*]]")  # peer formation leaders, from a formation leader
LEADER = hier(1, "1[*]")  # from an agent under Support
EXCAVATOR_FROM_SUPPORT = hier(2, "1[*]")  # Support > Defense > Mining: group 1 is the excavator
SPOTTERS = hier(1, "1[*]", "closest")  # the Locating team's spotters, from the excavator
THREAT = ground("ClosestThreat")
FREE_ORE = ground("ClosestUnattachedOre")


def _s(
    name: str, behavior: str = "", bind: dict[str, TargetRef] | None = None, **args
) -> StateSpec:
    return StateSpec(
        name, behavior, tuple(sorted((bind or {}).items())), tuple(sorted(args.items()))
    )


def _f(label: str, name: str, kind: FeatureKind, bind: dict[str, TargetRef] | None = None, **args):
    return FeatureSpec(
        label, name, kind, tuple(sorted((bind or {}).items())), tuple(sorted(args.items()))
    )


# -- individual behaviors --------------------------------------------------------------------
REALIGN = HFA(
    name="RealignLeader",
    agent_type="infantry",
    params=("T",),
    states=(
        _s("start"),
        _s("align", "Realign", {"target": param("T")}, radius=RADIUS),
        _s("done", DONE),
    ),
    features=(
        _f("rad", "RadiusError", CONT, {"target": param("T")}, radius=RADIUS),
        _f("ori", "OrientationError", TOR, {"target": param("T")}),
    ),
    doc="Move to the formation radius around T, T on the right; Done when there.",
)


def _realign(state: str, f: np.ndarray) -> str | None:
    rad, ori = f
    if state == "start":
        return "align"
    if state == "align" and rad < 2.0 and abs(ori) < 0.25:
        return "done"
    return None


STAY_ON_CIRCLE = HFA(
    name="KeepOnCircle",
    agent_type="infantry",
    params=("T",),
    states=(
        _s("start"),
        _s("orbit", "MoveAlongCircle", {"target": param("T")}, radius=RADIUS),
        _s("fix", "RealignLeader", {"T": param("T")}),
    ),
    features=(
        _f("rad", "RadiusError", CONT, {"target": param("T")}, radius=RADIUS),
        _f("ori", "OrientationError", TOR, {"target": param("T")}),
        _f("done", "@done", CAT),
    ),
    doc="Circle T; realign when off the circle or turned wrong.",
)


def _stay(state: str, f: np.ndarray) -> str | None:
    rad, ori, done = f
    if state == "start":
        return "fix"
    if state == "orbit" and (rad > 10.0 or abs(ori) > 1.0):
        return "fix"
    if state == "fix" and done:
        return "orbit"
    return None


FIND_PEER = HFA(
    name="FindPeer",
    agent_type="infantry",
    states=(
        _s("start"),
        _s("orbit", "MoveAlongCircle", {"target": EXCAVATOR}, radius=RADIUS),
        _s("done", DONE),
    ),
    features=(_f("seen", "Perceives", CAT, {"target": PEER}),),
    doc="Move around the circle until a peer leader is visible.",
)


def _find_peer(state: str, f: np.ndarray) -> str | None:
    if state == "start":
        return "orbit"
    if state == "orbit" and f[0]:
        return "done"
    return None


SPREAD_EVENLY = HFA(
    name="SpreadEvenly",
    agent_type="infantry",
    states=(_s("start"), _s("circle", "KeepOnCircle", {"T": EXCAVATOR}), _s("done", DONE)),
    features=(_f("vis", "ClosestVisibleIsClosest", CAT, {"target": PEER}),),
    doc="Circle the excavator until the closest visible peer is also the closest peer.",
)


def _spread(state: str, f: np.ndarray) -> str | None:
    # The paper's rule (section 6): move round the circle until the closest visible peer is the
    # closest peer. The leader whose closest peer is ahead stops (Done, and restarts when its
    # Defense runs it again), the others close up: together they spread out.
    if state == "start":
        return "circle"
    if state == "circle" and f[0]:
        return "done"
    return None


def _guard_hfa(name: str, agent_type: str, post: StateSpec, doc: str) -> HFA:
    return HFA(
        name=name,
        agent_type=agent_type,
        states=(_s("start"), post, _s("attack", "Attack", {"target": THREAT})),
        features=(_f("thr", "ThreatDistance", CONT),),
        doc=doc,
    )


DEFEND_POST = _guard_hfa(
    "DefendPost",
    "infantry",
    _s("post", "FaceAway", {"target": EXCAVATOR}),
    "Face away from the excavator (AlignDefensive); attack archers that come close.",
)
ESCORT = _guard_hfa(
    "Escort",
    "infantry",
    _s("post", "Follow", {"target": LEADER}, distance=15.0),
    "Stay with the formation leader; attack archers that come close.",
)


#: How far from the excavator its shields stand. The atomic Shield's own 5 puts five shields
#: on one spot beside it, and their jostling pushes the excavator off its deposit (reach 12);
#: at 9 they still cover it (shield radius 15).
COVER = 9.0
COVER_HFA = HFA(
    name="Cover",
    agent_type="shield",
    params=("T",),
    states=(
        _s("start"),
        _s("cover", "Shield", {"target": param("T"), "threat": THREAT}, distance=COVER),
    ),
    features=(_f("near", "DistanceTo", CONT, {"target": param("T")}),),
    doc="Stand between T (the excavator) and the nearest archer, COVER from T, shielding it.",
)


def _guard(state: str, f: np.ndarray) -> str | None:
    thr = f[0]
    if state == "start":
        return "post"
    if state == "post" and thr < 40.0:
        return "attack"
    if state == "attack" and thr > 55.0:
        return "post"
    return None


ORE_NEAR = 100.0  # the excavator goes for free ore closer than this
ON_ORE = 2.0  # ... right onto it: attaching at the edge of reach, a nudge would detach it


def _excavator_hfa(name: str, work: StateSpec, doc: str, seek: bool) -> HFA:
    states = [_s("start")]
    if seek:
        states.append(_s("seek", "GoTo", {"target": SPOTTERS}))
    states += [
        _s("approach", "GoTo", {"target": FREE_ORE}),
        _s("attach", "Attach", {"target": FREE_ORE}),
        work,
    ]
    return HFA(
        name=name,
        agent_type="excavator",
        states=tuple(states),
        features=(
            _f("ore", "DistanceTo", CONT, {"target": FREE_ORE}),
            _f("att", "Attached", CAT),
        ),
        doc=doc,
    )


PROSPECT = _excavator_hfa(
    "Prospect",
    _s("hold", "Stop"),
    "Follow the team's spotters until free ore is near, go onto it, attach and hold it (the "
    "Mining controller starts the mining once the formation is in place); when knocked off "
    "it, go back onto it.",
    seek=True,
)
DIG = _excavator_hfa(
    "Dig",
    _s("mine", "Mine"),
    "Mine the deposit held; when knocked off it, go back onto it and attach again.",
    seek=False,
)


class _TakeOreAway:
    """The trainer removes the deposit the excavator is about to attach to, once, to show
    what to do when the ore is lost (it reappears elsewhere, as a depleted deposit does)."""

    def __init__(self, state: str = "approach", wait: int = 3) -> None:
        self.state = state
        self.wait = wait
        self.done = False
        self.waited = 0

    def __call__(self, scene: Scene, s: object) -> None:
        if self.done or getattr(s, "state", "") != self.state:
            return
        self.waited += 1
        if self.waited < self.wait:
            return
        st = scene.world.state
        ex = st.pos[getattr(s, "agent", 0)]
        k = int(np.argmin(np.linalg.norm(st.dep_pos - ex, axis=1)))
        from sim_bridge.mining.rules import _relocate

        _relocate(st, k)
        self.done = True


class _ClearSight:
    """Once, ``wait`` ticks into ``state``, every deposit within ``radius`` of the trainee moves
    away (as mined-out deposits do), so the spotter is shown searching again."""

    def __init__(self, state: str, wait: int, radius: float) -> None:
        self.state, self.wait, self.radius = state, wait, radius
        self.waited = 0
        self.done = False

    def __call__(self, scene: Scene, s: object) -> None:
        if self.done or getattr(s, "state", "") != self.state:
            return
        self.waited += 1
        if self.waited < self.wait:
            return
        from sim_bridge.mining.rules import _relocate

        st = scene.world.state
        me = st.pos[getattr(s, "agent", 0)]
        for _ in range(20):  # a relocated deposit may land in sight again: move it again
            near = np.flatnonzero(np.linalg.norm(st.dep_pos - me, axis=1) < self.radius)
            if len(near) == 0:
                break
            for k in near:
                _relocate(st, int(k))
        self.done = True


class _KnockOff:
    """The trainer detaches the excavator from its deposit ``times`` times, each ``after``
    ticks into a state: in a crowd its escort pushes it off, and this shows what to do then."""

    def __init__(self, state: str, after: int = 30, times: int = 2) -> None:
        self.state = state
        self.after = after
        self.times = times
        self.held = 0

    def __call__(self, scene: Scene, s: object) -> None:
        if self.times <= 0:
            return
        self.held = self.held + 1 if getattr(s, "state", "") == self.state else 0
        if self.held > self.after:
            scene.world.state.attached[getattr(s, "agent", 0)] = -1
            self.held = 0
            self.times -= 1


class _HoldAway:
    """Once, the ``nth`` time the Mining controller starts surrounding its excavator (in any
    episode of the lesson), the trainer walks one of its shields straight away from the
    excavator for ``walk`` ticks and keeps it standing there until the controller stops
    surrounding: the formation cannot complete, and the trainer shows that mining starts
    anyway after FORM_TIMEOUT ticks. The shield stands still so that the support's error is
    the same while the trainer waits and when it gives up: only the time tells them apart.
    (A wandering shield's error grew to its largest at the timeout, and the learner, finding
    SupAligned and the time equally good, cut on SupAligned: a gate that never timed out.)"""

    def __init__(self, nth: int = 2, walk: int = 120) -> None:
        self.nth = nth
        self.walk = walk
        self.entries = 0
        self.prev = ""
        self.active = False
        self.ticks = 0

    def __call__(self, scene: Scene, s: object) -> None:
        state = getattr(s, "state", "")
        if state == "start":
            self.prev = ""
        if state == "surround" and self.prev != "surround":
            self.entries += 1
            self.active = self.entries == self.nth
            self.ticks = 0
        elif state != "surround":
            self.active = False
        self.prev = state
        if not self.active:
            return
        shield = _Team(scene).support_agents[1][0]
        row = scene.row_of(shield)
        want = "MoveAway" if self.ticks < self.walk else "Stop"
        self.ticks += 1
        if scene.robots.current_behavior(np.array([row]))[0] != want:
            bind = {"target": EXCAVATOR_FROM_SUPPORT} if want == "MoveAway" else None
            scene.command([shield], want, bind)


def _open_ground(scene: Scene, margin: float = 75.0) -> None:
    """The trainer moves every deposit lying within ``margin`` of a wall to open ground (as a
    mined-out deposit moves), so a formation of radius RADIUS fits round any of them: the
    practice ground for formations that complete. Deposits mined out later reappear anywhere."""
    from sim_bridge.mining.rules import _relocate

    st = scene.world.state
    size = scene.world.config.map_size
    for k in range(len(st.dep_pos)):
        for _ in range(50):
            x, y = st.dep_pos[k]
            if min(x, y, size - x, size - y) >= margin:
                break
            _relocate(st, k)


def _events(*events: Callable[[Scene, object], None]) -> Callable[[Scene, object], None]:
    def run(scene: Scene, s: object) -> None:
        for e in events:
            e(scene, s)

    return run


def _excavator(work: str, seek: bool) -> Callable[[str, np.ndarray], str | None]:
    lost = "seek" if seek else "approach"

    def decide(state: str, f: np.ndarray) -> str | None:
        ore, att = f
        good = ore < ORE_NEAR  # free ore near
        if state == "start":
            if att:
                return work
            return "approach" if good or not seek else "seek"
        if state == "seek" and good:
            return "approach"
        if state == "approach" and ore < ON_ORE:
            return "attach"
        if state == "approach" and seek and not good:  # the ore is gone: look again
            return "seek"
        if state == "attach" and att:
            return work
        if state == "attach" and ore > ORE_NEAR:
            return lost
        if state == work and not att:
            return "approach" if good else lost
        return None

    return decide


_prospect = _excavator("hold", seek=True)
_dig = _excavator("mine", seek=False)


SEEK_ORE = HFA(
    name="SeekOre",
    agent_type="spotter",
    states=(_s("start"), _s("wander", "Wander"), _s("hold", "Follow", {"target": FREE_ORE})),
    features=(_f("vis", "Visible", CAT, {"target": FREE_ORE}),),
    doc="Search for free ore; stay by it so the team can find it.",
)


def _seek(state: str, f: np.ndarray) -> str | None:
    good = bool(f[0])
    if state == "start":
        return "hold" if good else "wander"
    if state == "wander" and good:
        return "hold"
    if state == "hold" and not good:
        return "wander"
    return None


# -- joint behaviors (data, no code) ---------------------------------------------------------
def _j(name: str, ctype: str, *groups: tuple[int, str, dict[str, TargetRef]], doc: str = ""):
    return JointBehavior(
        name,
        ctype,
        tuple(JointGroup(g, b, tuple(sorted(bind.items()))) for g, b, bind in groups),
        doc,
    )


JOINTS = (
    _j(
        "S_Protect",
        "Support",
        (0, "Escort", {}),
        (1, "Cover", {"T": EXCAVATOR_FROM_SUPPORT}),
        (2, "KeepBehind", {"target": LEADER, "threat": THREAT}),
        doc="Infantry escort the formation leader, shields cover the excavator, spotters spot.",
    ),
    _j(
        "S_Form",
        "Support",
        (0, "Follow", {"target": LEADER}),
        (1, "Follow", {"target": EXCAVATOR_FROM_SUPPORT}),
        (2, "Follow", {"target": LEADER}),
        doc="Forming up: infantry and spotters keep within 20 of the formation leader, shields "
        "within 20 of the excavator; nobody chases (archers come only once ore is mined).",
    ),
    _j("D_Position", "Defense", (1, "RealignLeader", {"T": EXCAVATOR}), (0, "SupportForm", {})),
    _j("D_FindPeer", "Defense", (1, "FindPeer", {}), (0, "SupportForm", {})),
    _j("D_Spread", "Defense", (1, "SpreadEvenly", {}), (0, "SupportForm", {})),
    _j(
        "D_Align",
        "Defense",
        (1, "FaceAway", {"target": EXCAVATOR}),
        (0, "SupportForm", {}),
        doc="The paper's AlignDefensive: the leader turns outward from the excavator.",
    ),
    _j("D_Guard", "Defense", (1, "DefendPost", {}), (0, "SupportLeader", {})),
    _j("D_Travel", "Defense", (1, "Follow", {"target": EXCAVATOR}), (0, "SupportLeader", {})),
    _j("PositionILeader", "Mining", (0, "DefPosition", {})),
    _j("FindPeerILeader", "Mining", (0, "DefFindPeer", {})),
    _j("SpreadILeader", "Mining", (0, "DefSpread", {})),
    _j("AlignDefensive", "Mining", (0, "DefAlign", {})),
    _j("M_Travel", "Mining", (1, "Prospect", {}), (0, "DefTravel", {})),
    _j(
        "M_Mine",
        "Mining",
        (1, "Dig", {}),
        (0, "DefGuard", {}),
        doc="The formation is in place: the excavator mines, leaders and support defend.",
    ),
    _j("L_Search", "Locating", (1, "SeekOre", {}), (0, "MineOre", {})),
    _j("MM_All", "MultiMine", (0, "Locate", {})),
)


# -- controller behaviors --------------------------------------------------------------------
#: While forming up every support agent keeps within this of whom it follows (the atomic
#: Follow's default: a joint behavior's groups take no arguments).
FORM_FOLLOW = 20.0


def _support_features(err: str, radii: tuple[float, float, float]) -> tuple[FeatureSpec, ...]:
    """The three groups' worst errors (``err``: RadiusError or BeyondDistance) from their posts
    (infantry and spotters by the leader, shields by the excavator they cover), then the
    paper's composite DefenseAligned = Max of the three."""
    inf, sh, sp = radii
    arg = "radius" if err == "RadiusError" else "distance"

    def at(v: float) -> dict[str, Any]:  # the error feature's own argument
        return {arg: v}

    return (
        group_feature("inf_err", 0, err, "max", bind={"target": LEADER}, **at(inf)),
        group_feature("sh_err", 1, err, "max", bind={"target": EXCAVATOR_FROM_SUPPORT}, **at(sh)),
        group_feature("sp_err", 2, err, "max", bind={"target": LEADER}, **at(sp)),
        composite_feature("DefenseAligned", ["inf_err", "sh_err", "sp_err"], "max"),
    )


def _support(name: str, state: str, joint: str, features: tuple[FeatureSpec, ...], doc: str):
    return HFA(
        name=name,
        agent_type="Support",
        states=(_s("start"), _s(state, joint)),
        features=features,
        doc=doc,
    )


SUPPORT_LEADER = _support(
    "SupportLeader",
    "protect",
    "S_Protect",
    _support_features("RadiusError", (15.0, COVER, 30.0)),
    "Protect the formation leader; DefenseAligned = Max of the three groups' errors.",
)
SUPPORT_FORM = _support(
    "SupportForm",
    "form",
    "S_Form",
    _support_features("BeyondDistance", (FORM_FOLLOW,) * 3),
    "Form up by the formation leader and the excavator; DefenseAligned = Max of the three "
    "groups' distances beyond their posts' reach (the paper's Support composite).",
)


def _defense(name: str, joint: str) -> HFA:
    return HFA(
        name=name,
        agent_type="Defense",
        states=(_s("start"), _s("run", joint)),
        features=(
            group_feature("LeaderDone", 1, "@done", "all", kind=CAT),
            group_feature("SupAligned", 0, "DefenseAligned", "max"),
            group_feature(
                "LeaderGap",
                1,
                "AngularGapImbalance",
                "max",
                bind={"target": EXCAVATOR},
                level=1,
                subpath="0[*:1[*]]",
            ),
            group_feature(
                "AlignedRear",
                1,
                "FacingAwayError",
                "max",
                bind={"target": EXCAVATOR},
                scale=RADIUS,
            ),
        ),
        doc=f"Run {joint}; pass up the leader's Done, gap balance and facing (AlignedRear) and "
        "the support's alignment.",
    )


DEFENSE_HFAS = tuple(
    _defense(n, j)
    for n, j in (
        ("DefPosition", "D_Position"),
        ("DefFindPeer", "D_FindPeer"),
        ("DefSpread", "D_Spread"),
        ("DefAlign", "D_Align"),
        ("DefGuard", "D_Guard"),
        ("DefTravel", "D_Travel"),
    )
)
_ALL_DONE = group_feature("all_done", 0, "LeaderDone", "min", kind=CAT)


def _two_step(name: str, first: str, second: str, doc: str) -> HFA:
    return HFA(
        name=name,
        agent_type="Mining",
        states=(_s("start"), _s("first", first), _s("second", second), _s("done", DONE)),
        features=(_ALL_DONE,),
        doc=doc,
    )


INIT_ILEADERS = _two_step(
    "InitILeaders",
    "PositionILeader",
    "FindPeerILeader",
    "Leaders to the radius, then around the circle until a peer is visible.",
)
ALIGN_ILEADERS = HFA(
    name="AlignILeaders",
    agent_type="Mining",
    states=(_s("start"), _s("spread", "SpreadILeader"), _s("align", "AlignDefensive")),
    features=(group_feature("uneven", 0, "LeaderGap", "max"),),
    doc="Spread the leaders evenly; when all are roughly equidistant to their two closest "
    "peers, turn them outward.",
)
#: AlignILeaders' trainer calls the leaders "roughly equidistant" below this gap imbalance
#: (|gap ahead - gap behind| / their sum, worst leader): 0.2 is gaps within 1.5 : 1.
EVEN = 0.2


def _align_ileaders(state: str, f: np.ndarray) -> str | None:
    if state == "start":
        return "spread"
    if state == "spread" and f[0] < EVEN:
        return "align"
    return None


SURROUND = HFA(
    name="SurroundExcavators",
    agent_type="Mining",
    states=(_s("start"), _s("init", "InitILeaders"), _s("align", "AlignILeaders")),
    features=(_f("done", "@done", CAT),),
    doc="InitILeaders until Done, then AlignILeaders (paper Figure 3).",
)
#: Excavate's trainer calls the formation complete when the Mining composite DefenseAligned
#: (the worst distance of any support agent beyond its post's reach, of any leader's heading
#: from outward as an arc at the radius) is below this, world units.
ALIGNED = 8.0
#: ... and starts mining anyway after this many ticks of surrounding (a formation that cannot
#: finish, e.g. an agent held away or a leader pinned at a wall, must not stall the team).
FORM_TIMEOUT = 600.0
EXCAVATE = HFA(
    name="Excavate",
    agent_type="Mining",
    states=(_s("start"), _s("surround", "SurroundExcavators"), _s("mine", "M_Mine")),
    features=(
        group_feature("SupAligned", 0, "SupAligned", "max"),
        group_feature("AlignedRear", 0, "AlignedRear", "max"),
        # the paper's Mining composite: Max of SupAligned and Max(AlignedRear), world units
        composite_feature("DefenseAligned", ["SupAligned", "AlignedRear"], "max"),
        _f("time", "@time", CONT),
    ),
    doc="At the ore the excavator holds: surround it, and mine once the defensive formation "
    "is complete (DefenseAligned), or after FORM_TIMEOUT ticks.",
)
MINE_ORE = HFA(
    name="MineOre",
    agent_type="Mining",
    states=(_s("start"), _s("travel", "M_Travel"), _s("work", "Excavate")),
    features=(
        group_feature("held", 1, "Attached", "any", kind=CAT),
        # how far the excavator is from free ore: knocked off its deposit, a few units
        group_feature("ore", 1, "DistanceTo", "min", bind={"target": FREE_ORE}),
    ),
    doc="Travel with the spotters to ore; at the ore the excavator holds, Excavate; travel on "
    "when the deposit is gone (not when the excavator is only knocked off it).",
)
LOCATE = HFA(
    name="Locate",
    agent_type="Locating",
    states=(_s("start"), _s("search", "L_Search")),
    features=(group_feature("found", 1, "Visible", "any", kind=CAT, bind={"target": FREE_ORE}),),
    doc="Spotters search for ore for the mining team.",
)
MULTI_MINE = HFA(
    name="MultiMine",
    agent_type="MultiMine",
    states=(_s("start"), _s("all", "MM_All")),
    features=(group_feature("teams_mining", 0, "found", "sum"),),
    doc="Every Locating team mines in parallel.",
)


# -- the trainer's judgement for controllers -------------------------------------------------
def _first_then(
    first: str, second: str, end: str | None
) -> Callable[[str, np.ndarray], str | None]:
    def decide(state: str, f: np.ndarray) -> str | None:
        if state == "start":
            return first
        if state == first and f[0]:
            return second
        if end is not None and state == second and f[0]:
            return end
        return None

    return decide


def _start_only(target: str) -> Callable[[str, np.ndarray], str | None]:
    def decide(state: str, f: np.ndarray) -> str | None:
        return target if state == "start" else None

    return decide


#: An excavator this close to free ore has been knocked off its deposit (it goes back onto
#: it); farther, the deposit is gone (mined out) and the team travels on.
KNOCKED = 15.0


def _mine_ore(state: str, f: np.ndarray) -> str | None:
    held, ore = f
    if state == "start":
        return "travel"
    if state == "travel" and held:
        return "work"
    if state == "work" and not held:
        # knocked off: the excavator steps back onto its ore, the formation stays
        return "travel" if ore > KNOCKED else KEEP
    return None


def _excavate(state: str, f: np.ndarray) -> str | None:
    _, _, aligned, time = f
    if state == "start":
        return "surround"
    if state == "surround" and (aligned < ALIGNED or time > FORM_TIMEOUT):
        return "mine"
    return None


# -- scenes ----------------------------------------------------------------------------------
class _Team:
    """Who is who in a one-team scene."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.mining = scene.controllers_of("Mining")[0]
        self.defense = scene.controllers_of("Defense")
        self.support = scene.controllers_of("Support")
        self.leaders = [scene.members(d, 1)[0] for d in self.defense]
        self.excavator = scene.members(self.mining, 1)[0]
        self.locating = scene.controllers_of("Locating")[0]
        self.scouts = list(scene.members(self.locating, 1))
        self.support_agents = {
            g: [a for s in self.support for a in scene.members(s, g)] for g in range(3)
        }

    def row(self, agent: str) -> int:
        return self.scene.row_of(agent)

    def settle(self, ticks: int) -> None:
        for _ in range(ticks):
            self.scene.step()


def _scene(
    lib: Library, seed: int, archers: int = 0, map_size: float = 580.0
) -> tuple[Scene, _Team]:
    sc = Scene(lib, seed=seed, archers=archers, map_size=map_size)
    return sc, _Team(sc)


def _mining_scene(lib: Library, seed: int, archers: int) -> tuple[Scene, _Team]:
    """A team whose excavator is mining (the trainer parked it on ore), archers about."""
    sc, t = _holding_scene(lib, seed, archers)
    sc.command([t.excavator], "Dig")
    for _ in range(100):
        sc.step()
        if sc.world.sense().extra["mining"][t.row(t.excavator)]:
            break
    return sc, t


def _holding_scene(lib: Library, seed: int, archers: int = 0) -> tuple[Scene, _Team]:
    """A team whose excavator holds ore (Prospect found it and attached), not mining yet."""
    sc, t = _scene(lib, seed, archers)
    sc.command([t.excavator], "Prospect")
    sc.command(t.scouts, "SeekOre")
    for _ in range(3000):
        sc.step()
        if sc.world.sense().extra["attached"][t.row(t.excavator)] >= 0:
            break
    return sc, t


def hierarchy_lessons(lib: Library) -> list[Lesson]:
    """Every lesson of the hierarchy, in the order they must be taught."""

    def leader_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _scene(lib, seed)
        return sc, sc.robots, t.row(t.leaders[0])

    def ring_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _scene(lib, seed)
        sc.command(t.leaders, "RealignLeader", {"T": EXCAVATOR})
        t.settle(150)
        return sc, sc.robots, t.row(t.leaders[0])

    def drifting_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _scene(lib, seed)
        sc.command([t.excavator], "Wander", {})  # the excavator moves off: the circle drifts
        return sc, sc.robots, t.row(t.leaders[0])

    def guard_scene(trainee: str) -> Callable[[int], tuple[Scene, Runner, int]]:
        def setup(seed: int) -> tuple[Scene, Runner, int]:
            sc, t = _mining_scene(lib, seed, archers=80)
            sc.command(t.leaders, "RealignLeader", {"T": EXCAVATOR})
            t.settle(100)
            if trainee == "leader":
                return sc, sc.robots, t.row(t.leaders[0])
            sc.command(t.leaders, "DefendPost")
            return sc, sc.robots, t.row(t.support_agents[0][0])

        return setup

    def excavator_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _scene(lib, seed)
        sc.command(t.scouts, "SeekOre")
        return sc, sc.robots, t.row(t.excavator)

    def dig_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _holding_scene(lib, seed)
        return sc, sc.robots, t.row(t.excavator)

    def shield_scene(seed: int) -> tuple[Scene, Runner, int]:
        sc, t = _holding_scene(lib, seed)
        return sc, sc.robots, t.row(t.support_agents[1][0])

    def scout_scene(seed: int) -> tuple[Scene, Runner, int]:
        # odd seeds on the large map, where a spotter often starts with no free ore in sight
        sc, t = _scene(lib, seed, map_size=1080.0 if seed % 2 else 580.0)
        return sc, sc.robots, t.row(t.scouts[0])

    def ctl_scene(ctype: str, prep: Callable[[Scene, _Team], None] | None = None, archers: int = 0):
        def setup(seed: int) -> tuple[Scene, Runner, int]:
            sc, t = _scene(lib, seed, archers)
            if prep is not None:
                prep(sc, t)
            return sc, sc.controllers(ctype), 0

        return setup

    def travel_prep(sc: Scene, t: _Team) -> None:
        sc.command(t.scouts, "SeekOre")

    def holding_prep(sc: Scene, t: _Team) -> None:
        # on open ground, the excavator holding ore (Prospect), the team still where it started
        _open_ground(sc)
        sc.command([t.excavator], "Prospect")
        sc.command(t.scouts, "SeekOre")
        sc.controllers("Defense").command(np.arange(len(t.defense)), "DefTravel")
        for _ in range(3000):
            sc.step()
            if sc.world.sense().extra["attached"][t.row(t.excavator)] >= 0:
                break

    def ring_prep(sc: Scene, t: _Team) -> None:
        sc.controllers("Mining").command([0], "InitILeaders")
        for _ in range(600):
            sc.step()
            if sc.controllers("Mining").done[0]:
                break

    L = Lesson
    return [
        L(
            REALIGN,
            _realign,
            leader_scene,
            2,
            300,
            bindings={"T": EXCAVATOR},
            stop_on="done",
            correct_rounds=2,
        ),
        L(
            STAY_ON_CIRCLE,
            _stay,
            drifting_scene,
            2,
            600,
            correct_ticks=1200,
            bindings={"T": EXCAVATOR},
            keep_every=15,
            correct_rounds=6,
        ),
        L(FIND_PEER, _find_peer, ring_scene, 2, 300, stop_on="done", correct_rounds=3),
        L(SPREAD_EVENLY, _spread, ring_scene, 2, 400, stop_on="done", correct_rounds=2),
        L(
            SEEK_ORE,
            _seek,
            scout_scene,
            2,
            800,
            correct_ticks=300,
            correct_rounds=8,
            event=_ClearSight("hold", 60, 260.0),
        ),
        L(
            PROSPECT,
            _prospect,
            excavator_scene,
            2,
            2500,
            correct_ticks=1000,
            correct_rounds=2,
            # the ore lost on the way (approach) and at the moment of attaching (attach: in a
            # crowd the excavator is pushed past its deposit and faces away from it, and out of
            # sight the ore reads as gone): both times it looks again (seek)
            event=_events(_TakeOreAway(), _TakeOreAway("attach", 1), _KnockOff("hold", 40, 2)),
        ),
        L(
            DIG,
            _dig,
            dig_scene,
            2,
            600,
            correct_ticks=600,
            correct_rounds=2,
            event=_KnockOff("mine", 40, 2),
        ),
        L(DEFEND_POST, _guard, guard_scene("leader"), 1, 800, correct_ticks=400, correct_rounds=2),
        L(ESCORT, _guard, guard_scene("support"), 1, 800, correct_ticks=400, correct_rounds=4),
        L(
            COVER_HFA,
            _start_only("cover"),
            shield_scene,
            1,
            5,
            bindings={"T": EXCAVATOR_FROM_SUPPORT},
        ),
        # controllers, bottom-up
        L(SUPPORT_LEADER, _start_only("protect"), ctl_scene("Support"), 1, 5),
        L(SUPPORT_FORM, _start_only("form"), ctl_scene("Support"), 1, 5),
        *(L(h, _start_only("run"), ctl_scene("Defense"), 1, 5) for h in DEFENSE_HFAS),
        L(
            INIT_ILEADERS,
            _first_then("first", "second", "done"),
            ctl_scene("Mining"),
            1,
            900,
            stop_on="done",
            keep_every=20,
            correct_rounds=2,
        ),
        L(
            ALIGN_ILEADERS,
            _align_ileaders,
            ctl_scene("Mining", ring_prep),
            1,
            900,
            keep_every=25,
            stop_on="align",
            correct_rounds=2,
        ),
        L(SURROUND, _first_then("init", "align", None), ctl_scene("Mining"), 1, 900),
        L(
            EXCAVATE,
            _excavate,
            ctl_scene("Mining", holding_prep, archers=40),
            6,
            900,
            stop_on="mine",
            keep_every=25,
            event=_HoldAway(),
        ),
        L(
            MINE_ORE,
            _mine_ore,
            ctl_scene("Mining", travel_prep, archers=40),
            2,
            3000,
            correct_ticks=1500,
            correct_rounds=1,
            keep_every=50,
        ),
        L(LOCATE, _start_only("search"), ctl_scene("Locating"), 1, 5),
        L(MULTI_MINE, _start_only("all"), ctl_scene("MultiMine"), 1, 5),
    ]


def train_hierarchy(
    lib: Library, *, seed: int = 0, log: Callable[[str], None] | None = None
) -> list[LessonReport]:
    """Teach the whole hierarchy into ``lib`` (which must accept joint behaviors)."""
    say = log or (lambda _m: None)
    reports = []
    for j in JOINTS:
        lib.put(j.to_dict(), kind="joint")
    for lesson in hierarchy_lessons(lib):
        _, rep = teach(lesson, lib, seed=seed)
        say(f"{rep.name}: {rep.samples} samples, {rep.corrections} corrections {rep.per_state}")
        reports.append(rep)
    return reports
