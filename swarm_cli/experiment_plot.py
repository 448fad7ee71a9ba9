"""Figure 5 of the paper: mean ore over time per configuration, one panel per map.

Hierarchy lines are dashed and baseline lines dotted (as in the paper); the team count is the
colour. Bands are pointwise 95% t confidence intervals. Uses matplotlib's object API on an Agg
canvas, so nothing global (pyplot state, a display) is touched.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from swarm_cli.experiment_stats import ConfigKey, SeriesSummary, config_order

__all__ = ["LINESTYLES", "plot_fig5"]

LINESTYLES: dict[str, str] = {"hierarchy": "--", "baseline": ":", "random": "-."}
"""Line style per behavior; the paper draws hierarchy dashed and baseline dotted."""

_TEAM_COLORS = {1: "tab:blue", 2: "tab:orange", 4: "tab:green"}
_MAP_TITLES = {"small": "small (580 x 580)", "large": "large (1080 x 1080)"}


def plot_fig5(
    summaries: Mapping[ConfigKey, SeriesSummary],
    path: str | Path,
    *,
    maps: Sequence[str] = ("small", "large"),
    title: str | None = None,
) -> Path:
    """Draw one panel per map in ``maps`` (in that order) and write a PNG to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    maps = [m for m in maps if any(k[0] == m for k in summaries)] or list(maps)
    fig = Figure(figsize=(5.5 * len(maps), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(maps), squeeze=False)[0]
    for ax, map_name in zip(axes, maps):
        keys = sorted((k for k in summaries if k[0] == map_name), key=config_order)
        for key in keys:
            s = summaries[key]
            _, teams, behavior = key
            color = _TEAM_COLORS.get(teams, "tab:gray")
            ax.plot(
                s.tick,
                s.mean,
                linestyle=LINESTYLES.get(behavior, "-"),
                color=color,
                linewidth=1.8,
                label=f"{behavior} {teams} team{'s' if teams > 1 else ''} (n={s.n})",
            )
            if s.n >= 2:
                ax.fill_between(s.tick, s.low, s.high, color=color, alpha=0.15, linewidth=0)
                for bound in (s.low, s.high):
                    ax.plot(s.tick, bound, color="0.6", linewidth=0.5)
        ax.set_title(_MAP_TITLES.get(map_name, map_name))
        ax.set_xlabel("step")
        ax.set_ylabel("ore mined (all teams)")
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        if keys:
            ax.set_xlim(0, max(float(np.max(summaries[k].tick)) for k in keys) or 1)
            ax.legend(fontsize="small", loc="upper left")
        else:
            ax.text(0.5, 0.5, "no runs", ha="center", va="center", transform=ax.transAxes)
    if title:
        fig.suptitle(title)
    out = Path(path)
    fig.savefig(out, format="png", dpi=120)
    return out
