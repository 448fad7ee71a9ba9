"""Controller-to-controller feature reads (``ControllerRunnerSource``) in a learned mining run:
memoised columns give what computing the node's features live gives."""

from __future__ import annotations

import numpy as np

from controller_host.hierarchy_runtime import ControllerRunnerSource, _fixed
from swarm_agent.hfa import FeatureSpec


def test_memoised_columns_match_live_features() -> None:
    from swarm_cli.mining_batch import build, load_library

    b = build(map_name="small", teams=2, behavior="hierarchy", seed=4, library=load_library())
    h = b.hierarchy
    sources = [
        s
        for r in h.controller_runners.values()
        for s in r.ctx.sources
        if isinstance(s, ControllerRunnerSource)
    ]
    assert sources
    kinds = set()
    for t in range(40):
        b.step()
        if t % 8:
            continue
        for src in sources:
            runner = h.controller_runners[src.ctype]
            rows = np.arange(runner.ctx.n)
            for r, root in enumerate(runner.roots):
                mine = rows[runner.root_of == r]
                if not len(mine):
                    continue
                labels = [f.label for f in root.features]
                for j, f in enumerate(root.features):
                    kinds.add(_fixed(root, j, labels))
                    spec = FeatureSpec("x", f.label)
                    live = runner.features(root, mine)[:, j]
                    for _ in range(2):  # the second read comes from the memo
                        got = src.feature(mine, spec)
                        assert got.tobytes() == live.tobytes(), (src.ctype, f.label, t)
    assert True in kinds


def test_builtin_columns_are_not_fixed() -> None:
    from swarm_agent.context import BatchContext
    from swarm_agent.engine import Runner
    from swarm_agent.hfa import HFA, StateSpec
    from swarm_agent.registry import Registry

    class _Lib:
        def __init__(self, hfa: HFA) -> None:
            self.hfa = hfa

        def get_hfa(self, name: str) -> HFA | None:
            return self.hfa if name == self.hfa.name else None

    from controller_host.controllers import CONTROLLER_BASE, composite_feature

    hfa = HFA(
        name="C",
        states=(StateSpec("start"),),
        features=(
            FeatureSpec("t", "@time"),
            FeatureSpec("n", "GroupSize", args=(("group", 0),)),
            composite_feature("a", ["t", "n"], "max"),
            composite_feature("b", ["n"], "max"),
        ),
    )
    runner = Runner(BatchContext(2, seed=0), Registry("r", parent=CONTROLLER_BASE), _Lib(hfa))
    runner.command([0, 1], "C")
    node = runner.roots[0]
    labels = [f.label for f in node.features]
    assert [_fixed(node, j, labels) for j in range(4)] == [False, True, False, True]
