"""A mission of the service processes in real time, judged from outside: `wait_ready(...)` until
every service is alive and linked, then `run_mission(...)` starts the mission at t0 (detections
and reference path published from this process) and observes it until success or the time limit.

Time base of a mission: t0 is the wall time (`time.time()`, the clock every service stamps with
on this host) at which the first detections and the mission (`Scenario.mission`: the reference
path, end 'pass') are published. Pedestrians are at `PedestrianSet.positions(t - t0)`; a robot
state stamped t is judged against them at t - t0. Before the mission the robot bridge holds the
robot at rest whatever is commanded, and publishes no path; then it accepts only commands
stamped at or after it took the mission (the bridge, not the planner, gates the start). The
robot cannot drive before the pedestrians walk: the run starts like the lockstep simulation's,
at t = 0.

    specs, me = loopback_plan(registry.METHOD_SERVICES["guidance"], rates_hz={"guidance": 10},
                              options=...)
    group = ServiceGroup(specs, namespace, log_dir)
    with Client(group.client_options(listen=(me,)), namespace) as link, group:  # stopped on exit
        result = run_mission(group, link, scenario, seed)
    result.record, result.services   # RunRecord, {name: {pid, rate_hz, compute_ms, ...}}
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from common import keys
from common.config import WorldConfig
from common.messages import MpccPlan, PedestrianDetections, RobotState, ServiceDiagnostics
from common.runtime.client import Client
from common.runtime.tap import LivelinessWatch
from orchestration.diagnostics import DiagCollector
from orchestration.processes import OrchestraError, ServiceGroup
from sim.judge import RunObserver
from sim.metrics import TIMEOUT, RunRecord
from sim.scenarios import BENCHMARK_BRIDGE_OPTIONS, Scenario

# components whose compute time is a planner's (the bridge only integrates the robot), as in
# the lockstep simulation's compute_ms
TIMED_COMPONENTS = ("predictor", "guidance", "mpcc")
# inputs that must have received something before a mission starts: they prove the links
# bridge -> planners (the bridge publishes every tick even before t0). Not predictions: the
# predictor publishes only while detections arrive, and the mission's first detections come at
# t0. The predictor is proven alive and linked by its liveliness token and diagnostics (as every
# service); until its first predictions reach the MPCC after t0, the MPCC treats the
# pedestrians as unknown and caps the speed. Inputs a service does not have are ignored.
READY_INPUTS = {"guidance": ("state",), "mpcc": ("state",)}
INTERRUPTED = "interrupted"   # outcome of a mission stopped from outside before its end


def bridge_options(scenario: Scenario) -> dict:
    """Robot bridge overrides of a mission: the robot at the scenario's start pose, at rest (as
    in the lockstep simulation), and the benchmark's protocol (no abort before the time limit).
    Like every bridge it holds the robot at rest until the mission arrives at t0."""
    x_m, y_m, heading_rad = scenario.start_pose()
    return {**BENCHMARK_BRIDGE_OPTIONS, "start_x_m": x_m, "start_y_m": y_m,
            "start_heading_rad": heading_rad, "start_v_mps": 0.0}


def wait_ready(group: ServiceGroup, link: Client, diag: DiagCollector, *, timeout_s: float = 90.0,
               ready_inputs: dict | None = None, watch: LivelinessWatch | None = None,
               diag_inbox=None, stop_event: threading.Event | None = None) -> float:
    """Wait until every service of the group holds its liveliness token, has published
    diagnostics, and shows traffic on its `ready_inputs` (default READY_INPUTS); returns the
    seconds it took. Raises OrchestraError if a service exits or the deadline passes (the
    message names what was missing) or `stop_event` is set."""
    ready_inputs = READY_INPUTS if ready_inputs is None else ready_inputs
    watch = watch or link.liveliness()
    diag_inbox = diag_inbox or link.subscribe(f"{keys.DIAG_PREFIX}/**", ServiceDiagnostics)
    alive: dict[str, bool] = {}
    start = time.monotonic()
    deadline = start + timeout_s
    prefix = keys.key(group.namespace, keys.ALIVE_PREFIX) + "/"

    def missing() -> list[str]:
        out = []
        for name in group.names:
            if not alive.get(name):
                out.append(f"{name}: no liveliness token")
                continue
            d = diag.latest(name)
            if d is None:
                out.append(f"{name}: no diagnostics yet")
                continue
            for inp in ready_inputs.get(name, ()):
                info = d.inputs.get(inp)
                if info is not None and not info.get("received", 0) > 0:
                    out.append(f"{name}: nothing received on input {inp!r} yet")
        return out

    while True:
        if stop_event is not None and stop_event.is_set():
            raise OrchestraError("interrupted while waiting for the services")
        for key, is_alive, _t in watch.changes():
            if key.startswith(prefix):
                alive[key[len(prefix):]] = is_alive
        diag.add(diag_inbox.take(0.1))
        group.check_running()
        gaps = missing()
        if not gaps:
            return time.monotonic() - start
        if time.monotonic() > deadline:
            raise OrchestraError(f"services not ready after {timeout_s:.0f} s: "
                                 + "; ".join(gaps))


@dataclass
class MissionResult:
    """One mission: the judged run, the services' timing over it, and what was sent."""

    record: RunRecord
    observer: RunObserver
    services: dict
    t0_s: float
    end_s: float
    ready_s: float
    detections_sent: int
    paths_sent: int
    states_received: int
    plans: list = field(default_factory=list)


def _robot_xy_vel(observer: RunObserver) -> tuple:
    """The last judged robot position [m] and velocity [m/s] (None, None before the first)."""
    if not observer.states:
        return None, None
    x, y, heading, v = observer.states[-1][:4]
    return np.array([x, y]), v * np.array([math.cos(heading), math.sin(heading)])


def run_mission(group: ServiceGroup, link: Client, scenario: Scenario, seed: int, *,
                world: WorldConfig | None = None, detection_rate_hz: float = 20.0,
                path_period_s: float = 1.0, ready_timeout_s: float = 90.0,
                ready_inputs: dict | None = None, with_ids: bool = True,
                grace_s: float = 3.0, plan_every: int = 0,
                on_step: Callable[[float], bool | None] | None = None,
                on_start: Callable[[float], None] | None = None,
                extra_detections: Callable[[float, float, np.ndarray | None],
                                           tuple[np.ndarray, np.ndarray] | None] | None = None,
                poll_s: float | None = None,
                publish_detections: Callable[[PedestrianDetections], None] | None = None,
                stop_event: threading.Event | None = None,
                tolerate_exits: Iterable[str] = ()) -> MissionResult:
    """Wait until the group is ready, start the mission at t0 and observe it to its end.

    At t0 and then every 1 / detection_rate_hz (a drift-free schedule, missed slots skipped) the
    scenario run `seed`'s pedestrians are detected (`PedestrianSet.detect(t - t0)`, noise per
    the scenario) and published on peds/detections, stamped t; the mission at t0 and again
    every `path_period_s` (the same id: the bridge answers a repeat and changes nothing).
    Robot states are judged by a `RunObserver` as they arrive. The mission ends at success, at
    a state past the time limit, `grace_s` after the time limit in wall time (no states: judged
    a timeout), when `stop_event` is set or when `on_step` returns true (both judged
    interrupted).

    Hooks: `on_step(t - t0)` is called at every wake-up (fault injection, reading other
    streams); `on_start(ready_s)` once at t0; `extra_detections(t - t0, stamp_s, robot_xy_m)`
    at each detection slot may return (ids, positions_m) added to that message (the latency
    bench's markers; `robot_xy_m` is the last judged robot position, None before the first).
    The loop wakes at the detection slots, and with `poll_s` [s] at least that often in
    between. `plan_every` > 0 keeps every N-th MpccPlan (plots). `publish_detections` sends
    the detections another way than peds/detections (`bench latency --ros2`: over ROS 2).
    A service that exits during the mission raises OrchestraError, unless it is named in
    `tolerate_exits` (fault tests that kill one on purpose); its figures then end with it.
    """
    world = world or WorldConfig()
    stop_event = stop_event or threading.Event()
    diag = DiagCollector()
    watch = link.liveliness()
    diag_inbox = link.subscribe(f"{keys.DIAG_PREFIX}/**", ServiceDiagnostics)
    states_inbox = link.subscribe(keys.ROBOT_STATE, RobotState)
    plans_inbox = link.subscribe(keys.MPCC_PLAN, MpccPlan) if plan_every > 0 else None
    publish_det = publish_detections or link.publisher(keys.PEDS_DETECTIONS)
    publish_mission = link.publisher(keys.MISSION_GOAL)
    ready_s = wait_ready(group, link, diag, timeout_s=ready_timeout_s, ready_inputs=ready_inputs,
                         watch=watch, diag_inbox=diag_inbox, stop_event=stop_event)

    if on_start is not None:
        on_start(ready_s)
    peds = scenario.instantiate(seed, world)
    ids = (np.arange(peds.count, dtype=np.int64) if with_ids
           else np.full(peds.count, -1, dtype=np.int64))
    t0 = time.time()
    mission = scenario.mission(world.v_ref_mps, t0, f"{scenario.name}-{seed}-{t0:.3f}")
    observer = RunObserver(peds, scenario.waypoints_m, t0, scenario.time_limit_s, world,
                           obstacles=scenario.static_obstacles,
                           success_x_m=scenario.success_x_m)
    states_inbox.take()          # states from before t0 are not part of the run
    period_s = 1.0 / detection_rate_hz
    start_mono = time.monotonic()
    slot = 0                     # the next detection slot is at start_mono + slot * period_s
    sent = paths = received = 0
    plans: list = []
    plan_count = 0
    last_path_s = -math.inf
    last_poll = start_mono
    while True:
        mono = time.monotonic()
        now = time.time()
        t = now - t0
        states = states_inbox.take()
        received += len(states)
        for s in sorted(states, key=lambda s: s.stamp_s):
            observer.add_state(s)
        if mono >= start_mono + slot * period_s:
            # reacting pedestrians (sim/pedestrians.py) see the robot's last judged state
            peds.step(t, *_robot_xy_vel(observer))
            det_ids, det_xy = ids, peds.detect(t)
            if extra_detections is not None:
                robot_xy = np.asarray(observer.states[-1][:2]) if observer.states else None
                extra = extra_detections(t, now, robot_xy)
                if extra is not None:
                    det_ids = np.concatenate([det_ids, np.asarray(extra[0], dtype=np.int64)])
                    det_xy = np.vstack([det_xy, np.reshape(extra[1], (-1, 2))])
            publish_det(PedestrianDetections(stamp_s=now, ids=det_ids, positions_m=det_xy))
            sent += 1
            slot = max(slot + 1, math.floor((mono - start_mono) / period_s) + 1)
        if now - last_path_s >= path_period_s - 1e-6:
            publish_mission(mission)
            last_path_s = now
            paths += 1
        diag.add(diag_inbox.take())
        if plans_inbox is not None:
            for p in plans_inbox.take():
                if plan_count % plan_every == 0 and p.stamp_s >= t0:
                    plans.append((float(p.stamp_s) - t0, p))
                plan_count += 1
        ended = bool(on_step(t)) if on_step is not None else False
        if observer.done:
            break
        # before the exit check: a Ctrl-C reaches the services too
        if ended or stop_event.is_set():
            observer.give_up(INTERRUPTED)
            break
        mono = time.monotonic()
        if mono - last_poll > 0.5:
            last_poll = mono
            try:
                group.check_running(tolerate_exits)
            except OrchestraError:
                if not stop_event.wait(0.2):   # a Ctrl-C's signal may be arriving here
                    raise
                observer.give_up(INTERRUPTED)
                break
        if t > scenario.time_limit_s + grace_s:
            observer.give_up(TIMEOUT)
            break
        wait_s = start_mono + slot * period_s - time.monotonic()
        stop_event.wait(max(0.0, wait_s if poll_s is None else min(wait_s, poll_s)))
    end = time.time()
    diag.add(diag_inbox.take())
    services = diag.summary(since_s=t0, until_s=end)
    compute_mean = {n: s["compute_ms"]["mean"] for n, s in services.items()
                    if n in TIMED_COMPONENTS}
    record = observer.record(seed, compute_mean)
    return MissionResult(record=record, observer=observer, services=services, t0_s=t0,
                         end_s=end, ready_s=ready_s, detections_sent=sent, paths_sent=paths,
                         states_received=received, plans=plans)
