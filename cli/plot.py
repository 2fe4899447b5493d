"""`gmpcc plot`: figures of bench results, of one lockstep run, and of the guidance planner.

    gmpcc plot results.json [--out PNG]                   task duration and compute distributions
    gmpcc plot --run SCENARIO --seed N [--method M] [--out PNG]      one run, top view (Fig. 5)
    gmpcc plot --guidance --scenario NAME --seed N --time T [--out PNG]   guidance debug at time T
    gmpcc plot --mcap FILE.mcap [--out PNG]      a recording: top view, state-time, compute time
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.config import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", nargs="?", help="a bench JSON (gmpcc bench --json)")
    parser.add_argument("--run", metavar="SCENARIO", help="run this scenario (name or file) once and draw it")
    parser.add_argument("--guidance", action="store_true",
                        help="draw the guidance planner's state-time view at --time")
    parser.add_argument("--mcap", metavar="FILE", help="draw a recording (gmpcc record)")
    parser.add_argument("--scenario", help="scenario of --guidance (name or file)")
    parser.add_argument("--seed", type=int, default=0, help="the run's seed")
    parser.add_argument("--method", default="lmpcc", help="method of --run (lmpcc, guidance, orca)")
    parser.add_argument("--time", type=float, default=None, metavar="T_S",
                        help="simulated time [s] at which --guidance draws the planner")
    parser.add_argument("--oracle-predictions", action="store_true",
                        help="true constant-velocity futures instead of the Kalman predictor")
    parser.add_argument("--plans-every", type=int, default=0, metavar="N",
                        help="--run: also draw every N-th MPCC plan")
    parser.add_argument("--out", help="output PNG (default: derived from the inputs)")


def run(args) -> int:
    modes = sum([bool(args.results), bool(args.run), bool(args.guidance), bool(args.mcap)])
    if modes != 1:
        print("gmpcc plot: give exactly one of RESULTS.json, --run SCENARIO, --guidance or "
              "--mcap FILE", file=sys.stderr)
        return 2
    try:
        if args.mcap:
            return _plot_mcap(args)
        if args.results:
            return _plot_results(args)
        if args.run:
            return _plot_run(args)
        return _plot_guidance(args)
    except ConfigError as exc:
        print(f"gmpcc plot: error: {exc}", file=sys.stderr)
        return 2


def _plot_results(args) -> int:
    from sim.plots import plot_bench

    path = Path(args.results)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        print(f"gmpcc plot: error: cannot read {path}: {exc}", file=sys.stderr)
        return 2
    if "results" not in doc:
        print(f"gmpcc plot: error: {path} is not a gmpcc bench JSON (no 'results')", file=sys.stderr)
        return 2
    out = plot_bench(doc, args.out or path.with_suffix(".png"))
    print(out)
    return 0


def _plot_mcap(args) -> int:
    from record.mcap_log import RecordingError, read_recording
    from record.plots import plot_recording

    try:
        rec = read_recording(args.mcap)
    except RecordingError as exc:
        print(f"gmpcc plot: error: {exc}", file=sys.stderr)
        return 2
    out = plot_recording(rec, args.out or Path(args.mcap).with_suffix(".png"),
                         every=args.plans_every or 10)
    print(out)
    return 0


def _options(args, record_stride: int = 0):
    from sim.lockstep import SimOptions
    return SimOptions(oracle_predictions=args.oracle_predictions, record_stride=record_stride)


def _plot_run(args) -> int:
    from sim.lockstep import run_once
    from common.registry import MethodUnavailable
    from sim.plots import plot_run
    from sim.scenarios import load_scenario

    scenario = load_scenario(args.run)
    try:
        result, sim = run_once(scenario, args.method, args.seed,
                               options=_options(args, args.plans_every))
    except MethodUnavailable as exc:
        print(f"gmpcc plot: error: {exc}", file=sys.stderr)
        return 2
    sim.close()
    out = args.out or f"run-{scenario.name}-{args.method}-seed{args.seed}.png"
    plot_run(result, out)
    rec = result.record
    print(f"{out}: {rec.outcome}, duration {rec.duration_s} s, min clearance "
          f"{rec.min_clearance_m:.3f} m, collided {rec.collided}")
    return 0


def _plot_guidance(args) -> int:
    from sim.lockstep import run_once
    from common.registry import MethodUnavailable
    from sim.plots import plot_guidance
    from sim.scenarios import load_scenario

    if not args.scenario or args.time is None:
        print("gmpcc plot: --guidance needs --scenario NAME and --time T_S", file=sys.stderr)
        return 2
    scenario = load_scenario(args.scenario)
    try:
        # the planner fills its debug data only when asked (it costs time in a bench)
        result, sim = run_once(scenario, "guidance", args.seed, options=_options(args),
                               overrides={"guidance": {"debug": True}}, stop_at_s=args.time)
    except MethodUnavailable as exc:
        print(f"gmpcc plot: error: {exc}", file=sys.stderr)
        return 2
    debug = guidance_debug(sim.nodes["guidance"])
    sim.close()
    if debug is None:
        print("gmpcc plot: error: the guidance node kept no debug data (did it run before --time?)",
              file=sys.stderr)
        return 2
    out = args.out or f"guidance-{scenario.name}-seed{args.seed}-t{args.time:g}.png"
    plot_guidance(debug, out, title=f"guidance planner, {scenario.name} seed {args.seed}, "
                                    f"t = {result.times_s[-1]:.2f} s")
    print(out)
    return 0


def guidance_debug(node):
    """The debug data of the guidance node's newest result (`node.last_result.debug`)."""
    for attr in ("last_result", "result"):
        res = getattr(node, attr, None)
        if res is not None and getattr(res, "debug", None) is not None:
            return res.debug
    return getattr(node, "last_debug", None)
