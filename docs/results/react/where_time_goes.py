"""Where corridor runs lose time: path length against speed, lateral excursions (docs/worlds.md).

usage: PYTHONPATH=. python3 docs/results/react/where_time_goes.py SCENARIO METHOD SEED0 N [service.field=value ...]
A line per run: seed, outcome, duration [s], path length to x = 25 m [m], max |y| [m], mean |y| [m],
time below 1.95 m/s beyond the first second [s], least clearance [m]; then the medians."""
import sys
import json

import numpy as np

from sim.scenarios import load_scenario
from sim.lockstep import run_once

scen, method, s0, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
ov = {}
for a in sys.argv[5:]:
    k, v = a.split("=")
    svc, fld = k.split(".", 1)
    ov.setdefault(svc, {})[fld] = json.loads(v)
sc = load_scenario(scen)
rows = []
for seed in range(s0, s0 + n):
    r, sim = run_once(sc, method, seed, overrides=ov)
    sim.close()
    st = r.robot_states; t = r.times_s
    x, y, v = st[:, 0], st[:, 1], st[:, 3]
    end = int(np.argmax(x > 25.0)) if x.max() > 25.0 else len(x)   # x need not grow monotonically
    ds = np.hypot(np.diff(x), np.diff(y))
    L = ds[:end].sum()
    dt = np.diff(t)
    slow = np.sum(dt[v[:-1] < 1.95]) - 1.0   # minus the first second, the acceleration from rest
    rows.append((seed, r.record.outcome, r.record.duration_s, L, np.abs(y).max(), np.mean(np.abs(y)), slow,
                 r.record.min_clearance_m))
    print(*[f"{q:.3f}" if isinstance(q, float) else q for q in rows[-1]], flush=True)
a = np.array([row[2:] for row in rows], float)
print("median dur %.3f  L %.3f  max|y| %.2f  mean|y| %.2f  slow_s %.2f" % tuple(np.nanmedian(a[:, :5], axis=0)))
