"""Training by demonstration: the API a trainer (a person's console or a scripted demonstrator)
drives, one session per trained agent and behavior.

The trainer picks the states, features and target bindings (an untrained :class:`HFA`), then
drives the agent by switching states. While training, the HFA moves only when the trainer says
so; each switch records HiTAB's sample pair at the agent's features *as measured now*:
``(S_i, f, S_j)`` and the default ``(S_j, f', S_j)`` ("keep doing S_j", with Done/Failed flags
zeroed because flags reset on every transition). No sample is recorded from a flag state or into
Start. ``keep_going`` adds a default sample, ``undo`` removes the last recorded group, ``fit``
learns one classifier per state, ``release`` lets the agent run on its own and ``take_over``
returns control for corrective training. With a journal path, the draft (samples included) is
written atomically after every change, so a crash loses nothing the trainer demonstrated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from swarm_agent import rng
from swarm_agent.engine import BehaviorSource, Node, Runner
from swarm_agent.errors import TrainingError
from swarm_agent.hfa import HFA, Sample
from swarm_agent.learning import KnnModel, TreeModel, fit_knn, fit_tree
from swarm_agent.learning.model import FeatureKind
from swarm_agent.library import Library, LibraryEntry, atomic_write
from swarm_agent.targets import TargetRef

__all__ = ["KEEP", "TrainingSession", "drive_by_hand", "fit_hfa", "samples_per_state"]


#: A trainer's decision meaning "press the current behavior's key again" (a default sample).
KEEP = "keep"


def drive_by_hand(
    runner: Runner,
    rows: Sequence[int] | np.ndarray,
    decide: Callable[[str, np.ndarray], str | None],
) -> None:
    """Switch each row's top-level HFA where ``decide(state, features)`` says, recording nothing.

    How a demonstrator's judgement is run as a baseline beside the learned HFA (the rows should
    be under ``runner.manual`` so the HFA does not also move on its own).
    """
    for i in rows:
        found = runner.state_of(int(i))
        if found is None:
            continue
        node, s = found
        one = np.array([i])
        choice = decide(node.hfa.states[s].name, runner.features(node, one)[0])
        if choice is not None and choice != KEEP and choice != node.hfa.states[s].name:
            runner.transition(node, one, np.array([node.hfa.state_index(choice)]))


def fit_hfa(hfa: HFA) -> HFA:
    """Learn one transition model per state from the HFA's samples (states without stay put).

    Each state's tree breaks exact ties with a seed derived from the behavior and state names.
    """
    n = len(hfa.states)
    kinds = [FeatureKind(f.kind) for f in hfa.features]
    models: list[dict[str, Any] | None] = []
    by_state: dict[int, list[Sample]] = {}
    for s in hfa.samples:
        by_state.setdefault(s.state, []).append(s)
    for i in range(n):
        ss = by_state.get(i)
        if not ss or hfa.states[i].is_flag:
            models.append(None)
            continue
        x = np.array([s.x for s in ss], dtype=np.float64).reshape(len(ss), len(kinds))
        y = np.array([s.next for s in ss], dtype=np.int64)
        dflt = np.array([s.default for s in ss], dtype=bool)
        m: KnnModel | TreeModel
        if hfa.learner == "knn":
            m = fit_knn(x, y, kinds=kinds, n_classes=n)
        else:
            # Ties are broken by a draw seeded per behavior and state: refitting the same
            # samples gives the same tree, in any process.
            seed = rng.stream_id(f"{hfa.name}/{hfa.states[i].name}")
            m = fit_tree(x, y, is_default=dflt, kinds=kinds, n_classes=n, seed=seed)
        models.append(m.to_arrays())
    return replace(hfa, models=tuple(models))


class TrainingSession:
    """Train ``hfa`` on agent ``agent`` of ``runner``.

    Args:
        runner: the runner the agent lives in.
        agent: index of the trained agent in the runner.
        hfa: the behavior being trained (untrained, or with samples for corrective training).
        bindings: what the HFA's parameter slots are bound to while training.
        journal: optional file the draft is saved to after every change.
    """

    def __init__(
        self,
        runner: Runner,
        agent: int,
        hfa: HFA,
        *,
        bindings: dict[str, TargetRef] | None = None,
        journal: str | Path | None = None,
    ) -> None:
        if not 0 <= agent < runner.ctx.n:
            raise TrainingError(f"agent {agent} is not in the runner (n = {runner.ctx.n})")
        self.runner = runner
        self.agent = int(agent)
        self.bindings = dict(bindings or {})
        self.journal = None if journal is None else Path(journal)
        self.hfa = fit_hfa(hfa) if hfa.samples else hfa
        self.samples: list[Sample] = list(hfa.samples)
        #: recorded groups, for undo: (samples in the group, state index before it)
        self._groups: list[tuple[int, int]] = []
        self._flag_cols = [j for j, f in enumerate(hfa.features) if f.name in ("@done", "@failed")]
        r = int(runner.root_of[self.agent])
        #: what the agent ran before (behavior, bindings), run again when the session closes
        self.previous = None if r < 0 else runner._key_of_root[r]
        self._install()
        self.take_over()

    # -- plumbing -----------------------------------------------------------------------------
    def _install(self) -> None:
        """(Re)compile the draft for the agent and start it from Start.

        The draft shadows any library version with the same name for this runner, through one
        overlay per runner shared by its sessions (not one more wrapper per session)."""
        ov = self.runner.library
        if not isinstance(ov, _Overlay):
            ov = self.runner.library = _Overlay(ov)
        owner = ov.owners.get(self.hfa.name)
        if owner is not None and owner is not self:
            raise TrainingError(
                f"another session is training a draft named {self.hfa.name!r} on this runner"
            )
        ov.put(self.hfa, self)
        self._forget_compiled()
        try:
            self.runner.command([self.agent], self.hfa.name, self.bindings)
        except Exception:
            ov.drop(self.hfa.name)
            self._forget_compiled()
            if ov.empty:
                self.runner.library = ov.base
            raise

    def _forget_compiled(self) -> None:
        """Drop compiled roots of the draft's name, so the next command compiles afresh."""
        for k in [k for k in self.runner._root_keys if k[0] == self.hfa.name]:
            del self.runner._root_keys[k]

    @property
    def node(self) -> Node:
        """The compiled top-level node of the trained behavior."""
        r = int(self.runner.root_of[self.agent])
        if r < 0:
            raise TrainingError("the trained agent was commanded away from the session's behavior")
        return self.runner.roots[r]

    @property
    def state(self) -> str:
        """Name of the state the agent is in now."""
        node = self.node
        return node.hfa.states[int(node.state[self.agent])].name

    def features(self) -> np.ndarray:
        """The HFA's feature vector for the agent, measured now."""
        idx = np.array([self.agent])
        return np.asarray(self.runner.features(self.node, idx)[0])

    def _save_journal(self) -> None:
        if self.journal is not None:
            draft = replace(self.hfa, samples=tuple(self.samples), models=())
            atomic_write(self.journal, draft.to_json(indent=1).encode("utf-8"))

    # -- trainer operations -------------------------------------------------------------------
    def switch(self, state: str | int) -> None:
        """The trainer switches the agent to ``state``; records the sample pair."""
        hfa = self.hfa
        j = state if isinstance(state, int) else hfa.state_index(state)
        if not 0 <= j < len(hfa.states):
            raise TrainingError(f"state {state!r} is not in {hfa.name}")
        if j == 0:
            raise TrainingError("cannot switch into Start (HiTAB records no samples into Start)")
        node = self.node
        i = int(node.state[self.agent])
        f = tuple(float(v) for v in self.features())
        added = 0
        if i != j and not hfa.states[i].is_flag:
            self.samples.append(Sample(i, j, f, False))
            added += 1
        if not hfa.states[j].is_flag:
            fd = list(f)
            for c in self._flag_cols:
                fd[c] = 0.0
            self.samples.append(Sample(j, j, tuple(fd), True))
            added += 1
        if added:
            self._groups.append((added, i))
        if i != j:
            self.runner.transition(node, np.array([self.agent]), np.array([j]))
        self._save_journal()

    def keep_going(self) -> None:
        """The trainer presses the current behavior again: a "keep doing this" sample."""
        node = self.node
        i = int(node.state[self.agent])
        if self.hfa.states[i].is_flag:
            return
        self.samples.append(Sample(i, i, tuple(float(v) for v in self.features()), True))
        self._groups.append((1, i))
        self._save_journal()

    def undo(self) -> int:
        """Remove the last recorded group of samples and put the agent back in the state it was
        in before it (so redoing the switch records the same transition); returns how many
        samples were removed."""
        if not self._groups:
            return 0
        k, before = self._groups.pop()
        del self.samples[-k:]
        node = self.node
        if int(node.state[self.agent]) != before:
            self.runner.transition(node, np.array([self.agent]), np.array([before]))
        self._save_journal()
        return k

    def fit(self) -> HFA:
        """Learn the transition models from the samples and install them in the runner."""
        self.hfa = fit_hfa(replace(self.hfa, samples=tuple(self.samples), models=()))
        ov = self.runner.library
        if isinstance(ov, _Overlay):
            ov.put(self.hfa, self)
        self.runner.refresh(self.hfa)
        self._save_journal()
        return self.hfa

    def release(self) -> None:
        """Let the agent run its learned HFA on its own."""
        self.runner.manual[self.agent] = False

    def take_over(self) -> None:
        """The trainer takes control again (corrective training)."""
        self.runner.manual[self.agent] = True

    def restart(self) -> None:
        """Put the agent back at Start of the trained behavior (e.g. for a new episode)."""
        self.runner.command([self.agent], self.hfa.name, self.bindings)

    def save(self, library: Library) -> LibraryEntry:
        """Fit and save the behavior to ``library`` (a new version)."""
        return library.put(self.fit())

    @property
    def released(self) -> bool:
        """Whether the agent runs the draft on its own."""
        return not bool(self.runner.manual[self.agent])

    def values(self) -> dict[str, float]:
        """The draft's features for the agent by label, measured now."""
        return {f.label: float(v) for f, v in zip(self.hfa.features, self.features())}

    def close(self, *, hand_back: bool = False) -> None:
        """End the session: the draft leaves the runner (the real library shows again) and,
        with ``hand_back``, the agent runs again what it ran before the session."""
        self.runner.manual[self.agent] = False
        ov = self.runner.library
        if isinstance(ov, _Overlay) and ov.owners.get(self.hfa.name) is self:
            ov.drop(self.hfa.name)
            if ov.empty:
                self.runner.library = ov.base
            base = getattr(ov.base, "get_hfa", None)
            if base is not None and base(self.hfa.name) is not None:
                self._forget_compiled()  # the next command runs the library's version
        if hand_back:
            if self.previous is None:
                self.runner.stop(np.array([self.agent]))
            else:
                name, binds = self.previous
                self.runner.command([self.agent], name, dict(binds))

    def counts(self) -> dict[str, int]:
        """Samples recorded per state name."""
        out: dict[str, int] = {}
        for s in self.samples:
            name = self.hfa.states[s.state].name
            out[name] = out.get(name, 0) + 1
        return out


class _Overlay:
    """A runner's library view where its sessions' drafts shadow the real library."""

    def __init__(self, base: BehaviorSource | None) -> None:
        self.base = base
        self.drafts: dict[str, HFA] = {}
        self.owners: dict[str, object] = {}

    @property
    def empty(self) -> bool:
        return not self.drafts

    def put(self, hfa: HFA, owner: object) -> None:
        self.drafts[hfa.name] = hfa
        self.owners[hfa.name] = owner

    def drop(self, name: str) -> None:
        self.drafts.pop(name, None)
        self.owners.pop(name, None)

    def get_hfa(self, name: str) -> HFA | None:
        h = self.drafts.get(name)
        if h is not None:
            return h
        get = getattr(self.base, "get_hfa", None)
        return None if get is None else get(name)


def samples_per_state(hfa: HFA) -> dict[str, int]:
    """Samples of ``hfa`` per state name (reporting helper)."""
    return {s.name: sum(1 for x in hfa.samples if x.state == i) for i, s in enumerate(hfa.states)}
