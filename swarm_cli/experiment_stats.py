"""Statistics of the Figure 5 protocol: t confidence intervals, Welch t-tests, Bonferroni, tables.

Configurations are keyed by ``(map, teams, behavior)`` tuples so this module knows nothing of how
runs were produced. Everything here is a pure function of the numbers it is given.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "ALPHA",
    "Comparison",
    "ConfigKey",
    "Interval",
    "SeriesSummary",
    "bonferroni",
    "comparisons",
    "comparisons_markdown",
    "config_order",
    "final_table_markdown",
    "group_runs",
    "mean_ci",
    "report_markdown",
    "series_summary",
    "welch_t_test",
    "write_results_csv",
    "write_series_csv",
]

ConfigKey = tuple[str, int, str]
"""``(map, teams, behavior)``."""

ALPHA = 0.01
"""Family-wise significance level of the paper's tests (two-tailed, Bonferroni-corrected)."""


@dataclass(frozen=True, slots=True)
class Interval:
    """Sample mean with a two-sided t confidence interval (nan bounds when n < 2)."""

    mean: float
    low: float
    high: float
    n: int


def mean_ci(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> Interval:
    """Mean and t-distribution confidence interval of ``values`` (sample standard deviation)."""
    x = np.asarray(values, dtype=np.float64)
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, 1)
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Two-tailed Welch t-test (``scipy.stats.ttest_ind(equal_var=False)``): ``(t, p)``.

    Degenerate samples get their limits instead of scipy's warning and nan: fewer than two values
    in either sample give ``(nan, nan)``; two constant samples give ``p = 1`` when equal and
    ``p = 0`` when not (the limit of a vanishing variance).
    """
    xa, xb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if xa.size < 2 or xb.size < 2:
        return math.nan, math.nan
    if xa.var() == 0 and xb.var() == 0:
        diff = float(xa[0] - xb[0])
        if diff == 0:
            return 0.0, 1.0
        return math.copysign(math.inf, diff), 0.0
    res = stats.ttest_ind(xa, xb, equal_var=False)
    return float(res.statistic), float(res.pvalue)


def bonferroni(p: float, m: int) -> float:
    """Bonferroni-adjusted p-value for one of ``m`` tests: ``min(1, p * m)``."""
    if m < 1:
        raise ValueError(f"number of comparisons must be >= 1, got {m}")
    return p if math.isnan(p) else min(1.0, p * m)


@dataclass(frozen=True, slots=True)
class Comparison:
    """One two-tailed test of final ore, A against B, with its Bonferroni-adjusted p-value."""

    map_name: str
    label: str
    a: ConfigKey
    b: ConfigKey
    mean_a: float
    mean_b: float
    n_a: int
    n_b: int
    t: float
    p: float
    p_adjusted: float
    m: int
    alpha: float

    @property
    def significant(self) -> bool:
        """Adjusted p below alpha (nan p is never significant)."""
        return self.p_adjusted < self.alpha


def comparisons(
    final: Mapping[ConfigKey, Sequence[float]], *, alpha: float = ALPHA, extra: bool = True
) -> list[Comparison]:
    """The paper's tests on final ore.

    One hierarchy-vs-baseline test per map x teams present in ``final`` (6 in the full protocol),
    plus, if ``extra`` and both configurations exist, the text's claim "2 hierarchy teams beat 4
    baseline teams on the large map". The extra test is a test performed on the same data, so it
    counts in the Bonferroni family: ``m`` = 7 in the full protocol.
    """
    pairs: list[tuple[str, str, ConfigKey, ConfigKey]] = []
    for map_name, teams in sorted({(k[0], k[1]) for k in final}, key=_map_teams_order):
        h, b = (map_name, teams, "hierarchy"), (map_name, teams, "baseline")
        if h in final and b in final:
            pairs.append((map_name, f"hierarchy vs baseline, {teams} team(s)", h, b))
    h2, b4 = ("large", 2, "hierarchy"), ("large", 4, "baseline")
    if extra and h2 in final and b4 in final:
        pairs.append(("large", "2 hierarchy teams vs 4 baseline teams", h2, b4))
    m = len(pairs)
    out = []
    for map_name, label, a, b in pairs:
        t, p = welch_t_test(final[a], final[b])
        out.append(
            Comparison(
                map_name=map_name,
                label=label,
                a=a,
                b=b,
                mean_a=float(np.mean(final[a])),
                mean_b=float(np.mean(final[b])),
                n_a=len(final[a]),
                n_b=len(final[b]),
                t=t,
                p=p,
                p_adjusted=bonferroni(p, m),
                m=m,
                alpha=alpha,
            )
        )
    return out


@dataclass(frozen=True, slots=True)
class SeriesSummary:
    """Mean ore over time of one configuration with a pointwise 95% t interval."""

    tick: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: int


def series_summary(
    ticks: Sequence[Sequence[int]], ore: Sequence[Sequence[float]], confidence: float = 0.95
) -> SeriesSummary:
    """Pointwise mean and t interval of runs sampled at the same ticks.

    Raises:
        ValueError: runs sampled at different ticks, or a series whose lengths disagree.
    """
    if not ticks:
        raise ValueError("no runs to summarize")
    t0 = np.asarray(ticks[0], dtype=np.int64)
    for i, (t, samples) in enumerate(zip(ticks, ore)):
        if len(t) != len(samples):
            raise ValueError(f"run {i}: {len(t)} ticks but {len(samples)} ore samples")
        if not np.array_equal(np.asarray(t, dtype=np.int64), t0):
            raise ValueError(f"run {i} is sampled at other ticks than run 0")
    y = np.asarray(ore, dtype=np.float64).reshape(len(ore), len(t0))
    n = y.shape[0]
    mean = y.mean(axis=0)
    if n < 2:
        nan = np.full_like(mean, np.nan)
        return SeriesSummary(t0, mean, nan, nan.copy(), n)
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * y.std(axis=0, ddof=1) / math.sqrt(n)
    return SeriesSummary(t0, mean, mean - half, mean + half, n)


def _map_teams_order(k: tuple[str, int]) -> tuple[int, str, int]:
    # small before large (the paper's order), unknown maps after, alphabetically.
    rank = {"small": 0, "large": 1}.get(k[0], 2)
    return rank, k[0], k[1]


def config_order(k: ConfigKey) -> tuple[int, str, int, int, str]:
    """Sort key: map (small, large), teams, behavior (hierarchy, baseline, others)."""
    b = {"hierarchy": 0, "baseline": 1}.get(k[2], 2)
    return (*_map_teams_order((k[0], k[1])), b, k[2])


def _fmt(x: float, digits: int = 1) -> str:
    return "n/a" if math.isnan(x) else f"{x:.{digits}f}"


def _fmt_p(p: float) -> str:
    if math.isnan(p):
        return "n/a"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.4f}"


def final_table_markdown(final: Mapping[ConfigKey, Sequence[float]]) -> str:
    """Markdown table: mean final ore, 95% t interval and ore per team, per configuration."""
    lines = [
        "| map | teams | behavior | runs | mean ore | 95% CI | ore per team |",
        "|---|---:|---|---:|---:|---|---:|",
    ]
    for key in sorted(final, key=config_order):
        ci = mean_ci(final[key])
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {ci.n} | {_fmt(ci.mean)} | "
            f"[{_fmt(ci.low)}, {_fmt(ci.high)}] | {_fmt(ci.mean / key[1])} |"
        )
    return "\n".join(lines)


def comparisons_markdown(comps: Sequence[Comparison]) -> str:
    """Markdown table of the tests, with raw and Bonferroni-adjusted p-values."""
    if not comps:
        return "_No comparisons: hierarchy and baseline runs of one map x teams are both needed._"
    m, alpha = comps[0].m, comps[0].alpha
    lines = [
        f"Two-tailed Welch t-tests on final ore, Bonferroni-corrected over m = {m} tests, "
        f"significant when p x m < {alpha} (equivalently p < {alpha / m:.2g}).",
        "",
        "| map | comparison | mean A | mean B | t | p | p x m | significant |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for c in comps:
        verdict = "yes" if c.significant else "no"
        if c.significant:
            verdict += " (A > B)" if c.mean_a > c.mean_b else " (A < B)"
        lines.append(
            f"| {c.map_name} | {c.label} | {_fmt(c.mean_a)} | {_fmt(c.mean_b)} | "
            f"{_fmt(c.t, 2)} | {_fmt_p(c.p)} | {_fmt_p(c.p_adjusted)} | {verdict} |"
        )
    return "\n".join(lines)


def report_markdown(title: str, intro: str, final: Mapping[ConfigKey, Sequence[float]]) -> str:
    """The whole table.md: final-ore table, then the corrected tests."""
    return "\n".join(
        [
            f"# {title}",
            "",
            intro,
            "",
            "## Ore at the last step (mean, 95% t confidence interval)",
            "",
            final_table_markdown(final),
            "",
            "## Hierarchy vs baseline",
            "",
            comparisons_markdown(comparisons(final)),
            "",
            "The extra test (2 hierarchy teams vs 4 baseline teams, large map) checks the "
            "paper's claim in its text; it is counted in the Bonferroni family (m includes it).",
            "",
        ]
    )


def _key(r: Mapping[str, Any]) -> ConfigKey:
    return str(r["map"]), int(r["teams"]), str(r["behavior"])


def group_runs(
    runs: Sequence[Mapping[str, Any]],
) -> tuple[dict[ConfigKey, list[float]], dict[ConfigKey, SeriesSummary]]:
    """Final ore per configuration and the summarised ore series per configuration."""
    final: dict[ConfigKey, list[float]] = {}
    series: dict[ConfigKey, tuple[list[Any], list[Any]]] = {}
    for r in runs:
        k = _key(r)
        final.setdefault(k, []).append(float(r["ore"]))
        ticks, ore = series.setdefault(k, ([], []))
        ticks.append(r["series"]["tick"])
        ore.append(r["series"]["ore"])
    return final, {k: series_summary(*v) for k, v in series.items()}


RESULTS_COLUMNS = ("map", "teams", "behavior", "run", "seed", "ore", "seconds")


def write_results_csv(path: str | Path, runs: Sequence[Mapping[str, Any]]) -> None:
    """One row per run: map, teams, behavior, run, seed, ore, seconds."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(RESULTS_COLUMNS)
        w.writerows([r[c] for c in RESULTS_COLUMNS] for r in runs)


def write_series_csv(path: str | Path, summaries: Mapping[ConfigKey, SeriesSummary]) -> None:
    """Mean and 95% interval of ore per sample tick per configuration."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["map", "teams", "behavior", "tick", "runs", "mean", "ci_low", "ci_high"])
        for k in sorted(summaries, key=config_order):
            s = summaries[k]
            for i in range(len(s.tick)):
                stats_ = (f"{float(a[i]):.6g}" for a in (s.mean, s.low, s.high))
                w.writerow([*k, int(s.tick[i]), s.n, *stats_])
