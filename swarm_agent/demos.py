"""Demonstrations as regression tests (``swarm demos check``).

Two checks per behavior of a library:

* **refit**: learning the behavior again from its stored samples gives exactly the stored
  models (a change to the learner, or to how a document is read, shows up here);
* **agreement**: each kept episode's recorded decisions, replayed through the newest learned
  behavior: at every trainer ``switch`` the behavior's most likely next state must be the state
  the trainer chose; at every ``keep`` and at every tick of the feature stream where the trainer
  held the state (Start, flag states and the tick just before a switch excepted: Start is
  transient by design, flags have no model, and a person reacts a tick late), it must stay.
  ``agreement`` is the smaller of the two shares, so neither a behavior that never moves nor
  one that always moves passes.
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

__all__ = ["AgreementResult", "BehaviorReport", "RefitResult", "agreement", "check_library",
           "refit_check"]  # fmt: skip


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
    switches_ok: int = 0
    stays: int = 0
    stays_ok: int = 0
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
    """The learned behavior's most likely next state, from one state with features x."""

    def __init__(self, hfa: HFA) -> None:
        self.hfa = hfa
        self.models: list[Model | None] = [None] * len(hfa.states)
        for i, m in enumerate(hfa.models):
            if m is not None:
                self.models[i] = model_from_arrays(m)

    def next(self, state: int, x: Sequence[float]) -> int:
        model = self.models[state]
        if model is None:
            return state  # no samples in this state: it stays
        v = np.nan_to_num(np.array([x], dtype=np.float64), nan=0.0, posinf=1e6, neginf=-1e6)
        return int(np.argmax(model.predict_proba(v)[0]))


def agreement(hfa: HFA, episodes: Sequence[Episode], *, keep_misses: int = 10) -> AgreementResult:
    """Replay ``episodes`` through ``hfa`` (see the module docstring for what counts)."""
    out = AgreementResult()
    decide = _Decider(hfa)
    names = [s.name for s in hfa.states]
    flag = [s.is_flag for s in hfa.states]
    labels = [f.label for f in hfa.features]

    def check(kind: str, i: int, want: int, x: Sequence[float], ts: float) -> None:
        got = decide.next(i, x)
        ok = got == want
        if kind == "switch":
            out.switches += 1
            out.switches_ok += ok
        else:
            out.stays += 1
            out.stays_ok += ok
        if not ok and len(out.misses) < keep_misses:
            out.misses.append({"kind": kind, "ts": ts, "state": names[i], "want": names[want],
                               "got": names[got], "x": list(x)})  # fmt: skip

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
            "behavior": self.behavior, "version": self.version, "passed": self.passed,
            "refit_ok": self.refit.ok, "samples": self.refit.samples,
            "refit_detail": self.refit.detail, "episodes": a.episodes,
            "switches": a.switches, "switches_ok": a.switches_ok, "stays": a.stays,
            "stays_ok": a.stays_ok, "agreement": a.agreement, "skipped": a.skipped,
            "misses": a.misses,
        }  # fmt: skip


def check_library(root: str | Path, *, behavior: str | None = None,
                  min_agreement: float = 0.95) -> list[BehaviorReport]:  # fmt: skip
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
