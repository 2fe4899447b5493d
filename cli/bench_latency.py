"""`gmpcc bench latency`: end-to-end latency of the running planner, detection to command.

    gmpcc bench latency [--method guidance|lmpcc] [--scenario random-8] [--seed 0]
                        [--launches 3] [--trials 50] [--interval 0.3] [--rates SERVICE=HZ,...]
                        [--json PATH] [--secure | --ros2]

Starts the services as `gmpcc demo` does (separate processes, Zenoh peers on loopback, a fresh
namespace), starts a mission on the scenario (its pedestrians detected at 20 Hz, the reference
path extended far ahead so the robot drives for the whole benchmark) and then, `--trials` times
(`--interval` s apart plus a uniform jitter of one MPCC period), adds to the detector's next
regular 20 Hz message the detection of a *marker*: a pedestrian with an id never used before,
6 m ahead of the robot and 4.5 m to its side (off the road: it changes the plans little). A new
pedestrian appears in a detector's message like that, so the figure is what a robot sees; the
services' tick phases relative to the detector's stream are what they settle to: locked to it
with `tick_on`, the default of the predictor, the guidance planner and the MPCC (which ticks on
the predictions and, while guidance comes, the guidance planned around them:
`tick_on: [predictions, guidance]`); set by each process's start with `--set
predictor.tick_on=schedule --set mpcc.tick_on=schedule` (and `--set guidance.tick_on=schedule`),
or `--set mpcc.tick_on=predictions` for an MPCC that ticks on the predictions alone.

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
  `predictions_stamp_s`); t_cmd_guid, the first mpcc/plan that held that guidance or a newer one
  (its `guidance_stamp_s` at or after that guidance's stamp: the command of its tick followed
  it, or, had it been too old, fell back to the reference path); `e2e_via_guidance` = t_cmd_guid
  - t_det, `predictions_to_guidance` = t_guid - t_pred, `guidance_to_cmd` = t_cmd_guid - t_guid.

On the fixed schedules (`tick_on: schedule`), each stage's wait is set by the phase between its
tick schedule and the stream it reads, fixed from its process's start: within one launch it
hardly varies, between launches it can be anywhere in one period. The services are therefore
started `--launches` times afresh and the trials pooled; `per_launch` in the JSON keeps each
launch's own figures.

With `--ros2` (the ros2 extra) the same runs through ROS 2: the robot bridge drives a
simulated ROS 2 base in this process (`driver: ros2`; cmd_vel / odom, common/ros2/bench.py),
the ROS 2 gateway runs beside the services, and the detections go out on ROS 2 (the scenario's
pedestrians as a PoseArray, untracked; marker i as a PoseStamped on the gateway's i-th tracked
topic, so that its id is i). `e2e_cmd_vel` = t_cmd_vel - t_det, t_cmd_vel the first cmd_vel
the base receives at or after t_cmd (the bridge sends the command at its next 50 Hz tick);
`cmd_to_cmd_vel` = t_cmd_vel - t_cmd.

A trial not complete within 2 s is counted in `lost`. Reports p50, p95, mean, min, max [ms] of
each, the services' timing table, and with --json the document (format gmpcc-bench-latency-1).
Exit code 0, 1 if fewer than half the trials completed, 2 bad arguments, 3 services failed.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from cli.demo import METHODS, add_mission_arguments, mission_setup, timing_table
from cli.signals import stop_on_signals
from common.config import ConfigError, WorldConfig
from common.ros2 import Ros2Unavailable
from common.stats import summary

MARKER_ID_BASE = 900_000_000    # far from the detector's ids and the predictor's anonymous ids
MARKER_AHEAD_M = 6.0
MARKER_SIDE_M = 4.5
TRIAL_TIMEOUT_S = 2.0
PATH_LENGTH_M = 1000.0          # the robot never reaches the end during a benchmark


def add_arguments(parser: argparse.ArgumentParser, kind: str = "latency") -> None:
    parser.add_argument("--method", choices=METHODS, default="guidance")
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
    add_mission_arguments(parser)
    parser.add_argument("--json", metavar="PATH", help="write the results here")
    parser.add_argument("--secure", action="store_true",
                        help="TLS only under the access rules (docs/security.md), certificates "
                             "made in a temporary folder")
    parser.add_argument("--ros2", action="store_true",
                        help="through ROS 2 (the ros2 extra): the robot bridge on a simulated "
                             "ROS 2 base (driver: ros2), detections published on ROS 2 into the "
                             "ROS 2 gateway; adds e2e_cmd_vel, detection -> first cmd_vel")


def _stats_ms(samples_s: list[float]) -> dict:
    """p50, p95, mean, min, max [ms] and count of latencies [s] (None each without samples)."""
    return summary(samples_s, ("p50", "p95", "mean", "min", "max", "count"), scale=1e3,
                   empty=None)


@dataclasses.dataclass
class Trial:
    marker_id: int
    t_det: float
    t_pred: float | None = None
    pred_stamp: float | None = None   # stamp of the first predictions with the marker
    t_guid: float | None = None
    guid_stamp: float | None = None   # stamp of the first guidance planned around them
    t_cmd: float | None = None
    t_cmd_guid: float | None = None
    t_cmd_vel: float | None = None    # --ros2: the first cmd_vel on ROS 2 at or after t_cmd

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

    def guidance(self, predictions_stamp_s: float, stamp_s: float, t_rx: float) -> None:
        for tr in self.open:
            if (tr.pred_stamp is not None and tr.t_guid is None
                    and predictions_stamp_s >= tr.pred_stamp):
                tr.t_guid, tr.guid_stamp = t_rx, stamp_s

    def plan(self, predictions_stamp_s: float, t_rx: float,
             guidance_stamp_s: float = -1.0) -> None:
        for tr in self.open:
            if (tr.pred_stamp is not None and tr.t_cmd is None
                    and predictions_stamp_s >= tr.pred_stamp):
                tr.t_cmd = t_rx
            if (tr.guid_stamp is not None and tr.t_cmd_guid is None
                    and guidance_stamp_s >= tr.guid_stamp):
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
            out["guidance_to_cmd"] = _stats_ms([t.t_cmd_guid - t.t_guid for t in g])
            out["e2e_via_guidance"] = _stats_ms([t.t_cmd_guid - t.t_det for t in g])
        v = [t for t in done if t.t_cmd_vel is not None]
        if v:
            out["e2e_cmd_vel"] = _stats_ms([t.t_cmd_vel - t.t_det for t in v])
            out["cmd_to_cmd_vel"] = _stats_ms([t.t_cmd_vel - t.t_cmd for t in v])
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
            stop_event: threading.Event, with_guidance: bool, ros=None) -> dict:
    """Run the mission with markers and return {latency_ms, services, ...} (see module doc)."""
    from common import keys
    from common.messages import GuidanceTrajectories, MpccPlan, PedestrianPredictions
    from orchestration.mission import run_mission

    pred_tap = link.tap(keys.PEDS_PREDICTIONS)
    plan_tap = link.tap(keys.MPCC_PLAN)
    guid_tap = link.tap(keys.GUIDANCE_TRAJECTORIES) if with_guidance else None
    rng = np.random.default_rng([seed, 4242])
    tracker = LatencyTracker(with_guidance)
    mpcc_period_s = 1.0 / (group.specs["mpcc"].rate_hz or 20.0)
    marks = {"count": 0, "next_t_s": warmup_s, "robot_xy_m": np.zeros(2), "decode_errors": 0}

    def marker(t_s: float, stamp_s: float, robot_xy_m):
        """The next marker (ahead of the robot, off the road), when one is due."""
        if marks["count"] >= trials or t_s < marks["next_t_s"]:
            return None
        if robot_xy_m is not None:
            marks["robot_xy_m"] = robot_xy_m
        # over ROS 2 marker i is the tracked person of the gateway's i-th tracked topic
        marker_id = (0 if ros is not None else MARKER_ID_BASE) + marks["count"]
        tracker.start(Trial(marker_id, stamp_s))
        marks["count"] += 1
        marks["next_t_s"] = t_s + interval_s + rng.uniform(0.0, mpcc_period_s)
        return ([marker_id], [[marks["robot_xy_m"][0] + MARKER_AHEAD_M, MARKER_SIDE_M]])

    def decoded(tap, msg_type):
        out, errors = _decoded(tap, msg_type)
        marks["decode_errors"] += errors
        return out

    def arrivals(_t_s: float) -> bool:
        """Follow the markers' arrivals; true once every marker is complete or lost."""
        # in stream order: predictions before guidance before plans (a later stage's
        # message is only matched against an earlier stage's)
        if any(tr.t_pred is None for tr in tracker.open):
            for p, t_rx in decoded(pred_tap, PedestrianPredictions):
                tracker.predictions(p.ids, float(p.stamp_s), t_rx)
        else:
            pred_tap.take()   # nothing to look for: do not decode
        if guid_tap is not None:
            for g, t_rx in decoded(guid_tap, GuidanceTrajectories):
                tracker.guidance(float(g.predictions_stamp_s), float(g.stamp_s), t_rx)
        for plan, t_rx in decoded(plan_tap, MpccPlan):
            tracker.plan(float(plan.predictions_stamp_s), t_rx, float(plan.guidance_stamp_s))
        tracker.expire(time.time())
        return marks["count"] >= trials and not tracker.open

    # wake every 10 ms to read arrivals (their times are taken on arrival, not here, so
    # reading late does not bias the figures)
    mission = run_mission(group, link, scenario, seed, world=world,
                          ready_timeout_s=ready_timeout_s, stop_event=stop_event,
                          on_step=arrivals, extra_detections=marker, poll_s=0.01,
                          with_ids=ros is None, publish_detections=None if ros is None else
                          (lambda d: ros.publish_detections(d.stamp_s, d.ids, d.positions_m)))
    if ros is not None:
        time.sleep(0.1)   # the last commands' way to the base
        for tr in tracker.trials:
            if tr.t_cmd is not None:
                tr.t_cmd_vel = ros.first_cmd_after(tr.t_cmd)
    return {
        "latency_ms": tracker.results(),
        "trials": marks["count"], "completed": sum(t.t_cmd is not None for t in tracker.trials),
        "lost": tracker.lost, "decode_errors": marks["decode_errors"],
        "ready_s": mission.ready_s, "mission_s": mission.end_s - mission.t0_s,
        "services": mission.services, "tracker": tracker,
    }


def _launch(plan, scenario, args, world, stop: threading.Event, log_dir: Path,
            certs: str | None = None) -> dict:
    """One launch of the services (fresh processes, ports and namespace) and its trials."""
    from common.runtime.client import harness_client
    from common.security import HARNESS_IDENTITIES
    from orchestration.processes import ServiceGroup, fresh_namespace, loopback_plan

    namespace = fresh_namespace("lat")
    names, options, ros = list(plan["names"]), dict(plan["options"]), None
    if args.ros2:
        from common.ros2.bench import BenchRos   # Ros2Unavailable names the extra
        topics = [f"gmpcc_bench/marker_{i}" for i in range(args.trials)]
        names.append("ros2_gateway")
        options["robot_bridge"] = {**options.get("robot_bridge", {}), "driver": "ros2"}
        options["ros2_gateway"] = {"tracked_topics": topics}
        ros = BenchRos(topics, *scenario.start_pose())
    specs, me = loopback_plan(names, rates_hz=plan["rates_hz"], configs=plan["configs"],
                              options=options, factories=plan["factories"],
                              world=args.world, certs=certs)
    group = ServiceGroup(specs, namespace, log_dir)
    with harness_client(group.client_options(listen=(me,), identity=HARNESS_IDENTITIES[0]),
                        namespace, HARNESS_IDENTITIES) as link:
        try:
            group.start()
            res = measure(group, link, scenario, args.seed, trials=args.trials,
                          interval_s=args.interval, warmup_s=args.warmup, world=world,
                          ready_timeout_s=args.ready_timeout, stop_event=stop,
                          with_guidance="guidance" in plan["names"], ros=ros)
        finally:
            group.stop()
            if ros is not None:
                ros.close()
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
    from cli.demo import demo_certs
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
        world, plan = mission_setup(args, scenario)
        if args.ros2 and args.secure:
            raise ConfigError("--ros2", "not with --secure")
        if args.ros2:
            from common.ros2 import require
            require()
            os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    except (ConfigError, Ros2Unavailable) as exc:
        print(f"gmpcc bench latency: {exc}", file=sys.stderr)
        return 2

    keep_logs = args.log_dir is not None
    log_root = Path(args.log_dir) if keep_logs else Path(tempfile.mkdtemp(prefix="gmpcc-lat-"))
    stop, restore_signals = stop_on_signals()
    print(f"gmpcc bench latency: {args.method}, {base.name} seed {args.seed}, {args.launches} "
          f"launch(es) x {args.trials} trials every ~{args.interval:g} s", file=sys.stderr,
          flush=True)
    launches = []
    certs = demo_certs(log_root) if args.secure else None
    try:
        for i in range(args.launches):
            if stop.is_set():
                break
            res = _launch(plan, scenario, args, world, stop, log_root / f"launch{i}", certs)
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
        restore_signals()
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
            "definition": ("e2e = receive time of the first mpcc/plan planned with the first "
                           "peds/predictions containing a new marker id (or newer ones), minus "
                           "the marker detection's publication time; e2e_via_guidance the same "
                           "for the first mpcc/plan that held the first guidance planned around "
                           "those predictions (or newer); pooled over launches (each launch has "
                           "its own phase between the services' tick schedules); see "
                           "cli/bench_latency.py"),
            "method": args.method, "scenario": base.name, "seed": args.seed,
            "secure": bool(args.secure), "ros2": bool(args.ros2),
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
