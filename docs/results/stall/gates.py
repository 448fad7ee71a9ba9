"""Every surround episode of every Mining controller in fig5 hierarchy runs, and how it ended.

Usage (from the repository root, PYTHONPATH=$PWD):
    python docs/results/stall/gates.py LIBRARY|- STEPS [MAP-TEAMS,...] [RUN,...] [OUT.json]
e.g. ``gates.py - 3000`` (the quick profile's 30 hierarchy runs, the repository's library) or
``gates.py /tmp/lib0 1000 small-1 1 /tmp/s1r1.json``. An episode ends in ``mine`` after 600+
ticks: the gate's timeout; ``before`` holds the leaders' paths and places the tick before.
"""

import json
import sys
from collections import Counter

import numpy as np

from swarm_cli.experiment import run_seed
from swarm_cli.mining_batch import build, load_library
from swarm_cli.occupancy import Occupancy

lib = load_library(sys.argv[1] if len(sys.argv) > 1 and sys.argv[1] != "-" else None)
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 3000
configs = [(m, t) for m in ("small", "large") for t in (1, 2, 4)]
runs = range(5)
if len(sys.argv) > 3:
    configs = [tuple(x.split("-")) for x in sys.argv[3].split(",")]
    configs = [(m, int(t)) for m, t in configs]
if len(sys.argv) > 4:
    runs = [int(x) for x in sys.argv[4].split(",")]
out = []


class Probe(Occupancy):
    def tick(self):
        self.cur = {}
        super().tick()

    def _count(self, path, idx, code, names):
        super()._count(path, idx, code, names)
        self.cur.setdefault(id(code), {}).update({int(i): path for i in idx})


for m, t in configs:
    for r in runs:
        seed = run_seed(0, r)
        b = build(map_name=m, teams=t, behavior="hierarchy", seed=seed, library=lib)
        occ = Probe(b)
        h = b.hierarchy
        w = b.world
        mining_ids = h.ids["Mining"]
        mrunner = h.controller_runners["Mining"]
        mcode = next(c for (rn, c, nm) in occ._runners if rn is mrunner)
        rcode = occ._runners[0][1]
        # leaders and excavator of each Mining controller
        teams = []
        for mid in mining_ids:
            exc = h.view.members(mid, 1)[0]
            defs = h.view.members(mid, 0)
            leaders = [h.view.members(d, 1)[0] for d in defs]
            teams.append((b.world_id[exc], [b.world_id[a] for a in leaders]))
        prevp = [""] * len(teams)
        start = [None] * len(teams)
        last = [None] * len(teams)
        hist = [Counter() for _ in teams]
        for tick in range(1, steps + 1):
            b.step()
            occ.tick()
            mp = occ.cur[id(mcode)]
            rp = occ.cur[id(rcode)]
            for k, (ex, ls) in enumerate(teams):
                p = mp[k]
                sur = "/surround/" in p
                if sur and start[k] is None:
                    start[k] = tick
                    hist[k] = Counter()
                if sur:
                    pos = w.state.pos
                    e = pos[ex]
                    size = w.config.map_size
                    rel = pos[ls] - e
                    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
                    o = np.sort(ang)
                    gaps = np.diff(np.append(o, o[0] + 360))
                    imb = max(
                        abs(gaps[i] - gaps[i - 1]) / (gaps[i] + gaps[i - 1])
                        for i in range(len(gaps))
                    )
                    lw = [float(min(q[0], q[1], size - q[0], size - q[1])) for q in pos[ls]]
                    last[k] = dict(
                        lpaths=[rp[i] for i in ls],
                        rad=np.round(np.hypot(*rel.T), 1).tolist(),
                        ang=np.round(ang).tolist(),
                        lwall=np.round(lw, 1).tolist(),
                        imb=round(float(imb), 3),
                        mpath=p,
                    )
                    if tick - start[k] > 300:
                        for i in ls:
                            hist[k][rp[i]] += 1
                if not sur and start[k] is not None:
                    pos = w.state.pos
                    e = pos[ex]
                    size = w.config.map_size
                    rel = pos[ls] - e
                    ang = np.arctan2(rel[:, 1], rel[:, 0])
                    rad = np.hypot(rel[:, 0], rel[:, 1])
                    out.append(
                        dict(
                            map=m,
                            teams=t,
                            run=r,
                            team=k,
                            start=start[k],
                            end=tick,
                            dur=tick - start[k],
                            ended_in=p,
                            prev=prevp[k],
                            wall=float(min(e[0], e[1], size - e[0], size - e[1])),
                            exc=e.tolist(),
                            leaders=[rp[i] for i in ls],
                            rad=np.round(rad, 1).tolist(),
                            ang=np.round(np.degrees(ang)).tolist(),
                            lpos=np.round(pos[ls], 1).tolist(),
                            before=last[k],
                            hist=dict(hist[k].most_common()),
                        )
                    )
                    start[k] = None
            prevp = [mp[k] for k in range(len(teams))]
        for k in range(len(teams)):
            if start[k] is not None:
                out.append(
                    dict(
                        map=m,
                        teams=t,
                        run=r,
                        team=k,
                        start=start[k],
                        end=None,
                        dur=steps - start[k],
                        prev=prevp[k],
                    )
                )
        print(m, t, r, float(w.state.ore_team.sum()), flush=True)
json.dump(out, open(sys.argv[5] if len(sys.argv) > 5 else "/tmp/stall/gates.json", "w"), indent=0)
