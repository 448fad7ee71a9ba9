"""Demonstrations as regression tests (``swarm demos check``).

Two checks per behavior of a library:

* **refit**: learning the behavior again from its stored samples gives exactly the stored
  models (a change to the learner, or to how a document is read, shows up here);
* **agreement**: each kept episode's recorded decisions, replayed through the newest learned
  behavior. A decision is the trainer's ``switch`` (the behavior should go where the trainer
  went), a ``keep``, or a tick of the feature stream where the trainer held the state (it
  should stay; Start, flag states and the tick just before a switch excepted: Start is
  transient by design, flags have no model, and a person reacts a tick late). A decision counts
  as reproduced with the probability the learned behavior gives the trainer's choice (the
  engine draws the next state from that leaf), so a leaf torn 50/50 between two demonstrated
  answers reproduces half of each. ``agreement`` is the smaller of the switch share and the
  stay share, so neither a behavior that never moves nor one that always moves passes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm_agent.episodes import Episode, load_episodes
from swarm_agent.hfa import HFA
from swarm_agent.learning.model import Model, model_from_arrays
from swarm_agent.library import Library, LibraryEntry
from swarm_agent.training import fit_hfa
from swarm_agent.wire.codec import canonical_hash

__all__ = [
    "AgreementResult",
    "BehaviorReport",
    "RefitResult",
    "agreement",
    "check_library",
    "refit_check",
]


@dataclass(frozen=True, slots=True)
class RefitResult:
    """Whether refitting one behavior from its samples gives its stored models."""

    ok: bool
    samples: int
    detail: str = ""  # which states' models differ


def refit_check(entry: LibraryEntry) -> RefitResult:
    """Refit ``entry`` (an ``hfa`` document) from its samples and compare model by model."""
    hfa = HFA.from_dict(entry.doc)
    refit = fit_hfa(replace(hfa, models=())).to_dict()["models"]
    stored = list(entry.doc.get("models", []))
    stored += [None] * (len(refit) - len(stored))

    def same(a: Any, b: Any) -> bool:
        return (a is None and b is None) or (
            a is not None and b is not None and canonical_hash(a) == canonical_hash(b)
        )

    bad = [hfa.states[i].name for i, (a, b) in enumerate(zip(refit, stored)) if not same(a, b)]
    detail = f"models differ in state(s) {', '.join(bad)}" if bad else ""
    return RefitResult(not bad, len(hfa.samples), detail)


@dataclass
class AgreementResult:
    """Trainer decisions reproduced by the learned behavior, over some episodes."""

    episodes: int = 0
    switches: int = 0
    switches_ok: float = 0.0  # expected number reproduced (sum of the trainer's choice's p)
    stays: int = 0
    stays_ok: float = 0.0
    skipped: list[str] = field(default_factory=list)  # episodes that could not be replayed
    misses: list[dict[str, Any]] = field(default_factory=list)  # the first few disagreements

    @property
    def switch_share(self) -> float | None:
        """Share of switches reproduced (None: no switch recorded)."""
        return self.switches_ok / self.switches if self.switches else None

    @property
    def stay_share(self) -> float | None:
        """Share of stays reproduced (None: none recorded)."""
        return self.stays_ok / self.stays if self.stays else None

    @property
    def agreement(self) -> float | None:
        """The smaller share (None: no decision at all)."""
        shares = [s for s in (self.switch_share, self.stay_share) if s is not None]
        return min(shares) if shares else None


class _Decider:
    """The learned behavior's next-state distribution, from one state with features x."""

    def __init__(self, hfa: HFA) -> None:
        self.hfa = hfa
        self.models: list[Model | None] = [None] * len(hfa.states)
        for i, m in enumerate(hfa.models):
            if m is not None:
                self.models[i] = model_from_arrays(m)

    def proba(self, state: int, x: Sequence[float]) -> np.ndarray:
        model = self.models[state]
        out = np.zeros(len(self.hfa.states))
        if model is None:
            out[state] = 1.0  # no samples in this state: it stays
            return out
        v = np.nan_to_num(np.array([x], dtype=np.float64), nan=0.0, posinf=1e6, neginf=-1e6)
        p = np.asarray(model.predict_proba(v)[0], dtype=np.float64)
        total = float(p.sum())
        out[: len(p)] = p / total if total > 0 else p
        return out


def agreement(hfa: HFA, episodes: Sequence[Episode], *, keep_misses: int = 10) -> AgreementResult:
    """Replay ``episodes`` through ``hfa`` (see the module docstring for what counts)."""
    out = AgreementResult()
    decide = _Decider(hfa)
    names = [s.name for s in hfa.states]
    flag = [s.is_flag for s in hfa.states]
    labels = [f.label for f in hfa.features]

    def check(kind: str, i: int, want: int, x: Sequence[float], ts: float) -> None:
        p = decide.proba(i, x)
        ok = float(p[want])
        if kind == "switch":
            out.switches += 1
            out.switches_ok += ok
        else:
            out.stays += 1
            out.stays_ok += ok
        if ok < 0.5 and len(out.misses) < keep_misses:  # the behavior mostly does otherwise
            got = int(np.argmax(p))
            out.misses.append(
                {
                    "kind": kind,
                    "ts": ts,
                    "state": names[i],
                    "want": names[want],
                    "got": names[got],
                    "p": round(ok, 4),
                    "x": list(x),
                }
            )

    for ep in episodes:
        if ep.states != names or ep.features != labels:
            out.skipped.append(f"{ep.session}: states or features differ from {hfa.name}")
            continue
        out.episodes += 1
        for op in ep.decisions():
            i = names.index(op["state"])
            if flag[i]:
                continue  # a flag state has no model: leaving it is not learned
            want = names.index(op["next"]) if op["op"] == "switch" else i
            check("switch" if want != i else "stay", i, want, op["x"], op["ts"])
        switch_ts = sorted(op["ts"] for op in ep.ops if op["op"] == "switch")
        rows = ep.stream
        for k, row in enumerate(rows):
            i = names.index(row["state"])
            if i == 0 or flag[i]:
                continue
            nxt = rows[k + 1]["ts"] if k + 1 < len(rows) else float("inf")
            j = int(np.searchsorted(switch_ts, row["ts"], side="left"))
            if j < len(switch_ts) and row["ts"] <= switch_ts[j] < nxt:
                continue  # the last tick before the trainer pressed: reaction time
            check("stay", i, i, row["x"], row["ts"])
    return out


@dataclass
class BehaviorReport:
    """One row of the ``swarm demos check`` table."""

    behavior: str
    version: int
    refit: RefitResult
    agreement: AgreementResult
    passed: bool = True

    def to_dict(self) -> dict[str, Any]:
        """What ``--json`` prints for this behavior."""
        a = self.agreement
        return {
            "behavior": self.behavior,
            "version": self.version,
            "passed": self.passed,
            "refit_ok": self.refit.ok,
            "samples": self.refit.samples,
            "refit_detail": self.refit.detail,
            "episodes": a.episodes,
            "switches": a.switches,
            "switches_ok": a.switches_ok,
            "stays": a.stays,
            "stays_ok": a.stays_ok,
            "agreement": a.agreement,
            "skipped": a.skipped,
            "misses": a.misses,
        }


def check_library(
    root: str | Path, *, behavior: str | None = None, min_agreement: float = 0.95
) -> list[BehaviorReport]:
    """Both checks on every ``hfa`` behavior of the library folder ``root`` (or one).

    Raises LookupError for an unknown ``behavior`` and EpisodeError for an unreadable episode.
    """
    lib = Library(root, validators={"joint": lambda doc: doc})
    entries = [e for e in lib.entries() if e.kind == "hfa"]
    if behavior is not None:
        entries = [e for e in entries if e.name == behavior]
        if not entries:
            raise LookupError(f"no hfa behavior {behavior!r} in {root} (have {lib.names()[:8]})")
    reports = []
    for e in entries:
        hfa = HFA.from_dict(e.doc)
        eps = load_episodes(root, e.name)
        agr = agreement(hfa, eps)
        score = agr.agreement
        ok = refit_check(e)
        passed = ok.ok and (score is None or score >= min_agreement)
        reports.append(BehaviorReport(e.name, e.version, ok, agr, passed))
    return reports
