"""Runs over the robot/laptop split in two network namespaces (tests/system/netns_run.SplitRun,
needs root), seed by seed, beside the lockstep run of the same seed; one JSON line per seed.

usage: PYTHONPATH=. python3 docs/results/tmpc_200_2026-12-23/split_seeds.py METHOD SCENARIO SEED...
METHOD tmpc uses deploy/tmpc-robot.yaml + tmpc-laptop.yaml, guidance robot.yaml + laptop.yaml."""
import json
import sys
import tempfile
from pathlib import Path

from common.placement import DEPLOY_DIR
from sim.lockstep import run_once
from sim.scenarios import load_scenario
from tests.system.netns_run import SplitRun

method, scenario, seeds = sys.argv[1], sys.argv[2], [int(s) for s in sys.argv[3:]]
prefix = {"tmpc": "tmpc-", "guidance": ""}[method]
for seed in seeds:
    with tempfile.TemporaryDirectory() as tmp:
        run = SplitRun(Path(tmp), scenario, seed, robot_placement=DEPLOY_DIR / f"{prefix}robot.yaml",
                       laptop_placement=DEPLOY_DIR / f"{prefix}laptop.yaml")
        try:
            run.start(up_timeout_s=120.0)
            run.wait(lambda: run.observer().done, 90.0, "the end of the run")
            obs = run.observer()
            mpcc = [d["extra"] for d in run.log["diag"]
                    if d["svc"] == "mpcc" and "worker_answered" in d["extra"]]
            last = mpcc[-1] if mpcc else {}
            split = dict(outcome=obs.outcome, duration_s=obs.duration_s,
                         collision_checks=obs.collision_checks, min_clearance_m=obs.min_clearance_m,
                         answered=last.get("worker_answered"), late=last.get("worker_late"),
                         planned=last.get("planned_count"))
        finally:
            run.close()
    result, sim = run_once(load_scenario(scenario), method, seed)
    sim.close()
    sim.planners.close()
    rec = result.record
    print(json.dumps(dict(scenario=scenario, seed=seed, split=split, lockstep=dict(
        outcome=rec.outcome, duration_s=rec.duration_s, collided=rec.collided,
        min_clearance_m=rec.min_clearance_m))), flush=True)
