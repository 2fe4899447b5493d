"""Every update's T-MPC candidates and selection over one lockstep run (docs/tmpc.md, "The
guidance's choice first").

usage: PYTHONPATH=. python3 docs/results/tmpc_200_2026-12-23/selections.py SCENARIO SEED MPCC_YAML [FROM_S TO_S]
One line per MPCC update between FROM_S and TO_S [s]: its time, the class selected last, the
selected (planner, class), the sent plan's status, and each candidate as (planner, class,
feasible, clear, objective); then the run's outcome."""
import sys

import services.mpcc.tmpc as tmpc
from sim.lockstep import SimOptions, run_once
from sim.scenarios import load_scenario

scenario, seed, config = sys.argv[1], int(sys.argv[2]), sys.argv[3]
from_s, to_s = (float(sys.argv[4]), float(sys.argv[5])) if len(sys.argv) > 5 else (0.0, 1e9)
log = []
select_clear_first = tmpc.select_clear_first


def logged(cands, previous_cls, factor, select):
    best = select_clear_first(cands, previous_cls, factor, select)
    log.append((previous_cls, None if best is None else (best.planner, best.cls),
                [(c.planner, c.cls, c.feasible, c.clear, round(c.objective, 2)) for c in cands]))
    return best


tmpc.select_clear_first = logged
result, sim = run_once(load_scenario(scenario), "tmpc", seed, config_paths={"mpcc": config},
                       options=SimOptions(record_stride=1))
sim.close()
for (stamp_s, plan), (previous_cls, selected, cands) in zip(result.plans, log):
    if from_s <= stamp_s <= to_s:
        print(f"{stamp_s:6.2f} previous {previous_cls} selected {selected} {plan.status} {cands}")
r = result.record
print("outcome", r.outcome, r.duration_s, "min clearance", round(r.min_clearance_m, 3))
