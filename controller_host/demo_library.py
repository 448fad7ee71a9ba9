"""A small, honest behavior library for the distributed runtime's tests and fleet demos.

Nothing here is scripted at run time: the HFAs are ordinary behavior documents whose
transition trees are fitted (:func:`~swarm_agent.training.fit_hfa`) from a few explicit
demonstration samples, and the joint behaviors are data. The real mining library comes from
the scripted demonstrator; this one exists so a fleet has something meaningful to run.

Contents (for the hierarchy it is built for):

* ``Approach`` (any robot, parameter ``target``): GoTo the target, hold (Stop) within 20
  units, go again past 40. Fitted from 10 samples over ``DistanceTo(target)``.
* Squad hierarchy (:data:`SQUAD_SPEC`, one controller over excavator / infantry / spotter):
  joint ``SquadSearch`` (excavator Stop, infantry Approach the squad's excavator -- a target
  with hierarchy context, ``level 0, subpath 0[*]`` --, spotters Wander) and ``SquadRegroup``
  (spotters Approach the excavator too); controller HFA ``SquadControl`` switches between them
  on the group feature ``spot_far`` = max over spotters of their distance to the closest
  excavator they see (1e6 when none is in sight).
* Mining hierarchy (deploy/hierarchies/mining.toml): ``MultiMineRun`` -> ``LocatingControl``
  (the same switch, on Locating's spotters, regrouping on the excavator two levels down with
  ``subpath 0[*:1[*]]``) -> ``MiningRun`` -> ``DefenseRun`` -> ``SupportRun``; infantry
  leaders approach their excavator (``level 1, subpath 1[*]``), supporters their formation
  leader (``level 1, subpath 1[*]``).
* ``Blink`` (any root controller): alternates two joint behaviors every ``period`` ticks,
  on ``@time`` (the runtime benchmark uses it to emit a joint command at a known rate).
"""

from __future__ import annotations

from pathlib import Path

from controller_host.controllers import (
    JointBehavior,
    JointGroup,
    controller_library,
    group_feature,
)
from controller_host.spec import HierarchySpec, parse_spec
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.library import Library
from swarm_agent.targets import TargetRef, ground, hier, param
from swarm_agent.training import fit_hfa

__all__ = [
    "SQUAD_SPEC",
    "approach_hfa",
    "blink_hfa",
    "build_demo_library",
    "root_behavior_for",
    "seed_library",
]

SQUAD_SPEC = """
# One controller over a small mixed squad (the quick fleet: deploy/fleets/small.toml).
root = "Squad"
[controllers.Squad]
groups = [
    { of = "excavator", min = 1, pref = 1, max = 1 },
    { of = "infantry", min = 1, pref = 2, max = 4 },
    { of = "spotter", min = 1, pref = 1, max = 3 },
]
"""

FAR = 250.0  # spotters beyond this from any excavator they see: regroup
NEAR = 80.0  # back within this: search again
_SEEN_EXCAVATOR = ground("ClosestAgent", type="excavator")


def approach_hfa() -> HFA:
    """``Approach(target)``: GoTo until within 20, hold, go again past 40 (fitted)."""
    draft = HFA(
        name="Approach",
        params=("target",),
        states=(
            StateSpec("start"),
            StateSpec("go", "GoTo", bind=(("target", param("target")),)),
            StateSpec("hold", "Stop"),
        ),
        features=(FeatureSpec("dist", "DistanceTo", bind=(("target", param("target")),)),),
        doc="Go to the target and stay near it.",
    )
    s = [
        Sample(0, 1, (5.0,)), Sample(0, 1, (60.0,)), Sample(0, 1, (1e6,)),
        Sample(1, 1, (60.0,), True), Sample(1, 1, (1e6,), True), Sample(1, 2, (15.0,)),
        Sample(2, 2, (15.0,), True), Sample(2, 2, (30.0,), True), Sample(2, 1, (45.0,)),
        Sample(1, 1, (25.0,), True),
    ]  # fmt: skip
    return fit_hfa(draft.with_samples(s))


def _switch_hfa(name: str, ctype: str, feature: FeatureSpec, search: str, regroup: str) -> HFA:
    """A controller HFA: ``search`` until the feature exceeds FAR, ``regroup`` until < NEAR."""
    draft = HFA(
        name=name,
        agent_type=ctype,
        states=(StateSpec("start"), StateSpec("search", search), StateSpec("regroup", regroup)),
        features=(feature,),
        doc=f"Search; regroup when spotters are more than {FAR:g} from their excavator.",
    )
    s = [
        Sample(0, 1, (0.0,)), Sample(0, 1, (500.0,)), Sample(0, 1, (1e6,)),
        Sample(1, 1, (20.0,), True), Sample(1, 1, (200.0,), True),
        Sample(1, 2, (FAR + 50,)), Sample(1, 2, (1e6,)),
        Sample(2, 2, (FAR + 50,), True), Sample(2, 2, (1e6,), True), Sample(2, 2, (150.0,), True),
        Sample(2, 1, (NEAR / 2,)), Sample(2, 1, (10.0,)),
    ]  # fmt: skip
    return fit_hfa(draft.with_samples(s))


def _spot_far(group: int) -> FeatureSpec:
    return group_feature("spot_far", group, "DistanceTo", "max", bind={"target": _SEEN_EXCAVATOR})


def blink_hfa(ctype: str, a: str, b: str, period: int = 10) -> HFA:
    """Alternate joint behaviors ``a`` and ``b`` every ``period`` controller ticks."""
    draft = HFA(
        name="Blink",
        agent_type=ctype,
        states=(StateSpec("start"), StateSpec("a", a), StateSpec("b", b)),
        features=(FeatureSpec("t", "@time"),),
        doc=f"Switch between {a} and {b} every {period} ticks (benchmark).",
    )
    p = float(period)
    s = [
        Sample(0, 1, (0.0,)), Sample(0, 1, (1.0,)),
        Sample(1, 1, (0.0,), True), Sample(1, 1, (p - 1,), True), Sample(1, 2, (p,)),
        Sample(2, 2, (0.0,), True), Sample(2, 2, (p - 1,), True), Sample(2, 1, (p,)),
    ]  # fmt: skip
    return fit_hfa(draft.with_samples(s))


def _joint(name: str, ctype: str, *groups: tuple[int, str, dict[str, TargetRef]]) -> dict:
    return JointBehavior(
        name,
        ctype,
        tuple(JointGroup(g, b, tuple(sorted(bind.items()))) for g, b, bind in groups),
    ).to_dict()


def _squad(lib: Library) -> None:
    exc = {"target": hier(0, "0[*]")}
    none: dict[str, TargetRef] = {}
    stay, wander, approach = (0, "Stop", none), (2, "Wander", none), (1, "Approach", exc)
    lib.put(_joint("SquadSearch", "Squad", stay, approach, wander), kind="joint")
    lib.put(_joint("SquadRegroup", "Squad", stay, approach, (2, "Approach", exc)), kind="joint")
    lib.put(_switch_hfa("SquadControl", "Squad", _spot_far(2), "SquadSearch", "SquadRegroup"))


def _mining(lib: Library) -> None:
    leader = {"target": hier(1, "1[*]")}  # Support -> its Defense's infantry leader; leader ->
    lib.put(_joint("SupportRun", "Support",  # the Mining controller's excavator
                   (0, "Approach", leader), (1, "Approach", leader), (2, "Wander", {})),
            kind="joint")  # fmt: skip
    lib.put(_joint("DefenseRun", "Defense", (0, "SupportRun", {}), (1, "Approach", leader)),
            kind="joint")  # fmt: skip
    lib.put(_joint("MiningRun", "Mining", (0, "DefenseRun", {}), (1, "Stop", {})), kind="joint")
    exc = {"target": hier(0, "0[*:1[*]]")}  # Locating's Mining controllers' excavators
    lib.put(_joint("LocatingSearch", "Locating", (0, "MiningRun", {}), (1, "Wander", {})),
            kind="joint")  # fmt: skip
    lib.put(_joint("LocatingRegroup", "Locating", (0, "MiningRun", {}), (1, "Approach", exc)),
            kind="joint")  # fmt: skip
    lib.put(
        _switch_hfa(
            "LocatingControl", "Locating", _spot_far(1), "LocatingSearch", "LocatingRegroup"
        )
    )
    lib.put(_joint("MultiMineRun", "MultiMine", (0, "LocatingControl", {})), kind="joint")


def root_behavior_for(spec: HierarchySpec) -> str:
    """The demo library's top behavior for a hierarchy (what ``--root-behavior`` should be)."""
    return {"Squad": "SquadControl", "MultiMine": "MultiMineRun"}.get(spec.root, "")


def build_demo_library(spec: HierarchySpec, root: str | Path | None = None) -> Library:
    """The demo behaviors for ``spec`` (Squad or the mining hierarchy), saved under ``root``.

    Raises:
        ValueError: ``spec`` is neither hierarchy the demo knows.
    """
    lib = controller_library(root)
    lib.put(approach_hfa())
    if spec.root == "Squad":
        _squad(lib)
    elif spec.root == "MultiMine":
        _mining(lib)
    else:
        raise ValueError(
            f"the demo library knows the Squad and MultiMine hierarchies, not root {spec.root!r}"
        )
    return lib


def seed_library(directory: str | Path, spec: HierarchySpec) -> bool:
    """Fill ``directory`` with the demo library if it holds no behavior yet; True if seeded."""
    d = Path(directory)
    if d.exists() and any(p.suffix == ".json" for p in d.iterdir()):
        return False
    build_demo_library(spec, d)
    return True


def squad_spec() -> HierarchySpec:
    """:data:`SQUAD_SPEC` parsed."""
    return parse_spec(SQUAD_SPEC, source="squad")
