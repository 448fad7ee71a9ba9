"""The batched HFA engine: steps N agents per call.

Each library behavior, once bound (a command names a behavior and its target bindings), is
compiled into a tree of :class:`Node` s: one node per *use* of an HFA (the same child HFA bound
two ways at two parent states is two nodes). A node keeps, for every agent of the runner, its
current state, when it entered it, and the Done/Failed flags its children raised. A tick groups
the agents inside a node by current state, so the number of behavior and classifier calls is
bounded by the size of the HFA, not by N.

Tick order (HiTAB): step the current state's behavior (recursing into a child HFA), then evaluate
the current state's transition model on the node's features and move. Entering a child HFA
resets it to Start; entering ``@done``/``@failed`` raises that flag in the parent and returns the
HFA to Start; a node's flags clear whenever it changes state.

Randomness (next-state sampling) comes from :func:`swarm_agent.rng.uniform`, keyed by agent,
tick and node, so stepping agents together or one by one gives the same result.

Modules, by what they hold:

* :mod:`~swarm_agent.engine.runner`: :class:`Runner` (compiling commands into nodes, the tick)
  and :class:`BehaviorSource`;
* :mod:`~swarm_agent.engine.nodes`: :class:`Node`, one bound use of an HFA, and its states;
* :mod:`~swarm_agent.engine.grouping`: :func:`group_by`, :func:`groups`, :func:`everyone`;
* :mod:`~swarm_agent.engine.memos`: the per-tick target and feature memos;
* :mod:`~swarm_agent.engine.features`: :func:`finite_features`;

each with its kernels beside it (``grouping_kernels.py``, ...; see :mod:`swarm_agent.accel`).
"""

from __future__ import annotations

from swarm_agent.engine.features import finite_features
from swarm_agent.engine.grouping import everyone, group_by, groups, groups_at
from swarm_agent.engine.nodes import Node
from swarm_agent.engine.runner import MAX_IDLE_ROOTS, BehaviorSource, Runner

__all__ = [
    "MAX_IDLE_ROOTS",
    "BehaviorSource",
    "Node",
    "Runner",
    "everyone",
    "finite_features",
    "group_by",
    "groups",
    "groups_at",
]
