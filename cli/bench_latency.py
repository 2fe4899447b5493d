"""`gmpcc bench latency`: end-to-end latency of the running planner, detection to command.

    gmpcc bench latency [--method guidance|lmpcc] [--scenario random-8] [--seed 0]
                        [--launches 3] [--trials 50] [--interval 0.3] [--rates SERVICE=HZ,...]
                        [--json PATH]

Starts the services as `gmpcc demo` does (separate processes, Zenoh peers on loopback, a fresh
namespace), starts a mission on the scenario (its pedestrians detected at 20 Hz, the reference
path extended far ahead so the robot drives for the whole benchmark) and then, `--trials` times
(`--interval` s apart plus a uniform jitter of one MPCC period), adds to the detector's next
regular 20 Hz message the detection of a *marker*: a pedestrian with an id never used before,
6 m ahead of the robot and 4.5 m to its side (off the road: it changes the plans little). A new
pedestrian appears in a detector's message like that, so the figure is what a robot sees; the
services' tick phases relative to the detector's stream are what they settle to: locked to it
with `tick_on`, the default of the predictor, the guidance planner and the MPCC; set by each
process's start with `--set predictor.tick_on=schedule --set mpcc.tick_on=schedule` (and
`--set guidance.tick_on=schedule`).

Definition (all times are wall-clock receive times in this process, which is one loopback hop
from every service, like the services are from each other):

- t_det: the detections message with the marker is published (its stamp);
- t_pred: the first peds/predictions containing the marker's id arrives;
- t_cmd: the first mpcc/plan planned with those predictions or newer ones arrives (its
  `predictions_stamp_s` at or after theirs). The MPCC publishes the command of that tick just
  before the plan, so this is when the first command that accounts for the marker is out;
- `e2e` = t_cmd - t_det; `detection_to_predictions` = t_pred - t_det (the predictor's queueing
  and tick); `predictions_to_cmd` = t_cmd - t_pred (waiting for the MPCC's tick, its compute,
  one hop).
- with guidance also the chain through the guidance planner: t_guid, the first
  guidance/trajectories planned around those predictions or newer ones (its
  `predictions_stamp_s`); `e2e_via_guidance` = the first robot/cmd
  stamped at or after t_guid, minus t_det (a command of a tick that started inside the
  sub-millisecond difference between this process's and the MPCC's receive times is attributed
  one tick early or late).

On the fixed schedules (`tick_on: schedule`), each stage's wait is set by the phase between its
tick schedule and the stream it reads, fixed from its process's start: within one launch it
hardly varies, between launches it can be anywhere in one period. The services are therefore
started `--launches` times afresh and the trials pooled; `per_launch` in the JSON keeps each
launch's own figures.

A trial not complete within 2 s is counted in `lost`. Reports p50, p95, mean, min, max [ms] of
each, the services' timing table, and with --json the document (format gmpcc-bench-latency-1).
Exit code 0, 1 if fewer than half the trials completed, 2 bad arguments, 3 services failed.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from common.config import ConfigError, WorldConfig, load_yaml
from common.placement import LOCAL_PLACEMENT

MARKER_ID_BASE = 900_000_000    # far from the detector's ids and the predictor's anonymous ids
MARKER_AHEAD_M = 6.0
MARKER_SIDE_M = 4.5
TRIAL_TIMEOUT_S = 2.0
PATH_LENGTH_M = 1000.0          # the robot never reaches the end during a benchmark


def add_arguments(parser: argparse.ArgumentParser, kind: str = "latency") -> None:
    parser.add_argument("--method", choices=("guidance", "lmpcc"), default="guidance")
    parser.add_argument("--scenario", default="random-8", metavar="NAME|FILE",
                        help="pedestrians that load the planners (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=50,
                        help="markers per launch (default %(default)s)")
    parser.add_argument("--launches", type=int, default=3,
                        help="fresh starts of the services, pooled (default %(default)s): each "
                             "start has its own phase between the services' tick schedules")
    parser.add_argument("--interval", type=float, default=0.3, metavar="S",
                        help="time between markers, plus jitter (default %(default)s)")
    parser.add_argument("--warmup", type=float, default=2.0, metavar="S",
                        help="mission time before the first marker (default %(default)s)")
    parser.add_argument("--rates", default="", metavar="SERVICE=HZ,...",
                        help="tick rates over the placement's")
    parser.add_argument("--placement", default=str(LOCAL_PLACEMENT), metavar="FILE")
    parser.add_argument("--config", action="append", default=[], metavar="SERVICE=FILE")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="SERVICE.KEY=VALUE")
    parser.add_argument("--factory", action="append", default=[],
                        metavar="SERVICE=MODULE:FUNCTION")
    parser.add_argument("--world", default=None, metavar="FILE")
    parser.add_argument("--ready-timeout", type=float, default=120.0, metavar="S")
    parser.add_argument("--log-dir", default=None, metavar="DIR")
    parser.add_argument("--json", metavar="PATH", help="write the results here")


def _stats_ms(samples_s: list[float]) -> dict:
    x = np.asarray(samples_s, dtype=float) * 1e3
    if x.size == 0:
        return {"p50": None, "p95": None, "mean": None, "min": None, "max": None, "count": 0}
    p50, p95 = np.percentile(x, [50, 95])
    return {"p50": float(p50), "p95": float(p95), "mean": float(x.mean()), "min": float(x.min()),
            "max": float(x.max()), "count": int(x.size)}


@dataclasses.dataclass
class Trial:
    marker_id: int
    t_det: float
    t_pred: float | None = None
    pred_stamp: float | None = None   # stamp of the first predictions with the marker
    t_guid: float | None = None
    t_cmd: float | None = None
    t_cmd_guid: float | None = None

    def complete(self, with_guidance: bool) -> bool:
        return self.t_cmd is not None and (not with_guidance or self.t_cmd_guid is not None)


class LatencyTracker:
    """Follows each marker through predictions, guidance and commands (arrival times in)."""

    def __init__(self, with_guidance: bool):
        self.with_guidance = with_guidance
        self.trials: list[Trial] = []
        self.open: list[Trial] = []
        self.lost = 0

    def start(self, trial: Trial) -> None:
        self.trials.append(trial)
        self.open.append(trial)

    def predictions(self, ids: np.ndarray, stamp_s: float, t_rx: float) -> None:
        present = set(int(i) for i in ids)
        for tr in self.open:
            if tr.t_pred is None and tr.marker_id in present and t_rx >= tr.t_det:
                tr.t_pred, tr.pred_stamp = t_rx, stamp_s

    def guidance(self, predictions_stamp_s: float, t_rx: float) -> None:
        for tr in self.open:
            if (tr.pred_stamp is not None and tr.t_guid is None
                    and predictions_stamp_s >= tr.pred_stamp):
                tr.t_guid = t_rx

    def plan(self, predictions_stamp_s: float, t_rx: float) -> None:
        for tr in self.open:
            if (tr.pred_stamp is not None and tr.t_cmd is None
                    and predictions_stamp_s >= tr.pred_stamp):
                tr.t_cmd = t_rx

    def command(self, stamp_s: float, t_rx: float) -> None:
        for tr in self.open:
            if tr.t_guid is not None and tr.t_cmd_guid is None and stamp_s >= tr.t_guid:
                tr.t_cmd_guid = t_rx

    def expire(self, now_s: float) -> None:
        keep = []
        for tr in self.open:
            if tr.complete(self.with_guidance):
                continue
            if now_s - tr.t_det > TRIAL_TIMEOUT_S:
                self.lost += 1
                continue
            keep.append(tr)
        self.open = keep

    def results(self) -> dict:
        done = [t for t in self.trials if t.t_cmd is not None]
        out = {
            "e2e": _stats_ms([t.t_cmd - t.t_det for t in done]),
            "detection_to_predictions": _stats_ms([t.t_pred - t.t_det for t in done]),
            "predictions_to_cmd": _stats_ms([t.t_cmd - t.t_pred for t in done]),
        }
        if self.with_guidance:
            g = [t for t in self.trials if t.t_cmd_guid is not None]
            out["predictions_to_guidance"] = _stats_ms([t.t_guid - t.t_pred for t in g])
            out["e2e_via_guidance"] = _stats_ms([t.t_cmd_guid - t.t_det for t in g])
        return out



def _decoded(tap, msg_type: type) -> tuple[list, int]:
    """The tap's new samples decoded as `msg_type`, each with its receive time [s], and the
    number that did not decode (counted, not fatal: the benchmark goes on)."""
    from common import codec

    out, errors = [], 0
    for _key, payload, t_rx in tap.take():
        try:
            out.append((codec.decode(payload, expected=msg_type), t_rx))
        except codec.DecodeError:
            errors += 1
    return out, errors

def measure(group, link, scenario, seed: int, *, trials: int, interval_s: float,
            warmup_s: float, world: WorldConfig, ready_timeout_s: float,
            stop_event: threading.Event, with_guidance: bool) -> dict:
    """Run the mission with markers and return {latency_ms, services, ...} (see module doc)."""
    from common import keys
    from common.messages import (GuidanceTrajectories, MpccPlan, PedestrianDetections,
                                 PedestrianPredictions, RobotState, ServiceDiagnostics,
                                 VelocityCommand)
    from orchestration.diagnostics import DiagCollector
    from orchestration.mission import wait_ready

    diag = DiagCollector()
    watch = link.liveliness()
    diag_inbox = link.subscribe(f"{keys.DIAG_PREFIX}/**", ServiceDiagnostics)
    states = link.subscribe(keys.ROBOT_STATE, RobotState)
    pred_tap = link.tap(keys.PEDS_PREDICTIONS)
    cmd_tap = link.tap(keys.ROBOT_CMD) if with_guidance else None
    plan_tap = link.tap(keys.MPCC_PLAN)
    guid_tap = link.tap(keys.GUIDANCE_TRAJECTORIES) if with_guidance else None
    publish_det = link.publisher(keys.PEDS_DETECTIONS)
    publish_mission = link.publisher(keys.MISSION_GOAL)
    ready_s = wait_ready(group, link, diag, timeout_s=ready_timeout_s, watch=watch,
                         diag_inbox=diag_inbox, stop_event=stop_event)

    peds = scenario.instantiate(seed)
    ids = np.arange(peds.count, dtype=np.int64)
    rng = np.random.default_rng([seed, 4242])
    tracker = LatencyTracker(with_guidance)
    mpcc_period_s = 1.0 / (group.specs["mpcc"].rate_hz or 20.0)
    det_period_s = 0.05
    t0 = time.time()
    mission = scenario.mission(world.v_ref_mps, t0, f"latency-{t0:.3f}")
    next_det, next_path = t0, t0
    next_marker = t0 + warmup_s
    markers = 0
    robot_xy = np.zeros(2)
    decode_errors = 0
    last_poll = t0
    while not stop_event.is_set():
        now = time.time()
        if now >= next_det:
            det_ids, det_xy = ids, peds.detect(now - t0)
            if markers < trials and now >= next_marker:
                for s in states.take():
                    robot_xy = np.array([s.x_m, s.y_m])
                marker_id = MARKER_ID_BASE + markers
                det_ids = np.append(ids, np.int64(marker_id))
                det_xy = np.vstack([det_xy, [robot_xy[0] + MARKER_AHEAD_M, MARKER_SIDE_M]])
                tracker.start(Trial(marker_id, now))
                markers += 1
                next_marker = now + interval_s + rng.uniform(0.0, mpcc_period_s)
            publish_det(PedestrianDetections(stamp_s=now, ids=det_ids, positions_m=det_xy))
            next_det += det_period_s * max(1, math.floor((now - next_det) / det_period_s) + 1)
        if now >= next_path:
            publish_mission(mission)   # repeated: the bridge answers and changes nothing
            next_path += 1.0
        # arrivals, in stream order: predictions before guidance before commands (a later
        # stage's message is only matched against an earlier stage's arrival time)
        if any(tr.t_pred is None for tr in tracker.open):
            preds, errors = _decoded(pred_tap, PedestrianPredictions)
            decode_errors += errors
            for p, t_rx in preds:
                tracker.predictions(p.ids, float(p.stamp_s), t_rx)
        else:
            pred_tap.take()   # nothing to look for: do not decode
        if guid_tap is not None:
            guids, errors = _decoded(guid_tap, GuidanceTrajectories)
            decode_errors += errors
            for g, t_rx in guids:
                tracker.guidance(float(g.predictions_stamp_s), t_rx)
        plans, errors = _decoded(plan_tap, MpccPlan)
        decode_errors += errors
        for plan, t_rx in plans:
            tracker.plan(float(plan.predictions_stamp_s), t_rx)
        if cmd_tap is not None:
            cmds, errors = _decoded(cmd_tap, VelocityCommand)
            decode_errors += errors
            for c, t_rx in cmds:
                tracker.command(float(c.stamp_s), t_rx)
        tracker.expire(time.time())
        diag.add(diag_inbox.take())
        if now - last_poll > 0.5:
            last_poll = now
            group.check_running()
        if markers >= trials and not tracker.open:
            break
        due = min(next_det, next_path)
        # wake for the next publication, or every 10 ms to read arrivals (their times are
        # taken on arrival, not here, so reading late does not bias the figures)
        stop_event.wait(min(max(0.0, due - time.time()), 0.01))
    end = time.time()
    diag.add(diag_inbox.take())
    return {
        "latency_ms": tracker.results(),
        "trials": markers, "completed": sum(t.t_cmd is not None for t in tracker.trials),
        "lost": tracker.lost, "decode_errors": decode_errors, "ready_s": ready_s,
        "mission_s": end - t0, "services": diag.summary(since_s=t0, until_s=end),
        "tracker": tracker,
    }


def _launch(plan, scenario, args, world, stop: threading.Event, log_dir: Path) -> dict:
    """One launch of the services (fresh processes, ports and namespace) and its trials."""
    from common.runtime.client import Client
    from orchestration.processes import ServiceGroup, fresh_namespace, loopback_plan

    namespace = fresh_namespace("lat")
    specs, me = loopback_plan(plan["names"], rates_hz=plan["rates_hz"], configs=plan["configs"],
                              options=plan["options"], factories=plan["factories"],
                              world=args.world)
    group = ServiceGroup(specs, namespace, log_dir)
    with Client(group.client_options(listen=(me,)), namespace) as link:
        try:
            group.start()
            res = measure(group, link, scenario, args.seed, trials=args.trials,
                          interval_s=args.interval, warmup_s=args.warmup, world=world,
                          ready_timeout_s=args.ready_timeout, stop_event=stop,
                          with_guidance="guidance" in plan["names"])
        finally:
            group.stop()
    res["namespace"] = namespace
    return res


def _print_latency(lat: dict) -> None:
    print(f"{'LATENCY [ms]':<28}{'P50':>8}{'P95':>8}{'MEAN':>8}{'MIN':>8}{'MAX':>8}{'N':>6}")
    for name, st in lat.items():
        if st["count"]:
            print(f"{name:<28}{st['p50']:8.1f}{st['p95']:8.1f}{st['mean']:8.1f}{st['min']:8.1f}"
                  f"{st['max']:8.1f}{st['count']:6d}")
        else:
            print(f"{name:<28}{'-':>8}{'-':>8}{'-':>8}{'-':>8}{'-':>8}{0:6d}")


def _service_rows(services: dict, names: list[str]) -> dict:
    return {n: {k: services[n][k] for k in ("pid", "host", "target_hz", "rate_hz", "compute_ms",
                                            "overruns", "rejected", "ticks")}
            for n in names if n in services}


def run(args: argparse.Namespace, kind: str = "latency") -> int:
    from cli.demo import plan_services, timing_table
    from orchestration.processes import OrchestraError
    from sim.scenarios import load_scenario

    try:
        if args.trials < 1 or not args.interval > 0 or args.launches < 1:
            raise ConfigError("--trials/--interval/--launches",
                              "need at least one trial and launch, and interval > 0")
        base = load_scenario(args.scenario)
        scenario = dataclasses.replace(
            base, reference_path=[(0.0, 0.0), (PATH_LENGTH_M, 0.0)],
            time_limit_s=min(3600.0, args.warmup + args.trials * (args.interval + 0.1) + 60.0))
        world = load_yaml(WorldConfig, args.world) if args.world else WorldConfig()
        world = dataclasses.replace(world, road_width_m=scenario.road_width_m)
        plan = plan_services(args.method, scenario, world, placement=args.placement,
                             rates=args.rates, configs=args.config, factories=args.factory,
                             overrides=args.overrides)
    except ConfigError as exc:
        print(f"gmpcc bench latency: {exc}", file=sys.stderr)
        return 2

    keep_logs = args.log_dir is not None
    log_root = Path(args.log_dir) if keep_logs else Path(tempfile.mkdtemp(prefix="gmpcc-lat-"))
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    print(f"gmpcc bench latency: {args.method}, {base.name} seed {args.seed}, {args.launches} "
          f"launch(es) x {args.trials} trials every ~{args.interval:g} s", file=sys.stderr,
          flush=True)
    launches = []
    try:
        for i in range(args.launches):
            if stop.is_set():
                break
            res = _launch(plan, scenario, args, world, stop, log_root / f"launch{i}")
            launches.append(res)
            e2e = res["latency_ms"]["e2e"]
            print(f"gmpcc bench latency: launch {i + 1}/{args.launches} ({res['namespace']}): "
                  f"e2e p50 {e2e['p50'] or float('nan'):.1f} ms, predictions->cmd p50 "
                  f"{res['latency_ms']['predictions_to_cmd']['p50'] or float('nan'):.1f} ms",
                  file=sys.stderr, flush=True)
    except OrchestraError as exc:
        print(f"gmpcc bench latency: {exc}\nlogs kept in {log_root}", file=sys.stderr)
        return 3
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if not launches:
        print("gmpcc bench latency: interrupted", file=sys.stderr)
        return 3

    pooled = LatencyTracker("guidance" in plan["names"])
    for res in launches:
        pooled.trials += res["tracker"].trials
    lat = pooled.results()
    trials = sum(r["trials"] for r in launches)
    completed = sum(r["completed"] for r in launches)
    lost = sum(r["lost"] for r in launches)
    _print_latency(lat)
    print(f"launches {len(launches)}, trials {trials}, completed {completed}, lost {lost}")
    services = _service_rows(launches[-1]["services"], plan["names"])
    print(timing_table(services))
    if args.json:
        doc = {
            "format": "gmpcc-bench-latency-1",
            "definition": ("e2e = receive time of the first robot/cmd stamped at or after the "
                           "arrival of the first peds/predictions containing a new marker id, "
                           "minus the marker detection's publication time; pooled over "
                           "launches (each launch has its own phase between the services' tick "
                           "schedules); see common/commands/bench_latency.py"),
            "method": args.method, "scenario": base.name, "seed": args.seed,
            "interval_s": args.interval, "launches": len(launches),
            "rates_hz": {n: s["target_hz"] for n, s in services.items()},
            "latency_ms": lat, "trials": trials, "completed": completed, "lost": lost,
            "per_launch": [{"namespace": r["namespace"], "latency_ms": r["latency_ms"],
                            "trials": r["trials"], "completed": r["completed"], "lost": r["lost"],
                            "ready_s": r["ready_s"], "mission_s": r["mission_s"],
                            "decode_errors": r["decode_errors"],
                            "services": _service_rows(r["services"], plan["names"])}
                           for r in launches],
            "services": services,
        }
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if not keep_logs:
        shutil.rmtree(log_root, ignore_errors=True)
    return 0 if completed >= trials / 2 else 1
