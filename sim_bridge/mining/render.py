"""Pictures of recorded mining worlds (matplotlib, Agg backend): one PNG frame or a GIF."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never open a window

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from sim_bridge.mining.record import Recording
from swarm_agent.domains.mining_types import ObjType

__all__ = ["draw_frame", "save_gif", "save_png"]

# Marker per mining type; teams get colors, archers are red crosses.
_MARKERS = {
    ObjType.INFANTRY: ("^", 26),
    ObjType.SHIELD: ("s", 22),
    ObjType.EXCAVATOR: ("P", 70),
    ObjType.SPOTTER: ("o", 22),
    ObjType.SEEKER: ("D", 20),
}
_TEAM_COLORS = ("tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:cyan", "tab:olive")


def draw_frame(rec: Recording, i: int, ax: Axes, *, vision: bool = False) -> None:
    """Draw frame i of a recording on ax (clears it first)."""
    cfg = rec.header["config"]
    size = float(cfg["map_size"])
    ax.clear()
    ax.set_xlim(0, size)
    ax.set_ylim(0, size)
    ax.set_aspect("equal")
    ax.set_facecolor("#f4f1ea")
    ax.tick_params(labelsize=7)

    ax.scatter(rec.spawn[:, 0], rec.spawn[:, 1], marker="x", s=18, c="0.55", lw=0.8, zorder=1)
    ore = rec.dep_ore[i]
    full = float(cfg["deposit_ore"])
    dep_size = 30.0 + 250.0 * np.clip(ore / full, 0.0, 1.0)
    edge = ["red" if m else "saddlebrown" for m in rec.dep_mined[i]]
    dep = rec.dep_pos[i]
    ax.scatter(dep[:, 0], dep[:, 1], s=dep_size, c="gold", edgecolors=edge, lw=1.2, zorder=2)

    pos, kind, team = rec.pos[i], rec.type, rec.team
    disabled = rec.disabled[i]
    if vision:
        ranges = np.array([s["vision_range"] for s in cfg["specs"]])
        rows = np.flatnonzero((kind != ObjType.ARCHER) & ~disabled)
        patches = [Circle(tuple(pos[r]), ranges[kind[r]]) for r in rows]
        rings = [_TEAM_COLORS[team[r] % len(_TEAM_COLORS)] for r in rows]
        ax.add_collection(
            PatchCollection(patches, facecolors="none", edgecolors=rings, lw=0.4, alpha=0.35)
        )
    arch = kind == ObjType.ARCHER
    ax.scatter(pos[arch, 0], pos[arch, 1], marker="x", s=10, c="crimson", lw=0.7, zorder=3)
    for code, (marker, msize) in _MARKERS.items():
        rows = np.flatnonzero((kind == code) & ~arch)
        if len(rows) == 0:
            continue
        colors = np.array([_TEAM_COLORS[t % len(_TEAM_COLORS)] for t in team[rows]], dtype=object)
        colors[disabled[rows]] = "0.6"
        ax.scatter(
            pos[rows, 0],
            pos[rows, 1],
            marker=marker,
            s=msize,
            c=list(colors),
            edgecolors="k",
            lw=0.4,
            zorder=4,
        )
    total = float(rec.ore_team[i].sum())
    ax.set_title(f"tick {int(rec.ticks[i])}   ore {total:.0f}", fontsize=9)


def _legend(fig: plt.Figure) -> None:
    handles = [
        Line2D([], [], ls="", marker=m, color="0.3", label=ObjType(c).name.lower())
        for c, (m, _) in _MARKERS.items()
    ]
    handles += [
        Line2D([], [], ls="", marker="x", color="crimson", label="archer"),
        Line2D([], [], ls="", marker="o", mfc="gold", mec="saddlebrown", label="ore"),
        Line2D([], [], ls="", marker="x", color="0.55", label="spawn"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)


def _figure() -> tuple[plt.Figure, Axes]:
    fig, ax = plt.subplots(figsize=(6, 6.6), dpi=110)
    fig.subplots_adjust(left=0.08, right=0.97, top=0.94, bottom=0.13)
    _legend(fig)
    return fig, ax


def save_png(
    rec: Recording, out: str | Path, *, tick: int | None = None, vision: bool = False
) -> int:
    """Write the frame at ``tick`` (last at or before; None = last) as a PNG; returns its tick."""
    i = rec.frame_at(tick)
    fig, ax = _figure()
    try:
        draw_frame(rec, i, ax, vision=vision)
        fig.savefig(Path(out))
    finally:
        plt.close(fig)
    return int(rec.ticks[i])


def save_gif(rec: Recording, out: str | Path, *, vision: bool = False, fps: int = 10) -> int:
    """Write every frame as an animated GIF; returns the number of frames."""
    fig, ax = _figure()
    try:
        anim = FuncAnimation(
            fig, lambda i: draw_frame(rec, i, ax, vision=vision), frames=rec.n_frames
        )
        anim.save(str(out), writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return rec.n_frames
