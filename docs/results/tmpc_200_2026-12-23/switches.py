"""How often the sent plan changes the guidance trajectory it follows, Guidance-MPCC against tmpc,
lockstep runs seed by seed (docs/tmpc.md, "Class switching").

usage: PYTHONPATH=. python3 docs/results/tmpc_200_2026-12-23/switches.py SCENARIO SEED...
Per method one JSON line of [seed, MPCC updates, ID changes, ID changes among guided plans,
share of unguided plans, task duration s], then the medians. An ID change is a change of the
plan's `guidance_id` between consecutive updates (-1: a plan without guidance)."""
import json
import sys

import numpy as np

from sim.lockstep import SimOptions, run_once
from sim.scenarios import load_scenario

scenario, seeds = sys.argv[1], [int(s) for s in sys.argv[2:]]
for method in ("guidance", "tmpc"):
    rows = []
    for seed in seeds:
        result, sim = run_once(load_scenario(scenario), method, seed,
                               options=SimOptions(record_stride=1))
        sim.close()
        ids = [plan.guidance_id for _, plan in result.plans]
        guided = [i for i in ids if i >= 0]
        rows.append((seed, len(ids), sum(a != b for a, b in zip(ids, ids[1:])),
                     sum(a != b for a, b in zip(guided, guided[1:])),
                     round(sum(i < 0 for i in ids) / max(len(ids), 1), 3),
                     result.record.duration_s))
    print(method, json.dumps(rows), flush=True)
    print(method, "median ID changes", np.median([r[2] for r in rows]), "among guided plans",
          np.median([r[3] for r in rows]), flush=True)
