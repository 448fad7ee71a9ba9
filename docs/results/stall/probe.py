"""Replay one fig5 hierarchy run with per-agent probes every K ticks.

Usage (from the repository root, PYTHONPATH=$PWD):
    python docs/results/stall/probe.py MAP TEAMS STEPS SEED K OUT.json [LIBRARY]
e.g. the paper profile's large map, 1 team, run 0:
    python docs/results/stall/probe.py large 1 100000 2968811710 250 /tmp/large1.json
Every K ticks: ore, every mining robot's position, heading, health, attachment and behavior
path, every controller's path, the deposits.
"""

import json
import sys
import time

from swarm_agent.domains.mining_types import type_name
from swarm_cli.mining_batch import build, load_library
from swarm_cli.occupancy import Occupancy

map_name, teams, steps, seed, K, out = (
    sys.argv[1],
    int(sys.argv[2]),
    int(sys.argv[3]),
    int(sys.argv[4]),
    int(sys.argv[5]),
    sys.argv[6],
)
lib = load_library(sys.argv[7] if len(sys.argv) > 7 else None)
batch = build(map_name=map_name, teams=teams, behavior="hierarchy", seed=seed, library=lib)
w = batch.world


class Probe(Occupancy):
    capture = False

    def _count(self, path, idx, code, names):
        super()._count(path, idx, code, names)
        if self.capture:
            self.cur.setdefault(id(code), {}).update({int(i): path for i in idx})


occ = Probe(batch)
snaps = []
t0 = time.time()
for t in range(1, steps + 1):
    occ.capture = t % K == 0
    occ.cur = {}
    batch.step()
    occ.tick()
    if t % K == 0:
        s = w.state
        m = w.n_mining
        paths = []
        for _runner, code, _names in occ._runners:
            d = occ.cur.get(id(code), {})
            paths.append([d.get(i, "?") for i in range(len(code))])
        snaps.append(
            dict(
                tick=t,
                ore=float(s.ore_team.sum()),
                pos=s.pos[:m].copy(),
                disabled=s.disabled[:m].copy(),
                attached=s.attached[:m].copy(),
                mining=s.mining[:m].copy(),
                health=s.health[:m].copy(),
                heading=s.heading[:m].copy(),
                dep_pos=s.dep_pos.copy(),
                dep_ore=s.dep_ore.copy(),
                paths=paths,
                archers=s.pos[m:].copy(),
                arch_dis=s.disabled[m:].copy(),
            )
        )
    if t % 10000 == 0:
        print(t, float(w.state.ore_team.sum()), round(time.time() - t0), flush=True)
meta = dict(
    types=[type_name(int(c)) for c in w.state.type[: w.n_mining]],
    ids=batch.ids,
    roles=[[names[c] for c in code] for (_, code, names) in occ._runners],
    map_size=w.config.map_size,
)
if batch.hierarchy is not None:
    meta["ctrl_ids"] = {k: list(v) for k, v in batch.hierarchy.ids.items()}
with open(out, "w") as fh:
    json.dump(dict(meta=meta, snaps=snaps), fh, default=lambda a: a.tolist())
print("done", time.time() - t0)
