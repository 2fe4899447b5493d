"""`gmpcc bench safety`: the cost of the robot bridge's safety layer per bridge tick.

The robot bridge node (services/robot_bridge/node.py, the code the service runs) on the
in-process bus in simulated time at its rate, with `--peds` pedestrians of a random scenario
(default 32 on the 25 m x 6 m road, 0.7 m/s) whose constant-velocity predictions and detections
arrive at 20 Hz, commanded at 20 Hz by one of two commanders:

- `follow`: a planner stand-in, blind to pedestrians: the preferred speed along the road, steering
  back to its centre line (the layer passes most ticks, and slows or stops the rest);
- `rogue`: full speed with a full turn (the layer intervenes on most ticks, evaluating every
  candidate input).

Each run restarts the robot at the road's start, the road given as its mission (end 'pass'); the
run's seed draws the pedestrians. Reported:
the layer's work in a tick (reading the pedestrians, the check) in wall time and in the bridge
thread's CPU time [ms] (on a shared machine wall time includes waiting for a core), p50 / p95 /
max, over all ticks and split into ticks it passed and ticks it intervened on, beside the
bridge's period (20 ms at 50 Hz).
"""
from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np

from common import keys
from common.config import WorldConfig
from common.messages import PedestrianDetections, PedestrianPredictions, VelocityCommand
from common.runtime.node import Bus, BusContext
from sim.metrics import timing_stats

COMMANDERS = ("follow", "rogue")


def add_arguments(parser, kind: str) -> None:
    parser.add_argument("--peds", type=int, default=32, help="pedestrians (default %(default)s)")
    parser.add_argument("--runs", type=int, default=5,
                        help="runs per commander (seeds S, S+1, ...)")
    parser.add_argument("--seed", type=int, default=0, help="base seed S")
    parser.add_argument("--seconds", type=float, default=15.0, help="simulated seconds per run")
    parser.add_argument("--commanders", default="follow,rogue",
                        help=f"comma-separated: {', '.join(COMMANDERS)}")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON")


def _command(commander: str, state, world: WorldConfig, t: float) -> VelocityCommand:
    r = world.robot
    if commander == "rogue":
        return VelocityCommand(stamp_s=t, v_mps=r.v_max_mps, omega_radps=r.omega_max_radps,
                               accel_mps2=r.accel_max_mps2)
    v_ref = world.v_ref_mps
    accel = float(np.clip(2.0 * (v_ref - state.v_mps), r.accel_min_mps2, r.accel_max_mps2))
    omega = float(np.clip(-1.0 * state.y_m - 2.0 * math.sin(state.heading_rad),
                          -r.omega_max_radps, r.omega_max_radps))
    return VelocityCommand(stamp_s=t, v_mps=v_ref, omega_radps=omega, accel_mps2=accel)


def run_one(commander: str, peds_count: int, seed: int, seconds: float) -> dict:
    """One run; returns the per-tick safety times [ms] and whether the layer intervened."""
    from services.robot_bridge.node import build_node
    from sim.scenarios import BENCHMARK_BRIDGE_OPTIONS, scenario_from_dict

    world = WorldConfig()
    scenario = scenario_from_dict({"name": f"random-{peds_count}",
                                   "random": {"count": peds_count}, "time_limit_s": seconds})
    peds = scenario.instantiate(seed)
    bus = Bus()
    node = build_node(world=world, **BENCHMARK_BRIDGE_OPTIONS)
    ctx = BusContext(node, bus)
    states = []
    bus.subscribe(keys.ROBOT_STATE, states.append)
    # the road as the mission (the bridge moves the robot only on one), taken at the first tick
    bus.publish(keys.MISSION_GOAL, dataclasses.replace(
        scenario.mission(world.v_ref_mps), time_limit_s=max(seconds, 1.0) + 60.0))
    ids = np.arange(peds.count, dtype=np.int64)
    period_s = 1.0 / node.rate_hz
    ms, cpu_ms, intervened = [], [], []
    for k in range(int(round(seconds / period_s))):
        t = round(k * period_s, 9)
        if k % round(0.05 / period_s) == 0:     # 20 Hz: detections, predictions, a command
            bus.publish(keys.PEDS_DETECTIONS, PedestrianDetections(t, ids, peds.detect(t)))
            fut = peds.futures(t, 0.05, 40)
            bus.publish(keys.PEDS_PREDICTIONS, PedestrianPredictions(
                t, 0.05, world.pedestrian_radius_m, ids, fut, peds.velocities_mps.copy(),
                np.zeros(fut.shape[:2] + (2, 2))))
            if states:
                bus.publish(keys.ROBOT_CMD, _command(commander, states[-1], world, t))
        checks = len(node.safety_ms)
        before = node.safety_interventions
        ctx.tick(t)
        if len(node.safety_ms) > checks or len(node.safety_ms) == node.safety_ms.maxlen:
            ms.append(node.safety_ms[-1])
            cpu_ms.append(node.safety_cpu_ms[-1])
            intervened.append(node.safety_interventions > before)
    return {"ms": ms, "cpu_ms": cpu_ms, "intervened": intervened}


def run(args, kind: str) -> int:
    commanders = [c.strip() for c in args.commanders.split(",") if c.strip()]
    for c in commanders:
        if c not in COMMANDERS:
            print(f"gmpcc bench safety: unknown commander {c!r} (one of {', '.join(COMMANDERS)})")
            return 2
    results = {}
    t0 = time.perf_counter()
    print(f"safety bench: {args.peds} pedestrians, {args.runs} runs x {args.seconds:g} s per "
          f"commander, the bridge at 50 Hz (period 20 ms); ms of the layer per tick, wall "
          f"and the bridge thread's CPU")
    print(f"{'commander':<12} {'ticks':>6} {'interv.':>8} | {'p50':>6} {'p95':>6} {'max':>6} "
          f"| passed p50/max | intervened p50/max")
    for commander in commanders:
        ms, cpu, flags = [], [], []
        for i in range(args.runs):
            out = run_one(commander, args.peds, args.seed + i, args.seconds)
            ms += out["ms"]
            cpu += out["cpu_ms"]
            flags += out["intervened"]
        ms_a, cpu_a, fl = np.asarray(ms), np.asarray(cpu), np.asarray(flags, bool)
        r = {"all": timing_stats(ms_a), "passed": timing_stats(ms_a[~fl]),
             "intervened": timing_stats(ms_a[fl]),
             "cpu_all": timing_stats(cpu_a), "cpu_passed": timing_stats(cpu_a[~fl]),
             "cpu_intervened": timing_stats(cpu_a[fl]),
             "intervened_share": float(fl.mean()) if fl.size else 0.0}
        results[commander] = r
        fmt = lambda s: f"{s['p50']:.3f}/{s['max']:.3f}" if s["count"] else "-"
        for label, prefix in (("wall", ""), ("cpu", "cpu_")):
            a = r[f"{prefix}all"]
            print(f"{commander + ' ' + label:<12} {a['count']:>6} "
                  f"{100 * r['intervened_share']:>7.1f}% | "
                  f"{a['p50']:6.3f} {a['p95']:6.3f} {a['max']:6.3f} "
                  f"| {fmt(r[prefix + 'passed']):>14} | {fmt(r[prefix + 'intervened']):>18}")
    print(f"({time.perf_counter() - t0:.1f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"peds": args.peds, "runs": args.runs, "seconds": args.seconds,
                       "seed": args.seed, "bridge_period_ms": 20.0, "results": results}, fh,
                      indent=2)
    return 0
