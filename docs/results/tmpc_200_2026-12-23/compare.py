"""tmpc against Guidance-MPCC, seed by seed, from bench JSONs (docs/tmpc.md, "2026-12-23").

usage: PYTHONPATH=. python3 docs/results/tmpc_200_2026-12-23/compare.py [--method M] JSON...
M (default tmpc) is the method of JSON's records compared (e.g. `--method guidance` for
Guidance-MPCC under another configuration). The Guidance-MPCC records are the 200-run baselines of 2026-12-23 in docs/results/. "Safe": as
the bench's `safe_runs` (sim/metrics.py), a success without a severe collision and without
touching a static obstacle. "Faster / slower": seeds where tmpc's task took at least 0.005 s
less / more (both succeeded), with the two-sided sign test's p over those seeds: a p well above
0.05 says the two medians are not told apart by these runs."""
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from cli.bench_compare import records
from sim.metrics import SEVERE_INTRUSION_M, SUCCESS

RESULTS = Path(__file__).resolve().parent.parent
BASELINES = ("table2_guidance_2026-12-23.json", "corridor_4_8_12_guidance_2026-12-23.json",
             "corridor24_guidance_2026-12-23.json")


def safe(r: dict) -> bool:
    clearance = r["min_clearance_m"] if r["min_clearance_m"] is not None else np.inf
    return (r["outcome"] == SUCCESS and clearance >= -SEVERE_INTRUSION_M
            and not r["obstacle_collision"])


def summary(runs: dict, seeds: list) -> tuple:
    durations = [runs[k]["duration_s"] for k in seeds if runs[k]["outcome"] == SUCCESS]
    return (sum(safe(runs[k]) for k in seeds), sum(runs[k]["collided"] for k in seeds),
            float(np.median(durations)), min(runs[k]["min_clearance_m"] for k in seeds))


args = sys.argv[1:]
method = "tmpc"
if args[:1] == ["--method"]:
    method, args = args[1], args[2:]
base = {}
for name in BASELINES:
    base.update(records(RESULTS / name, "guidance"))
print(f"| scenario (file) | runs | Guidance-MPCC safe / collision runs / median [s] | {method} safe / collision "
      "runs / median [s] | paired duration difference, median / mean [s] | faster / slower "
      f"seeds (sign test p) | worst clearance G / T [m] | {method} at least as safe, no longer |")
print("|---|---|---|---|---|---|---|---|")
for path in args:
    for sc, tmpc in records(Path(path), method).items():
        g = base[sc]
        seeds = sorted(set(tmpc) & set(g))
        gs, ts = summary(g, seeds), summary(tmpc, seeds)
        diff = [tmpc[k]["duration_s"] - g[k]["duration_s"] for k in seeds
                if tmpc[k]["duration_s"] and g[k]["duration_s"]]
        met = ts[0] >= gs[0] and ts[2] <= gs[2]
        both = [tmpc[k]["duration_s"] - g[k]["duration_s"] for k in seeds
                if tmpc[k]["outcome"] == SUCCESS and g[k]["outcome"] == SUCCESS]
        faster = sum(d < -0.005 for d in both)
        slower = sum(d > 0.005 for d in both)
        p = binomtest(faster, faster + slower).pvalue if faster + slower else 1.0
        print(f"| {sc} ({Path(path).stem}) | {len(seeds)} | {gs[0]} / {gs[1]} / {gs[2]:.2f} | {ts[0]} / {ts[1]} / "
              f"{ts[2]:.2f} | {np.median(diff):+.2f} / {np.mean(diff):+.3f} | {faster} / {slower} "
              f"({p:.2f}) | {gs[3]:.3f} / "
              f"{ts[3]:.3f} | {'yes' if met else 'no'} |")
