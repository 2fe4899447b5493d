"""How often the selected guidance trajectory leaves the road (|y| > half the road width: the
scenarios' roads run along the x axis) in lockstep runs, and how far ahead it first does
(docs/worlds.md, "Known problem").

usage: PYTHONPATH=. python3 docs/results/tmpc_200_2026-12-23/leaves_the_road.py SCENARIO METHOD SEED0 N [GUIDANCE_YAML]
GUIDANCE_YAML: a guidance config file (e.g. one with `beyond_horizon: along_path`)."""
import sys

import numpy as np

from sim.lockstep import SimOptions, run_once
from sim.scenarios import load_scenario

scenario_name, method, seed0, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
config_paths = {"guidance": sys.argv[5]} if len(sys.argv) > 5 else None
scenario = load_scenario(scenario_name)
half_width_m = 0.5 * scenario.road_width_m
selected = outside = 0
first_outside_s = []
for seed in range(seed0, seed0 + n):
    result, sim = run_once(scenario, method, seed, options=SimOptions(record_stride=1),
                           config_paths=config_paths)
    sim.close()
    for _stamp_s, g in result.guidance:
        if g.selected < 0:
            continue
        selected += 1
        off = np.nonzero(np.abs(g.positions_m[g.selected][:, 1]) > half_width_m)[0]
        if off.size:
            outside += 1
            first_outside_s.append(off[0] * g.dt_s)
span = (f"first outside {np.min(first_outside_s):.2f}-{np.max(first_outside_s):.2f} s ahead "
        f"(median {np.median(first_outside_s):.2f} s)" if first_outside_s else "none outside")
print(f"{scenario_name} {method} seeds {seed0}-{seed0 + n - 1}: {outside} of {selected} selected "
      f"trajectories leave the road (|y| > {half_width_m} m); {span}")
