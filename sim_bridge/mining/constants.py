"""Every constant of the mining world, in one frozen dataclass with its source.

Values the paper gives (§5 "The Mining Scenario", §7 "Experiments") are marked "paper"; the
paper leaves most numbers open, and those we chose are marked "ours" with the reason. The
same table, in prose, is docs/mining.md ("The simulated mining world").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from swarm_agent.domains.mining_types import ObjType

__all__ = ["AgentSpec", "MiningConfig", "default_specs"]


@dataclass(frozen=True, slots=True)
class AgentSpec:
    """Attributes of one agent type (paper §5: types are attribute sets)."""

    max_health: float
    """Health at start and after recovery / respawn."""
    max_speed: float
    """Velocity clamp, units per tick."""
    vision_range: float
    """Radius of perception, units."""
    fov_deg: float
    """Field of view centred on the heading, degrees (360 = all around)."""
    attack_damage: float = 0.0
    """Health removed by one hit (0 = cannot attack)."""
    attack_range: float = 0.0
    """Largest attacker-target distance for an attack."""
    attack_accuracy: float = 0.0
    """Probability that an attack hits (unless spotted, see MiningConfig.spotted_accuracy)."""
    attack_cooldown: int = 0
    """Ticks between two attacks of one agent."""
    attackable: bool = True
    """Whether attacks may target this type (paper §5: shields and spotters are not)."""
    can_shield: bool = False
    """Whether Action.SHIELD does anything for this type."""
    can_attach: bool = False
    """Whether Action.ATTACH works (excavators to mine, seekers to mark)."""
    can_mine: bool = False
    """Whether Action.MINE extracts ore."""
    disable_ticks: int = 300
    """Ticks spent disabled at zero health (archers respawn instead, see below)."""


def default_specs() -> tuple[AgentSpec, ...]:
    """The per-type attributes, indexed by ObjType code (INFANTRY .. ARCHER)."""
    infantry = AgentSpec(
        max_health=100.0,  # ours: unit scale; only ratios to damage matter
        max_speed=1.0,  # ours: crossing the small map takes ~580 ticks of 100,000
        vision_range=150.0,  # ours: §6/§7 behaviors react "within 150 units", so they must see 150
        fov_deg=180.0,  # ours: forward half-plane; spotters get 360 (paper §5)
        attack_damage=10.0,  # ours: 10 hits to disable a 100-health agent
        attack_range=40.0,  # ours: well inside vision so a target is seen before it is hit
        attack_accuracy=0.5,  # ours: leaves room for the spotter's 100% (paper §5)
        attack_cooldown=10,  # ours: one attack per 10 ticks keeps fights ~100 ticks long
    )
    shield = AgentSpec(
        max_health=100.0,  # ours: as infantry
        max_speed=1.0,  # ours: must keep up with the agent it shields
        vision_range=150.0,  # ours: as infantry
        fov_deg=180.0,  # ours: as infantry
        attackable=False,  # paper §5: shields are not attackable
        can_shield=True,  # paper §5
    )
    excavator = AgentSpec(
        max_health=300.0,  # paper §5 "a greater amount of health"; ours: 3x
        max_speed=0.75,  # ours: heavy machine, slower than its escort so formations can hold
        vision_range=150.0,  # ours: as infantry (baseline reacts to seekers within 150, §7)
        fov_deg=180.0,  # ours: as infantry
        can_attach=True,  # paper §5: mines when attached
        can_mine=True,
        disable_ticks=1000,  # paper §5: mining resumes after 1000 time units
    )
    spotter = AgentSpec(
        max_health=100.0,  # ours: as infantry
        max_speed=1.0,  # ours: as infantry
        vision_range=250.0,  # paper §5 "increased visual range"; ours: 250 (vs 150)
        fov_deg=360.0,  # paper §5
        attackable=False,  # paper §5
    )
    seeker = AgentSpec(
        max_health=100.0,  # ours: as infantry
        max_speed=1.0,  # ours: as infantry
        vision_range=250.0,  # paper §7: performs the spotter's ore seeking; ours: same vision
        fov_deg=360.0,  # ours: as spotter
        can_attach=True,  # paper §7: attaches to a deposit to mark it
    )
    archer = dataclasses.replace(
        infantry,  # paper §5: "similar settings to the Infantry agent"
        disable_ticks=0,  # paper §5: reappears at a spawn point at once instead
    )
    specs = {
        ObjType.INFANTRY: infantry,
        ObjType.SHIELD: shield,
        ObjType.EXCAVATOR: excavator,
        ObjType.SPOTTER: spotter,
        ObjType.SEEKER: seeker,
        ObjType.ARCHER: archer,
    }
    return tuple(specs[ObjType(code)] for code in range(len(specs)))


@dataclass(frozen=True, slots=True)
class MiningConfig:
    """The scenario: map, deposits, archers and rules. Use :meth:`small` or :meth:`large`."""

    map_size: float = 580.0
    """Side of the square map, units (paper §7: 580 or 1080)."""
    n_archers: int = 160
    """Adversaries (paper §7: 160 small, 555 large, equal density)."""
    n_deposits: int = 12
    """Ore deposits on the map at any time (paper §7)."""
    n_spawn_points: int = 18
    """Archer respawn points, drawn on grid locations at start (paper §7)."""
    team_square: float = 50.0
    """Side of the random square each mining team starts in (paper §7)."""
    grid_spacing: float = 40.0
    """Spacing of the grid locations for deposits and spawn points (ours: paper gives none;
    40 gives 14 x 14 locations on the small map, 27 x 27 on the large)."""
    deposit_ore: float = 500.0
    """Ore in a fresh deposit (ours: paper says finite; 500 ticks of one excavator)."""
    mine_rate: float = 1.0
    """Ore one excavator extracts per tick of Action.MINE (ours: unit rate)."""
    attach_reach: float = 12.0
    """Largest agent-deposit distance to attach or stay attached (ours: a few body radii)."""
    body_radius: float = 2.0
    """Radius of every robot's collision circle (ours: small against the 40-unit grid)."""
    shield_radius: float = 15.0
    """A shield protects its Action.SHIELD target only while within this distance (ours)."""
    splash_radius: float = 12.0
    """Shields and spotters this close to an attacked agent take splash damage (ours,
    paper §5: they "may be damaged while other agents are being attacked")."""
    splash_fraction: float = 0.2
    """Fraction of a hit's damage each such shield/spotter takes (ours)."""
    spotter_assoc_radius: float = 60.0
    """An infantry is associated with a spotter of its team within this distance (ours)."""
    spotted_accuracy: float = 1.0
    """Hit probability of an associated infantry on a spotted target (paper §5: 100%)."""
    rebuild_every: int = 500
    """The physics space is rebuilt from plain state every this many ticks; snapshots replay
    from the last rebuild (ours: contact caches and bodies' hidden bias velocities make a
    rebuilt space differ bit-wise from a continued one, so both paths rebuild at the same
    ticks; 500 keeps the ~12 ms rebuild near 25 µs a tick and the replay log under ~10 MB)."""
    specs: tuple[AgentSpec, ...] = dataclasses.field(default_factory=default_specs)
    """Per-type attributes indexed by ObjType code (see :func:`default_specs`)."""

    @classmethod
    def small(cls) -> MiningConfig:
        """The 580 x 580 map with 160 archers (paper §7)."""
        return cls(map_size=580.0, n_archers=160)

    @classmethod
    def large(cls) -> MiningConfig:
        """The 1080 x 1080 map with 555 archers (paper §7)."""
        return cls(map_size=1080.0, n_archers=555)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON / snapshot)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MiningConfig:
        """Inverse of :meth:`to_dict`; unknown keys are rejected by name."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown MiningConfig keys: {', '.join(unknown)}")
        kw = dict(d)
        if "specs" in kw:
            kw["specs"] = tuple(AgentSpec(**s) for s in kw["specs"])
        return cls(**kw)
