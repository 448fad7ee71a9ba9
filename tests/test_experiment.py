"""``swarm experiment fig5``: protocol, resumable parallel execution, statistics and outputs.

The runner is injected: ``standin_runner`` wraps ``sim_bridge.simulate.simulate`` with the
scripted random behavior (what the trained behaviors will replace) and adds the ore series from
a recording; ``fake_runner`` is a pure function of its arguments for the bookkeeping tests.
"""

from __future__ import annotations

import csv
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_cli import experiment as ex

# scipy, matplotlib and the full CLI are imported inside the tests that need them: spawned
# workers import this module to find the runners, and should not pay for them.

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def standin_runner(
    *,
    map_name: str,
    teams: int,
    behavior: str,
    steps: int,
    seed: int,
    sample_every: int = 100,
    library_dir: str | None = None,
) -> dict[str, Any]:
    """The real world with the random behavior, under the Table 1 allocation of ``behavior``."""
    from sim_bridge.mining.record import load_recording
    from sim_bridge.simulate import simulate

    with tempfile.TemporaryDirectory() as d:
        path = str(Path(d) / "run.npz")
        res = simulate(
            map_name=map_name,
            teams=teams,
            allocation="baseline" if behavior == "baseline" else "hierarchy",
            behavior="random",
            steps=steps,
            seed=seed,
            record=path,
            record_every=sample_every,
        )
        rec = load_recording(path)
    series = {"tick": rec.ticks.tolist(), "ore": rec.ore_team.sum(axis=1).tolist()}
    return {**res, "behavior": behavior, "series": series}


def fake_runner(
    *,
    map_name: str,
    teams: int,
    behavior: str,
    steps: int,
    seed: int,
    sample_every: int = 100,
    library_dir: str | None = None,
) -> dict[str, Any]:
    """Ore grows linearly at a rate set by the seed and the configuration."""
    rate = (seed % 97 + 1) * teams * (2.0 if behavior == "hierarchy" else 1.0) / 100.0
    ticks = list(range(0, steps + 1, sample_every))
    return {
        "ore": rate * steps,
        "ore_per_team": [rate * steps / teams] * teams,
        "losses": {},
        "series": {"tick": ticks, "ore": [rate * t for t in ticks]},
        "seconds": steps * 0.005,
    }


def crashing_runner(**kw: Any) -> dict[str, Any]:
    """Fails on run 1 of the baseline configurations."""
    if kw["behavior"] == "baseline" and kw["seed"] == ex.run_seed(0, 1):
        raise RuntimeError("simulated crash")
    return fake_runner(**kw)


class CountingRunner:
    """Counts calls (in-process execution, jobs=1)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, int]] = []

    def __call__(self, **kw: Any) -> dict[str, Any]:
        self.calls.append((f"{kw['map_name']}-{kw['teams']}-{kw['behavior']}", kw["seed"]))
        return fake_runner(**kw)


def _smoke(**kw: Any) -> ex.Protocol:
    return ex.build_protocol("smoke", maps=["small"], teams=[1], **kw)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


# ---- protocol ------------------------------------------------------------------------------
def test_full_protocol_is_the_papers_twelve_configurations() -> None:
    p = ex.build_protocol("paper")
    assert (p.runs, p.steps) == (50, 100_000)
    assert len(p.configs) == 12 and len(p.tasks()) == 600
    assert {c.key for c in p.configs} == {
        (m, t, b) for m in ("small", "large") for t in (1, 2, 4) for b in ("hierarchy", "baseline")
    }


def test_seeds_are_paired_across_configurations_and_differ_across_runs() -> None:
    tasks = ex.build_protocol("quick", seed=7).tasks()
    by_run: dict[int, set[int]] = {}
    for t in tasks:
        by_run.setdefault(t.run, set()).add(t.seed)
    assert all(len(s) == 1 for s in by_run.values())  # one world seed per run index
    assert len({next(iter(s)) for s in by_run.values()}) == len(by_run)
    assert ex.run_seed(7, 3) == ex.run_seed(7, 3) != ex.run_seed(8, 3)


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"maps": ["medium"]}, "medium"),
        ({"teams": [3]}, "3"),
        ({"behaviors": ["greedy"]}, "greedy"),
        ({"steps": 210}, "multiple"),
        ({"runs": 0}, ">= 1"),
        ({"seed": -1}, "seed"),
    ],
)
def test_invalid_protocols_are_rejected_by_name(kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ex.ExperimentError, match=needle):
        ex.build_protocol("smoke", **kw)
    with pytest.raises(ex.ExperimentError, match="tiny"):
        ex.build_protocol("tiny")


# ---- execution and outputs -----------------------------------------------------------------
def test_smoke_on_two_configurations_writes_every_output(tmp_path: Path) -> None:
    protocol = _smoke()
    report = ex.execute(protocol, tmp_path, jobs=2, runner=standin_runner, progress=None)
    assert (report.done, report.skipped, report.failures) == (4, 0, [])
    runs = ex.collect(protocol, tmp_path)
    written = ex.write_outputs(protocol, runs, tmp_path)
    names = {p.name for p in written}
    assert names == {"results.json", "results.csv", "series.csv", "table.md", "fig5.png"}
    assert ex.figure_title(protocol, 4) == "smoke: 2 runs x 200 steps"
    assert ex.figure_title(protocol, 3) == "smoke: 2 runs x 200 steps (3 of 4 runs finished)"
    assert not list(tmp_path.rglob("*.tmp"))  # atomic writes leave nothing behind

    results = json.loads((tmp_path / "results.json").read_text())
    assert results["protocol"]["steps"] == 200 and len(results["runs"]) == 4
    rows = _rows(tmp_path / "results.csv")
    assert len(rows) == 4
    assert list(rows[0]) == ["map", "teams", "behavior", "run", "seed", "ore", "seconds"]
    seeds = {(r["behavior"], r["run"]): r["seed"] for r in rows}
    assert seeds["hierarchy", "0"] == seeds["baseline", "0"] != seeds["hierarchy", "1"]
    for r in results["runs"]:  # the stand-in really ran the world: final ore ends the series
        assert r["series"]["tick"] == [0, 50, 100, 150, 200]
        assert r["series"]["ore"][-1] == pytest.approx(r["ore"])

    series = _rows(tmp_path / "series.csv")
    assert len(series) == 2 * 5  # 2 configurations x ticks 0..200 step 50
    assert {s["runs"] for s in series} == {"2"}
    for s in series:
        assert float(s["ci_low"]) <= float(s["mean"]) <= float(s["ci_high"])
    table = (tmp_path / "table.md").read_text()
    assert "hierarchy vs baseline, 1 team(s)" in table and "m = 1" in table
    assert (tmp_path / "fig5.png").read_bytes()[:8] == PNG_MAGIC


def test_rerun_skips_finished_runs(tmp_path: Path) -> None:
    first, second = CountingRunner(), CountingRunner()
    ex.execute(_smoke(runs=1), tmp_path, runner=first, progress=None)
    assert len(first.calls) == 2
    report = ex.execute(_smoke(runs=2), tmp_path, runner=second, progress=None)
    assert (report.skipped, report.done) == (2, 2)
    assert {seed for _, seed in second.calls} == {ex.run_seed(0, 1)}  # only run 1 was run
    third = CountingRunner()
    assert ex.execute(_smoke(runs=2), tmp_path, runner=third, progress=None).skipped == 4
    assert third.calls == []


def test_runs_of_another_protocol_in_the_directory_are_refused(tmp_path: Path) -> None:
    ex.execute(_smoke(runs=1), tmp_path, runner=fake_runner, progress=None)
    with pytest.raises(ex.ExperimentError, match="steps"):
        ex.execute(_smoke(runs=1, steps=100), tmp_path, runner=fake_runner, progress=None)


def _library_runner(digest: str):
    def run(**kw: Any) -> dict[str, Any]:
        return {**fake_runner(**kw), "library": digest}

    return run


def test_runs_made_with_another_library_are_refused(tmp_path: Path) -> None:
    from dataclasses import replace

    p = replace(_smoke(runs=1), library="a" * 64)
    ex.execute(p, tmp_path, runner=_library_runner("a" * 64), progress=None)
    assert ex.execute(p, tmp_path, runner=fake_runner, progress=None).skipped == 2
    with pytest.raises(ex.ExperimentError, match="library"):
        ex.execute(replace(p, library="b" * 64), tmp_path, runner=fake_runner, progress=None)


def test_runs_from_before_libraries_were_recorded_are_taken(tmp_path: Path) -> None:
    from dataclasses import replace

    ex.execute(_smoke(runs=1), tmp_path, runner=fake_runner, progress=None)  # no "library"
    p = replace(_smoke(runs=1), library="b" * 64)
    assert ex.execute(p, tmp_path, runner=fake_runner, progress=None).skipped == 2


def test_the_protocol_knows_its_librarys_digest() -> None:
    from swarm_cli.mining_batch import DEFAULT_LIBRARY, load_library

    p = ex.with_library_digest(_smoke())
    assert p.library == load_library(DEFAULT_LIBRARY).digest()
    assert all(t.library == p.library for t in p.tasks())
    scripted = ex.build_protocol("smoke", maps=["small"], teams=[1], behaviors=["random"])
    assert ex.with_library_digest(scripted).library is None


def test_a_crashing_run_is_reported_and_the_others_finish(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from swarm_cli.main import main

    argv = ["experiment", "fig5", "--profile", "smoke", "--maps", "small", "--teams", "1,2"]
    argv += ["--out", str(tmp_path), "--jobs", "1", "--runner", f"{__name__}:crashing_runner"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    for name in ("small-1-baseline", "small-2-baseline"):
        assert f"FAILED {name} run 1 seed {ex.run_seed(0, 1)}: RuntimeError: simulated crash" in err
    assert len(list((tmp_path / "runs").rglob("*.json"))) == 8 - 2
    assert len(_rows(tmp_path / "results.csv")) == 6  # outputs cover the finished runs
    # Resuming with a runner that works runs only the two failed ones.
    argv[-1] = f"{__name__}:fake_runner"
    assert main(argv) == 0
    assert "2 run(s) done, 6 skipped, 0 failed" in capsys.readouterr().out


def test_a_runner_breaking_the_series_contract_fails_its_runs(tmp_path: Path) -> None:
    def one_point(**kw: Any) -> dict[str, Any]:
        res = fake_runner(**kw)
        return {**res, "series": {"tick": [kw["steps"]], "ore": [res["ore"]]}}

    report = ex.execute(_smoke(runs=1), tmp_path, runner=one_point, progress=None)
    assert report.done == 0 and len(report.failures) == 2
    assert "series ticks are [200], want 0, 50, ..., 200" in report.failures[0].error
    assert not (tmp_path / "runs").exists()


def test_cli_rejects_a_bad_protocol(capsys: pytest.CaptureFixture[str]) -> None:
    from swarm_cli.main import main

    assert main(["experiment", "fig5", "--profile", "smoke", "--maps", "tiny"]) == 2
    assert "tiny" in capsys.readouterr().err
    assert main(["experiment", "fig5", "--profile", "smoke", "--runner", "no_such_mod:f"]) == 2
    assert "no_such_mod" in capsys.readouterr().err


def test_projection_from_finished_runs(tmp_path: Path) -> None:
    ex.execute(_smoke(runs=1), tmp_path, runner=fake_runner, progress=None)
    protocol = _smoke(runs=3)
    todo, done = ex.pending(protocol, tmp_path)
    assert (len(todo), done) == (4, 2)
    proj = ex.project_wall_time(protocol, todo, tmp_path, jobs=1, runner=fake_runner)
    assert proj is not None
    assert proj[0] == pytest.approx(4 * 200 * 0.005)  # fake runs report 5 ms per step
    assert "2 finished runs" in proj[1]


def test_projection_of_a_large_protocol_probes_the_heaviest_configuration(
    tmp_path: Path,
) -> None:
    protocol = ex.build_protocol("paper")
    proj = ex.project_wall_time(protocol, protocol.tasks(), tmp_path, jobs=2, runner=fake_runner)
    assert proj is not None and proj[0] > 0 and "probe of large-4-hierarchy" in proj[1]


def test_progress_line(tmp_path: Path) -> None:
    out = tmp_path / "progress.txt"
    with open(out, "w") as f:
        ex.execute(_smoke(), tmp_path / "r", runner=fake_runner, progress=f)
    lines = out.read_text().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("[" + "#" * 24 + "] 4/4 runs")
    assert "elapsed" in lines[0] and "ETA" in lines[0]


# ---- statistics ----------------------------------------------------------------------------

A = [12.0, 15.5, 9.0, 14.0, 11.5, 13.0]
B = [8.0, 9.5, 10.0, 7.0, 8.5]


def test_mean_ci_matches_scipy_t_interval() -> None:
    from scipy import stats

    from swarm_cli import experiment_stats as st

    ci = st.mean_ci(A)
    lo, hi = stats.t.interval(0.95, len(A) - 1, loc=np.mean(A), scale=stats.sem(A))
    assert (ci.mean, ci.n) == (pytest.approx(np.mean(A)), 6)
    assert (ci.low, ci.high) == (pytest.approx(lo), pytest.approx(hi))
    assert math.isnan(st.mean_ci([3.0]).low) and st.mean_ci([]).n == 0


def test_welch_matches_scipy() -> None:
    from scipy import stats

    from swarm_cli import experiment_stats as st

    t, p = st.welch_t_test(A, B)
    ref = stats.ttest_ind(A, B, equal_var=False)
    assert (t, p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))
    assert t > 0 and 0 < p < 0.05
    assert st.welch_t_test([2.0, 2.0], [2.0, 2.0]) == (0.0, 1.0)
    assert st.welch_t_test([3.0, 3.0], [2.0, 2.0]) == (math.inf, 0.0)
    assert all(math.isnan(x) for x in st.welch_t_test([1.0], B))


def test_bonferroni_over_the_six_pairs_and_the_extra_comparison() -> None:
    from swarm_cli import experiment_stats as st

    rng = np.random.default_rng(0)
    final = {
        (m, t, b): list(rng.normal(100 * t * (1.3 if b == "hierarchy" else 1.0), 20, size=8))
        for m in ("small", "large")
        for t in (1, 2, 4)
        for b in ("hierarchy", "baseline")
    }
    comps = st.comparisons(final)
    assert len(comps) == 7 and {c.m for c in comps} == {7}
    assert comps[-1].label == "2 hierarchy teams vs 4 baseline teams"
    assert (comps[-1].a, comps[-1].b) == (("large", 2, "hierarchy"), ("large", 4, "baseline"))
    for c in comps:
        assert c.p_adjusted == pytest.approx(min(1.0, 7 * c.p))
        assert c.significant == (c.p * 7 < st.ALPHA)
    assert len(st.comparisons(final, extra=False)) == 6
    assert st.bonferroni(0.004, 7) == pytest.approx(0.028)
    assert st.bonferroni(0.5, 7) == 1.0
    # Significant uncorrected, not after the correction: the correction decides.
    h, b = ("small", 1, "hierarchy"), ("small", 1, "baseline")
    raw = st.Comparison(
        map_name="small", label="x", a=h, b=b, mean_a=2.0, mean_b=1.0, n_a=5, n_b=5, t=3.0,
        p=0.004, p_adjusted=st.bonferroni(0.004, 7), m=7, alpha=st.ALPHA,
    )  # fmt: skip
    assert raw.p < st.ALPHA and not raw.significant
    table = st.comparisons_markdown(comps)
    assert "m = 7" in table and table.count("\n| ") == 8  # header + 7 rows
    with pytest.raises(ValueError, match="comparisons"):
        st.bonferroni(0.1, 0)


def test_series_summary_requires_common_ticks() -> None:
    from scipy import stats

    from swarm_cli import experiment_stats as st

    s = st.series_summary([[0, 10], [0, 10]], [[0.0, 2.0], [0.0, 4.0]])
    assert s.mean.tolist() == [0.0, 3.0] and s.n == 2
    half = stats.t.ppf(0.975, 1) * np.std([2.0, 4.0], ddof=1) / math.sqrt(2)
    assert s.high[1] == pytest.approx(3.0 + half)
    with pytest.raises(ValueError, match="other ticks"):
        st.series_summary([[0, 10], [0, 20]], [[0.0, 1.0], [0.0, 1.0]])


def test_plot_is_a_valid_png(tmp_path: Path) -> None:

    import matplotlib.image

    from swarm_cli import experiment_stats as st
    from swarm_cli.experiment_plot import plot_fig5

    ore = [[0.0, 1.0, 2.0], [0.0, 2.0, 3.0], [0.0, 1.5, 4.0]]
    summaries = {
        (m, t, b): st.series_summary([[0, 50, 100]] * 3, [[t * y for y in r] for r in ore])
        for m in ("small", "large")
        for t in (1, 2, 4)
        for b in ("hierarchy", "baseline")
    }
    path = plot_fig5(summaries, tmp_path / "fig5.png")
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[1] > img.shape[0]  # two panels side by side
