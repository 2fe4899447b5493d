"""`gmpcc bench guidance`: compute time of the guidance planner per scenario and per stage.

Each run instantiates a scenario with seed S + i, gives the planner the oracle predictions
(`PedestrianSet.futures(t, dt, N_PRM)`), and moves the robot by kinematic follow: each step it
takes the selected trajectory's next sample (position and velocity), or keeps its velocity when
none was found. Reports compute ms p50 / p95 / max per scenario, the per-stage p50 and mean, and
the counts (guards, connectors, trajectories, failures, selected-ID switches).
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from common.config import ConfigError, WorldConfig, parse_pairs, to_dict
from common.messages import PedestrianPredictions, ReferencePath, RobotState
from common.stats import summary
from sim.scenarios import load_scenario

STAGES = ("obstacles", "goal", "prm", "search", "smoothing", "selection", "total")


def add_arguments(parser, kind: str) -> None:
    parser.add_argument("--scenarios", nargs="+", default=["headon-2", "random-4", "random-8", "random-16"],
                        help="names or scenario files (space or comma separated)")
    parser.add_argument("--runs", type=int, default=3, help="runs per scenario (seeds S .. S+runs-1)")
    parser.add_argument("--seed", type=int, default=0, help="base seed S")
    parser.add_argument("--steps", type=int, default=160, help="planner iterations per run (0.05 s each)")
    parser.add_argument("--warmup", type=int, default=2, help="iterations per run left out of the timing")
    parser.add_argument("--config", default=None, help="guidance YAML (default services/guidance/config.yaml)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="top-level guidance overrides, YAML values (e.g. multi_goal=true max_samples=60)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")


def run_scenario(name: str, runs: int, seed: int, steps: int, warmup: int, config) -> dict:
    """Bench one scenario; returns the figures (ms lists summarised)."""
    from services.guidance.core import GuidancePlanner

    world = WorldConfig()
    scenario = load_scenario(name)
    path = ReferencePath(0.0, scenario.road_width_m, world.v_ref_mps, scenario.waypoints_m)
    planner = GuidancePlanner(config, world)
    k_pred = config.horizon_steps
    stage_ms = {s: [] for s in STAGES}
    wall_ms, cpu_ms, counts = [], [], {"guards": [], "connectors": [], "trajectories": []}
    failures = switches = iterations = 0
    for run in range(runs):
        peds = scenario.instantiate(seed + run)
        planner.reset()
        x = scenario.waypoints_m[0].astype(float).copy()
        v = np.zeros(2)
        previous = None
        for k in range(steps):
            t = k * world.control_dt_s
            fut = peds.futures(t, config.dt_s, k_pred)
            pred = PedestrianPredictions(t, config.dt_s, world.pedestrian_radius_m, np.arange(peds.count),
                                         fut, peds.velocities_mps, np.zeros((peds.count, k_pred + 1, 2, 2)))
            speed = float(np.linalg.norm(v))
            heading = float(np.arctan2(v[1], v[0])) if speed > 1e-6 else 0.0
            tic, cpu_tic = time.perf_counter(), time.thread_time()
            res = planner.step(RobotState(t, float(x[0]), float(x[1]), heading, speed), pred, path, t)
            wall = (time.perf_counter() - tic) * 1e3
            cpu = (time.thread_time() - cpu_tic) * 1e3
            tr = res.trajectories
            if k >= warmup:
                iterations += 1
                wall_ms.append(wall)
                cpu_ms.append(cpu)
                for s in STAGES:
                    stage_ms[s].append(res.stats[f"ms_{s}"])
                for c in counts:
                    counts[c].append(res.stats[c])
                failures += tr.selected < 0
            if tr.selected >= 0:
                sel = int(tr.ids[tr.selected])
                switches += previous is not None and sel != previous
                previous = sel
                j = min(int(round(world.control_dt_s / tr.dt_s)), tr.positions_m.shape[1] - 1)
                x = tr.positions_m[tr.selected, j].copy()
                v = tr.velocities_mps[tr.selected, j].copy()
            else:
                x = x + v * world.control_dt_s
            if x[0] > scenario.waypoints_m[-1, 0]:
                break
    w = np.asarray(wall_ms)
    c = np.asarray(cpu_ms)
    return {
        "scenario": name, "runs": runs, "iterations": iterations,
        "compute_ms": summary(w, ("p50", "p95", "max", "mean")),
        # CPU time of the planner's thread: on a shared machine wall time includes waiting for a core
        "cpu_ms": summary(c, ("p50", "p95", "max", "mean")),
        "stage_ms_p50": {s: summary(v_, ("p50",))["p50"] for s, v_ in stage_ms.items()},
        "stage_ms_mean": {s: float(np.mean(v_)) for s, v_ in stage_ms.items()},
        "mean_counts": {c: float(np.mean(v_)) for c, v_ in counts.items()},
        "failures": int(failures), "selected_id_switches": int(switches),
    }


def run(args, kind: str) -> int:
    from services.guidance.config import load_config

    try:
        config = load_config(args.config, **parse_pairs(args.set, "--set", "FIELD=VALUE",
                                                         yaml_values=True))
    except ConfigError as exc:
        print(f"gmpcc bench guidance: {exc}", file=sys.stderr)
        return 2
    results = []
    print(f"guidance bench: N_PRM {config.horizon_steps}, max_samples {config.max_samples}, "
          f"multi_goal {config.multi_goal}, propagation {config.propagation}; oracle predictions, "
          f"kinematic follow, {args.runs} runs x {args.steps} steps")
    header = (f"{'scenario':<11} {'p50':>6} {'p95':>6} {'max':>6} {'cpu50':>6} {'cpu95':>6} | " + " ".join(f"{s[:6]:>6}" for s in STAGES[:-1])
              + f" | {'guards':>6} {'conn':>5} {'traj':>5} {'fail':>5} {'switch':>6}")
    print(header)
    names = [n for item in args.scenarios for n in item.split(",") if n]
    for name in names:
        r = run_scenario(name, args.runs, args.seed, args.steps, args.warmup, config)
        results.append(r)
        c, st, mc = r["compute_ms"], r["stage_ms_p50"], r["mean_counts"]
        cpu = r["cpu_ms"]
        print(f"{name:<11} {c['p50']:6.2f} {c['p95']:6.2f} {c['max']:6.2f} {cpu['p50']:6.2f} {cpu['p95']:6.2f} | "
              + " ".join(f"{st[s]:6.2f}" for s in STAGES[:-1])
              + f" | {mc['guards']:6.1f} {mc['connectors']:5.1f} {mc['trajectories']:5.2f} "
                f"{r['failures']:5d} {r['selected_id_switches']:6d}")
    print("(p50/p95/max: wall ms of one step; cpu50/cpu95: the planner thread's CPU ms; stage columns are per-stage p50 ms; counts are means per step;"
          " fail = steps without a trajectory)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"config": to_dict(config), "results": results}, fh, indent=2, default=str)
    return 0
