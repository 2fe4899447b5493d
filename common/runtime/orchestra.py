"""Running the whole planner as separate service processes, and judging the run from outside.

The reusable part of `gmpcc demo`, `gmpcc bench latency` and the system tests (two hosts, faults):

- `ServiceSpec` / `loopback_mesh(...)`: how to start one service (`python -m common.cli service
  NAME ...` with its endpoints, namespace, rate, config, build_node overrides, and an optional
  command prefix such as `ip netns exec h1` for another network namespace);
- `ServiceGroup`: starts the services as OS processes (fresh interpreters through `subprocess`,
  never a fork), knows their PIDs, stops them by PID (SIGTERM, then SIGKILL), keeps their logs;
- `Link`: a Zenoh client session of the orchestrating process (publish, subscribe, raw taps with
  arrival times, liveliness);
- `DiagCollector`: every `diag/<service>` message, summarised per service over an interval
  (achieved rate, compute ms, overruns, pid);
- `RunObserver`: outcome, task duration, collisions and clearance from `robot/state` against the
  scenario's true pedestrian positions (no zenoh in it: usable on recorded states);
- `wait_ready(...)` and `run_mission(...)`: wait until every service is alive and linked, then
  start the mission at t0 (detections and reference path published from this process) and
  observe it until success or the time limit.

Time base of a mission: t0 is the wall time (`time.time()`, the clock every service stamps with
on this host) at which the first detections and the reference path are published. Pedestrians
are at `PedestrianSet.positions(t - t0)`; a robot state stamped t is judged against them at
t - t0. Before t0 the robot bridge publishes no path itself (`publish_path=False`) and holds
the robot at rest, ignoring commands, until the mission's path arrives; then it accepts only
commands stamped at or after the path's stamp t0 (`hold_until_path=True`; the MPCC plans with a
default road when it has no path, so the bridge, not the planner, gates the start). The robot
cannot drive before the pedestrians walk: the run starts like the lockstep simulation's, at
t = 0.

    specs, me = loopback_plan(SERVICE_ORDER, rates_hz={"guidance": 10}, options=...)
    group = ServiceGroup(specs, namespace, log_dir)
    with Link(group.client_options(listen=(me,)), namespace) as link, group:  # stopped on exit
        result = run_mission(group, link, scenario, seed)
    result.record, result.services   # RunRecord, {name: {pid, rate_hz, compute_ms, ...}}
"""
from __future__ import annotations

import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import keys
from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import (MpccPlan, PedestrianDetections, ReferencePath, RobotState,
                             ServiceDiagnostics)
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from common.runtime.tap import LivelinessWatch, Tap
from common.sim.metrics import SUCCESS, TIMEOUT, RunRecord, clearances_m
from common.sim.scenarios import PedestrianSet, Scenario

log = logging.getLogger("gmpcc.orchestra")

ROOT = Path(__file__).resolve().parent.parent.parent   # the source tree (installed editable)
SERVICE_ORDER = ("robot_bridge", "predictor", "guidance", "mpcc")
# the services each method needs (the LMPCC baseline has no guidance planner, as in lockstep)
METHOD_SERVICES = {"guidance": SERVICE_ORDER,
                   "lmpcc": ("robot_bridge", "predictor", "mpcc")}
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


class OrchestraError(RuntimeError):
    """A service did not start, died, or never became ready; the message says which and why."""


# --------------------------------------------------------------------------------------------
# starting and stopping services
# --------------------------------------------------------------------------------------------
def free_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """`count` distinct TCP ports free on `host` right now (all bound at once, then released)."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def fresh_namespace(prefix: str = "demo") -> str:
    """A key namespace no other run uses (a launch on `gmpcc` is never disturbed)."""
    return f"{prefix}-{uuid.uuid4().hex[:10]}"


@dataclass(frozen=True)
class ServiceSpec:
    """How to start one service process.

    `name` is the service name on the wire (diag/<name>, alive/<name>); `factory` the registered
    service or "package.module:function" to build (default: `name`); `options` are build_node
    keyword overrides (`gmpcc service --set KEY=VALUE`, values JSON-encoded); `prefix` is put in
    front of the command line (e.g. ("ip", "netns", "exec", "h1")); `env` is added to the
    environment.
    """

    name: str
    listen: tuple[str, ...]
    connect: tuple[str, ...] = ()
    rate_hz: float | None = None
    config: str | None = None
    world: str | None = None
    options: dict = field(default_factory=dict)
    factory: str | None = None
    lease_ms: int = 1000
    prefix: tuple[str, ...] = ()
    env: dict = field(default_factory=dict)
    log_level: str = "INFO"

    def command(self, namespace: str, python: str = sys.executable) -> list[str]:
        """The command line that runs this service under `namespace`."""
        cmd = [*self.prefix, python, "-m", "common.cli", "service", self.factory or self.name,
               "--name", self.name, "--ns", namespace, "--mode", "peer",
               "--lease-ms", str(int(self.lease_ms)), "--log-level", self.log_level]
        for ep in self.listen:
            cmd += ["--listen", ep]
        for ep in self.connect:
            cmd += ["--connect", ep]
        if self.rate_hz is not None:
            cmd += ["--rate", repr(float(self.rate_hz))]
        if self.config is not None:
            cmd += ["--config", str(self.config)]
        if self.world is not None:
            cmd += ["--world", str(self.world)]
        for k, v in self.options.items():
            cmd += ["--set", f"{k}={json.dumps(v)}"]   # JSON is YAML: `--set` reads it back
        return cmd


def loopback_mesh(names: Iterable[str], *, host: str = "127.0.0.1",
                  rates_hz: dict | None = None, configs: dict | None = None,
                  options: dict | None = None, factories: dict | None = None,
                  world: str | None = None, lease_ms: int = 1000,
                  ports: dict | None = None,
                  extra_connect: tuple[str, ...] = ()) -> list[ServiceSpec]:
    """Specs of services on one host: each listens on its own free port (or `ports[name]`) and
    connects to every other's, a full mesh of peers with no router. Dicts are keyed by name.

    `extra_connect` are endpoints every service also connects to: the orchestrating process's
    own listen endpoint (see `ServiceGroup.client_options`), so that whichever side starts
    later connects at once, with no dependence on Zenoh's connect retry period."""
    names = list(names)
    ports = dict(ports or {})
    missing = [n for n in names if n not in ports]
    ports.update(zip(missing, free_ports(len(missing), host)))
    listen = {n: f"tcp/{host}:{ports[n]}" for n in names}
    rates_hz, configs = rates_hz or {}, configs or {}
    options, factories = options or {}, factories or {}
    return [ServiceSpec(name=n, listen=(listen[n],),
                        connect=tuple(listen[o] for o in names if o != n) + tuple(extra_connect),
                        rate_hz=rates_hz.get(n), config=configs.get(n), world=world,
                        options=dict(options.get(n, {})), factory=factories.get(n),
                        lease_ms=lease_ms)
            for n in names]


def loopback_plan(names: Iterable[str], host: str = "127.0.0.1",
                  **kwargs) -> tuple[list[ServiceSpec], str]:
    """`loopback_mesh` specs plus the orchestrating process's own listen endpoint, which every
    service connects to (all ports drawn at once, so they are distinct)."""
    names = list(names)
    ports = free_ports(len(names) + 1, host)
    me = f"tcp/{host}:{ports[-1]}"
    specs = loopback_mesh(names, host=host, ports=dict(zip(names, ports)), extra_connect=(me,),
                          **kwargs)
    return specs, me


def _single_threaded_env() -> dict:
    """One math thread per service: four processes on a 2-core machine must not each start a
    BLAS/OpenMP thread per core (unless the user asked otherwise)."""
    env = {"PYTHONUNBUFFERED": "1"}
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = os.environ.get(var, "1")
    return env


class ServiceGroup:
    """Service processes started together and stopped by PID; a context manager (start on
    enter, stop on exit, whatever happens). Each process's stderr goes to log_dir/<name>.log."""

    def __init__(self, specs: Iterable[ServiceSpec], namespace: str, log_dir: str | Path,
                 *, python: str = sys.executable, cwd: str | Path = ROOT):
        self.specs = {s.name: s for s in specs}
        self.namespace = namespace
        self.log_dir = Path(log_dir)
        self.python = python
        self.cwd = str(cwd)
        self.procs: dict[str, subprocess.Popen] = {}
        self.returncodes: dict[str, int | None] = {}

    def __enter__(self) -> "ServiceGroup":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def names(self) -> list[str]:
        return list(self.specs)

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def start(self, names: Iterable[str] | None = None) -> None:
        """Start the services (all, or `names`), each a fresh interpreter."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in (list(names) if names is not None else self.names):
            if name in self.procs and self.procs[name].poll() is None:
                raise OrchestraError(f"{name} is already running (pid {self.procs[name].pid})")
            spec = self.specs[name]
            with open(self.log_path(name), "a") as err:
                self.procs[name] = subprocess.Popen(
                    spec.command(self.namespace, self.python), cwd=self.cwd,
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                    env={**os.environ, **_single_threaded_env(), **spec.env})
            self.returncodes.pop(name, None)

    @property
    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}

    def poll(self) -> dict[str, int | None]:
        """Each started service's exit code, None while it runs."""
        return {name: p.poll() for name, p in self.procs.items()}

    def exited(self) -> dict[str, int]:
        """The services that have exited, with their exit codes."""
        return {name: rc for name, rc in self.poll().items() if rc is not None}

    def signal(self, name: str, sig: int) -> None:
        """Send `sig` to one service by its PID (fault tests: SIGSTOP, SIGKILL, ...)."""
        p = self.procs[name]
        if p.poll() is None:
            try:
                os.kill(p.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, names: Iterable[str] | None = None, timeout_s: float = 10.0) -> dict:
        """Stop services by PID: SIGCONT (a frozen one cannot handle SIGTERM) and SIGTERM to
        all at once, wait up to `timeout_s`, then SIGKILL. Returns {name: exit code}."""
        chosen = [n for n in (list(names) if names is not None else list(self.procs))
                  if n in self.procs]
        for name in chosen:
            p = self.procs[name]
            if p.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGCONT)
                    os.kill(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for name in chosen:
            p = self.procs[name]
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored SIGTERM for %.0f s: SIGKILL", name, p.pid,
                            timeout_s)
                try:
                    os.kill(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5.0)
            self.returncodes[name] = p.returncode
        return {n: self.returncodes[n] for n in chosen}

    def log_tail(self, name: str, lines: int = 25) -> str:
        try:
            text = self.log_path(name).read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def listen_endpoints(self) -> tuple[str, ...]:
        eps = [ep for s in self.specs.values() for ep in s.listen]
        return tuple(dict.fromkeys(eps))

    def client_options(self, listen: tuple[str, ...] = (), lease_ms: int = 1000) -> SessionOptions:
        """Session options of an orchestrating process: connect to every service and listen on
        `listen` (the `extra_connect` the services were given, if any)."""
        return SessionOptions(mode="peer", connect=self.listen_endpoints(), listen=tuple(listen),
                              lease_ms=lease_ms)

    def check_running(self, tolerate: Iterable[str] = ()) -> None:
        """Raise OrchestraError naming a service that exited (other than those in
        `tolerate`), with its log's last lines."""
        tolerate = set(tolerate)
        dead = {n: rc for n, rc in self.exited().items() if n not in tolerate}
        if dead:
            name, rc = next(iter(dead.items()))
            raise OrchestraError(f"service {name} exited with code {rc}; its log "
                                 f"({self.log_path(name)}) ends:\n{self.log_tail(name)}")


# --------------------------------------------------------------------------------------------
# the orchestrator's session
# --------------------------------------------------------------------------------------------
class Link(Client):
    """The orchestrating process's Zenoh session: `Client` (publisher, subscribe) plus
    liveliness watches, all closed with it."""

    def __init__(self, opts: SessionOptions, namespace: str):
        super().__init__(opts, namespace)
        self._watches: list[LivelinessWatch] = []
        self._taps: list[Tap] = []

    def tap(self, relative_key_expr: str) -> Tap:
        """Raw (key, payload, receive time) samples of a key, for callers that need arrival
        times (latency measurements) or decode only some messages."""
        tap = Tap(self._session, keys.key(self.namespace, relative_key_expr))
        self._taps.append(tap)
        return tap

    def liveliness(self, relative_key_expr: str = f"{keys.ALIVE_PREFIX}/**") -> LivelinessWatch:
        watch = LivelinessWatch(self._session, keys.key(self.namespace, relative_key_expr))
        self._watches.append(watch)
        return watch

    def close(self) -> None:
        for w in [*self._watches, *self._taps]:
            try:
                w.close()
            except Exception:  # noqa: BLE001 - closing must go on (session already gone)
                pass
        self._watches.clear()
        self._taps.clear()
        super().close()


# --------------------------------------------------------------------------------------------
# diagnostics
# --------------------------------------------------------------------------------------------
def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    v, w = values[order], weights[order]
    c = np.cumsum(w)
    return float(v[np.searchsorted(c, 0.5 * c[-1])])


class DiagCollector:
    """Every diagnostics message per service (about one per second each)."""

    def __init__(self) -> None:
        self.history: dict[str, list[ServiceDiagnostics]] = {}

    def add(self, msgs: Iterable[ServiceDiagnostics]) -> None:
        for d in msgs:
            self.history.setdefault(d.service, []).append(d)

    def latest(self, name: str) -> ServiceDiagnostics | None:
        h = self.history.get(name)
        return h[-1] if h else None

    def summary(self, since_s: float | None = None, until_s: float | None = None) -> dict:
        """Per service over the windows stamped in [since_s, until_s] (wall time):

        - `rate_hz`: achieved tick rate, (ticks of the last window - ticks before the first)
          / time between them; `target_hz` the configured one;
        - `compute_ms`: `mean` tick-weighted over windows, `p50` / `p95` the tick-weighted
          median of the windows' own p50 / p95 (each window holds about 1 s of ticks), `max`
          the largest; `std` is None (the windows do not carry it), `count` the ticks;
        - `overruns` (ticks longer than the period) and `rejected` messages within the
          interval, `tick_errors`, `pid`, `host`, `windows`, and the last window's `extra`.

        A service restarted in between (a new pid: fault tests) is summarised over its newest
        process only (its counters start afresh); `pids` lists every pid seen, oldest first.
        """
        out = {}
        for name, every in sorted(self.history.items()):
            pids = list(dict.fromkeys(d.pid for d in every))
            hist = [d for d in every if d.pid == every[-1].pid]
            before = [d for d in hist if since_s is not None and d.stamp_s < since_s]
            inside = [d for d in hist if (since_s is None or d.stamp_s >= since_s)
                      and (until_s is None or d.stamp_s <= until_s + 1.0)]
            if not inside:
                inside = hist[-1:]
            last = inside[-1]
            base = before[-1] if before else None
            # ticks in each window: the difference of the cumulative counts
            prev_ticks = base.ticks if base else None
            weights = []
            for d in inside:
                if prev_ticks is None:
                    weights.append(max(1.0, d.rate_hz))   # ~1 s window: rate ~ ticks
                else:
                    weights.append(max(0.0, float(d.ticks - prev_ticks)))
                prev_ticks = d.ticks
            w = np.asarray(weights, dtype=float)
            if w.sum() <= 0:
                w = np.ones_like(w)
            ref = base if base is not None else (inside[0] if len(inside) > 1 else None)
            if ref is not None and last.stamp_s > ref.stamp_s:
                rate = (last.ticks - ref.ticks) / (last.stamp_s - ref.stamp_s)
            else:
                rate = last.rate_hz
            mean = np.asarray([d.compute_ms_mean for d in inside])
            out[name] = {
                "pid": last.pid, "host": last.host,
                "target_hz": float(last.target_hz), "rate_hz": float(rate),
                "compute_ms": {
                    "mean": float(np.sum(w * mean) / np.sum(w)),
                    "std": None,
                    "p50": _weighted_median(np.asarray([d.compute_ms_p50 for d in inside]), w),
                    "p95": _weighted_median(np.asarray([d.compute_ms_p95 for d in inside]), w),
                    "max": float(max(d.compute_ms_max for d in inside)),
                    "count": int(last.ticks - (base.ticks if base else 0)),
                },
                "ticks": int(last.ticks),
                "overruns": int(last.overruns - (base.overruns if base else 0)),
                "rejected": int(last.rejected - (base.rejected if base else 0)),
                "tick_errors": int((last.extra or {}).get("tick_errors", 0) or 0),
                "windows": len(inside),
                "pids": pids,
                "extra": dict(last.extra or {}),
            }
        return out


# --------------------------------------------------------------------------------------------
# judging a run
# --------------------------------------------------------------------------------------------
class RunObserver:
    """Outcome, task duration, collisions and clearance of a run from the robot's states.

    States are fed in stamp order (`add_state`); a state stamped t is at mission time t - t0.
    Clearance is checked at every state and, where two states are further apart than
    `check_step_s`, at linearly interpolated points in between, against the true pedestrian
    positions `peds.positions(t - t0)`: a collision is a negative clearance (centre distance
    < robot radius + pedestrian radius). Success is the first state past the end of the
    reference path (`Polyline.past_end`), as in the lockstep simulation; timeout is a state at
    or after the time limit without success.
    """

    def __init__(self, peds: PedestrianSet, path_m: np.ndarray, t0_s: float,
                 time_limit_s: float, world: WorldConfig | None = None, check_step_s: float = 0.05):
        world = world or WorldConfig()
        self.peds = peds
        self.path = Polyline(np.asarray(path_m, dtype=float))
        self.t0_s = float(t0_s)
        self.time_limit_s = float(time_limit_s)
        self.r_robot = world.robot.radius_m
        self.r_ped = world.pedestrian_radius_m
        self.check_step_s = float(check_step_s)
        self.times_s: list[float] = []          # mission time of each accepted state
        self.states: list[tuple] = []           # (x, y, heading, v, omega)
        self.min_clearance_m = math.inf
        self.checks = 0
        self.collision_checks = 0
        self.first_collision_s: float | None = None
        self.outcome: str | None = None
        self.duration_s: float | None = None
        self.ignored_before_t0 = 0
        self.out_of_order = 0

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def last_time_s(self) -> float | None:
        return self.times_s[-1] if self.times_s else None

    def _check(self, t: float, xy: np.ndarray) -> None:
        self.checks += 1
        if self.peds.count == 0:
            return
        c = float(np.min(clearances_m(xy, self.peds.positions(t), self.r_robot, self.r_ped)))
        self.min_clearance_m = min(self.min_clearance_m, c)
        if c < 0.0:
            self.collision_checks += 1
            if self.first_collision_s is None:
                self.first_collision_s = t

    def add_state(self, state: RobotState) -> None:
        if self.done:
            return
        t = float(state.stamp_s) - self.t0_s
        if t < 0.0:
            self.ignored_before_t0 += 1   # the robot is held at rest before the mission
            return
        if self.times_s and t <= self.times_s[-1]:
            self.out_of_order += 1
            return
        xy = np.array([state.x_m, state.y_m])
        if self.times_s:
            t_prev = self.times_s[-1]
            xy_prev = np.asarray(self.states[-1][:2])
            n_between = int(math.ceil((t - t_prev) / self.check_step_s)) - 1
            for j in range(1, n_between + 1):   # a gap (a late state): check in between too
                a = j / (n_between + 1)
                self._check(t_prev + a * (t - t_prev), xy_prev + a * (xy - xy_prev))
        self._check(t, xy)
        self.times_s.append(t)
        self.states.append((state.x_m, state.y_m, state.heading_rad, state.v_mps,
                            state.omega_radps))
        if self.path.past_end(xy):
            self.outcome, self.duration_s = SUCCESS, t
        elif t >= self.time_limit_s:
            self.outcome = TIMEOUT

    def give_up(self, outcome: str = TIMEOUT) -> None:
        """End an unfinished run (no state reached the limit: the bridge stopped publishing)."""
        if not self.done:
            self.outcome = outcome

    def record(self, seed: int, compute_ms_mean: dict | None = None, error: str = "") -> RunRecord:
        return RunRecord(
            seed=int(seed), outcome=self.outcome or TIMEOUT, duration_s=self.duration_s,
            min_clearance_m=float(self.min_clearance_m),
            collided=self.collision_checks > 0, first_collision_s=self.first_collision_s,
            collision_steps=self.collision_checks, compute_ms_mean=dict(compute_ms_mean or {}),
            error=error)

    def run_result(self, scenario: Scenario, method: str, seed: int, record: RunRecord,
                   plans: list | None = None, road_width_m: float | None = None):
        """The run as a `common.sim.lockstep.RunResult` (what `common.sim.plots.plot_run`
        draws); pedestrians at the robot states' times."""
        from common.sim.lockstep import RunResult   # the plotting record shape of the sim

        t = np.asarray(self.times_s, dtype=float)
        peds = (np.stack([self.peds.positions(ti) for ti in t]) if t.size
                else np.zeros((0, self.peds.count, 2)))
        step = float(np.median(np.diff(t))) if t.size > 1 else 0.02
        return RunResult(
            scenario=scenario.name, method=method, seed=int(seed), record=record,
            compute_ms={}, step_s=step, times_s=t,
            robot_states=np.asarray(self.states, dtype=float).reshape(-1, 5),
            ped_positions_m=peds.reshape(t.size, self.peds.count, 2),
            waypoints_m=self.path.points_m.copy(),
            road_width_m=float(road_width_m if road_width_m is not None
                               else scenario.road_width_m),
            robot_radius_m=self.r_robot, ped_radius_m=self.r_ped, plans=list(plans or []))


# --------------------------------------------------------------------------------------------
# a mission
# --------------------------------------------------------------------------------------------
def reference_path_msg(scenario: Scenario, world: WorldConfig, stamp_s: float) -> ReferencePath:
    return ReferencePath(stamp_s=float(stamp_s), road_width_m=float(scenario.road_width_m),
                         v_ref_mps=float(world.v_ref_mps),
                         waypoints_m=np.asarray(scenario.waypoints_m, dtype=float))


def bridge_options(scenario: Scenario, world: WorldConfig | None = None) -> dict:
    """Robot bridge overrides of a mission: the robot at the path's start, heading along it, at
    rest (as in the lockstep simulation); no path of its own (the mission publishes it at t0)
    and held at rest until that path arrives, whatever a planner commands before."""
    world = world or WorldConfig()
    path = Polyline(scenario.waypoints_m)
    p0, tangent = path.points_m[0], path.tangent(0.0)
    return {"publish_path": False, "hold_until_path": True,
            "reference_path": [[float(x), float(y)] for x, y in scenario.waypoints_m],
            "road_width_m": float(scenario.road_width_m), "v_ref_mps": float(world.v_ref_mps),
            "start_x_m": float(p0[0]), "start_y_m": float(p0[1]),
            "start_heading_rad": float(np.arctan2(tangent[1], tangent[0])), "start_v_mps": 0.0}


def wait_ready(group: ServiceGroup, link: Link, diag: DiagCollector, *, timeout_s: float = 90.0,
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


def run_mission(group: ServiceGroup, link: Link, scenario: Scenario, seed: int, *,
                world: WorldConfig | None = None, detection_rate_hz: float = 20.0,
                path_period_s: float = 1.0, ready_timeout_s: float = 90.0,
                ready_inputs: dict | None = None, with_ids: bool = True,
                grace_s: float = 3.0, plan_every: int = 0,
                on_step: Callable[[float], None] | None = None,
                on_start: Callable[[float], None] | None = None,
                stop_event: threading.Event | None = None,
                tolerate_exits: Iterable[str] = ()) -> MissionResult:
    """Wait until the group is ready, start the mission at t0 and observe it to its end.

    At t0 and then every 1 / detection_rate_hz (a drift-free schedule, missed slots skipped) the
    scenario run `seed`'s pedestrians are detected (`PedestrianSet.detect(t - t0)`, noise per
    the scenario) and published on peds/detections, stamped t; the reference path at t0 and
    every `path_period_s`. Robot states are judged by a `RunObserver` as they arrive. The
    mission ends at success, at a state past the time limit, `grace_s` after the time limit in
    wall time (no states: judged a timeout), or when `stop_event` is set. `on_step(t - t0)` is
    called every slot (fault injection), `on_start(ready_s)` once at t0; `plan_every` > 0
    keeps every N-th MpccPlan (plots).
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
    publish_det = link.publisher(keys.PEDS_DETECTIONS)
    publish_path = link.publisher(keys.PATH_REFERENCE)
    ready_s = wait_ready(group, link, diag, timeout_s=ready_timeout_s, ready_inputs=ready_inputs,
                         watch=watch, diag_inbox=diag_inbox, stop_event=stop_event)

    if on_start is not None:
        on_start(ready_s)
    peds = scenario.instantiate(seed)
    ids = (np.arange(peds.count, dtype=np.int64) if with_ids
           else np.full(peds.count, -1, dtype=np.int64))
    t0 = time.time()
    observer = RunObserver(peds, scenario.waypoints_m, t0, scenario.time_limit_s, world)
    states_inbox.take()          # states from before t0 are not part of the run
    period_s = 1.0 / detection_rate_hz
    start_mono = time.monotonic()
    slot = 0
    sent = paths = received = 0
    plans: list = []
    plan_count = 0
    last_path_s = -math.inf
    last_poll = start_mono
    while True:
        now = time.time()
        t = now - t0
        publish_det(PedestrianDetections(stamp_s=now, ids=ids, positions_m=peds.detect(t)))
        sent += 1
        if now - last_path_s >= path_period_s - 1e-6:
            publish_path(reference_path_msg(scenario, world, now))
            last_path_s = now
            paths += 1
        states = states_inbox.take()
        received += len(states)
        for s in sorted(states, key=lambda s: s.stamp_s):
            observer.add_state(s)
        diag.add(diag_inbox.take())
        if plans_inbox is not None:
            for p in plans_inbox.take():
                if plan_count % plan_every == 0 and p.stamp_s >= t0:
                    plans.append((float(p.stamp_s) - t0, p))
                plan_count += 1
        if on_step is not None:
            on_step(t)
        if observer.done:
            break
        if stop_event.is_set():   # before the exit check: a Ctrl-C reaches the services too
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
        slot = max(slot + 1, math.floor((mono - start_mono) / period_s) + 1)
        stop_event.wait(max(0.0, start_mono + slot * period_s - time.monotonic()))
    end = time.time()
    diag.add(diag_inbox.take())
    services = diag.summary(since_s=t0, until_s=end)
    compute_mean = {n: s["compute_ms"]["mean"] for n, s in services.items()
                    if n in TIMED_COMPONENTS}
    record = observer.record(seed, compute_mean)
    return MissionResult(record=record, observer=observer, services=services, t0_s=t0,
                         end_s=end, ready_s=ready_s, detections_sent=sent, paths_sent=paths,
                         states_received=received, plans=plans)
