"""One controller tick with 1,000 subordinates (Foundation 2's benchmark).

A forage world with 1,000 foragers and 10 scouts under one ``ForageTeam`` controller whose
HFA has three group features and a composite feature, evaluated each tick over all 1,010
members (the step, then the features a transition reads). Reported: median controller tick and
per subordinate, beside the agents' own step.

    python benchmarks/bench_controller.py [--ticks 200]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from controller_host.controllers import composite_feature, controller_library, group_feature
from controller_host.hierarchy_runtime import HierarchyRuntime
from sim_bridge.forage import FORAGE, ForageWorld
from swarm_agent.engine import Runner
from swarm_agent.hfa import HFA, StateSpec
from swarm_agent.learning.model import FeatureKind
from swarm_agent.targets import ground

FOOD = ground("ClosestFood")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--foragers", type=int, default=1000)
    args = ap.parse_args()
    n_f, n_s = args.foragers, 10
    lib = controller_library()
    feats = (
        group_feature("carry", 0, "Carrying", "fraction"),
        group_feature(
            "sees", 0, "Sees", "any", kind=FeatureKind.CATEGORICAL, bind={"target": FOOD}
        ),
        group_feature("scouts_done", 1, "@done", "any", kind=FeatureKind.CATEGORICAL),
        composite_feature("ready", ["carry", "scouts_done"], "max"),
    )
    lib.put(
        HFA(name="Probe", agent_type="ForageTeam", states=(StateSpec("start"),), features=feats)
    )
    world = ForageWorld(n_f, n_scouts=n_s, seed=1)
    ids = [f"forager-{i}" for i in range(n_f)] + [f"scout-{i}" for i in range(n_s)]
    node = {
        "type": "ForageTeam", "path": "0",
        "groups": [
            {"index": 0, "of": "forager", "kind": "agent", "min": 1, "pref": n_f, "max": n_f,
             "members": ids[:n_f]},
            {"index": 1, "of": "scout", "kind": "agent", "min": 1, "pref": n_s, "max": n_s,
             "members": ids[n_f:]},
        ],
    }  # fmt: skip
    agents = Runner(world, FORAGE, lib)
    agents.command(np.arange(n_f + n_s), "Wander")
    rt = HierarchyRuntime(node, agents, {a: i for i, a in enumerate(ids)}, lib, seed=1)
    ctl = rt.controller_runners["ForageTeam"]
    ctl.command([0], "Probe")
    root = ctl.roots[0]
    tick_t, agent_t = [], []
    x = np.zeros((1, 0))
    for _ in range(args.ticks):
        t0 = time.perf_counter()
        rt.step_controllers(world.tick)
        x = ctl.features(root, np.array([0]))  # the controller's features this tick
        t1 = time.perf_counter()
        agents.step()
        t2 = time.perf_counter()
        world.step_world()
        tick_t.append(t1 - t0)
        agent_t.append(t2 - t1)
    m = n_f + n_s
    print(f"subordinates: {m}  features: 3 group + 1 composite  (values {x.round(3).tolist()})")
    ctl_tick = statistics.median(tick_t)
    print(f"controller tick with its features (median): {ctl_tick * 1e6:8.1f} us "
          f"= {ctl_tick / m * 1e9:.0f} ns per subordinate")  # fmt: skip
    print(f"agents' own step (median, {m} agents): {statistics.median(agent_t) * 1e3:8.2f} ms")


if __name__ == "__main__":
    main()
