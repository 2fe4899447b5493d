"""Missions with real processes: one `gmpcc launch` of the local placement (the four real
services, on fresh loopback ports under a fresh namespace, the robot bridge with a geofence),
driven by `gmpcc go / cancel / status` and with pedestrians from `gmpcc inject`, as a user does.

The tests share the launch and run in file order, each from where the previous one left the
robot: at rest at the start (no mission), then at (25, 0) after the goal, in the corridor after
its abort; the later ones use goals relative to where the robot stands. Each starts its own
injector (without detections the MPCC treats the pedestrians as unknown and crawls) and stops
it. Every wait has a deadline; every process is stopped by PID.
"""
from __future__ import annotations

import json
import math
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from common import keys
from common.config import RobotConfig
from common.geometry import Polyline
from common.messages import MissionStatus, RobotState, ServiceDiagnostics, VelocityCommand
from common.placement import DEPLOY_DIR, LOCAL_PLACEMENT
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from sim.scenarios import load_scenario
from tests.conftest import ROOT, Processes, endpoint, gmpcc_cmd, unique_ns, wait_until

HERE = Path(__file__).resolve().parent
CORRIDOR = HERE / "corridor.yaml"
SERVICES = ("robot_bridge", "predictor", "guidance", "mpcc")
FENCE_M = [[-5.0, -15.0], [200.0, -15.0], [200.0, 15.0], [-5.0, 15.0]]
UP_TIMEOUT_S = 120.0          # four fresh interpreters (CasADi) on a shared 2-core machine
GOAL_TOLERANCE_M = 0.3        # the bridge's default
REST_MPS = 0.02
ROBOT = RobotConfig()
TICK_S = 0.02                 # the bridge's period
SLACK_S = 0.15                # scheduling slack of a loaded machine on top of a designed bound


class Recorder:
    """Robot states, mission statuses, commands and liveliness of the launch, taken in a thread."""

    def __init__(self, client: Client):
        self.states: list[RobotState] = []
        self.statuses: list[MissionStatus] = []
        self.cmds: list[VelocityCommand] = []
        self.diag: dict[str, ServiceDiagnostics] = {}
        self.alive: set[str] = set()
        self._inboxes = [(client.subscribe(keys.ROBOT_STATE), self.states),
                         (client.subscribe(keys.MISSION_STATUS), self.statuses),
                         (client.subscribe(keys.ROBOT_CMD), self.cmds)]
        self._diag = client.subscribe(f"{keys.DIAG_PREFIX}/*", ServiceDiagnostics)
        self._watch = client.liveliness()
        self._prefix = keys.key(client.namespace, keys.ALIVE_PREFIX) + "/"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for inbox, store in self._inboxes:
                store.extend(inbox.take())
            for d in self._diag.take():
                self.diag[d.service] = d
            for key, up, _t in self._watch.changes():
                (self.alive.add if up else self.alive.discard)(key[len(self._prefix):])
            self._stop.wait(0.01)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    @property
    def robot(self) -> RobotState:
        return self.states[-1]

    def status_of(self, mission_id: str) -> MissionStatus | None:
        mine = [s for s in self.statuses if s.id == mission_id and s.state != "refused"]
        return mine[-1] if mine else None


class Launch:
    def __init__(self, procs: Processes, ns: str, endpoints: list[str], proc, rec: Recorder):
        self.procs, self.ns, self.endpoints, self.proc, self.rec = procs, ns, endpoints, proc, rec

    def tool(self, *args: str) -> list[str]:
        return gmpcc_cmd(*args, "--ns", self.ns, "--connect", self.endpoints[0])

    def run(self, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
        """Run `gmpcc ARGS` against the launch to its end."""
        return subprocess.run(self.tool(*args), cwd=ROOT, capture_output=True, text=True,
                              timeout=timeout_s)

    def start(self, *args: str, name: str) -> subprocess.Popen:
        """Start `gmpcc ARGS` against the launch (stopped by PID at the end)."""
        return self.procs.start(*args, "--ns", self.ns, "--connect", self.endpoints[0],
                                name=name, stdout=subprocess.PIPE)

    def inject(self, scenario: str, t0_s: float | None = None) -> subprocess.Popen:
        args = ["inject", "--scenario", scenario, "--seed", "0"]
        if t0_s is not None:
            args += ["--t0", repr(t0_s)]
        t_start = time.time()
        p = self.start(*args, name="inject")

        def fresh():   # the predictor publishes once detections flow: predictions at the MPCC
            d = self.rec.diag.get("mpcc")
            age = d.inputs["predictions"]["age_s"] if d is not None else -1.0
            return d is not None and d.stamp_s > t_start + 0.5 and 0.0 <= age < 0.5
        wait_until(fresh, 30.0, 0.05, "predictions reaching the MPCC")
        return p

    def go_ahead(self, dx_m: float, name: str) -> tuple:
        """On an empty road (an injector of no pedestrians), `gmpcc go --wait` dx_m straight
        ahead of where the robot stands: (its start state, the injector, the go process, the
        index of the next mission status)."""
        _ready(self)
        start = self.rec.robot
        inject = self.inject("random-0")
        n = len(self.rec.statuses)
        go = self.start("go", "--to", f"{start.x_m + dx_m},{start.y_m}", "--wait", "--quiet",
                        name=name)
        return start, inject, go, n

    def check_alive(self) -> None:
        assert self.proc.poll() is None, self.procs.log(self.proc)
        assert self.rec.alive >= set(SERVICES), self.rec.alive


def _placement(tmp_path: Path, ns: str) -> tuple[str, list[str]]:
    """deploy/local.yaml with fresh ports, this namespace, the real services and configs, and a
    geofence on the robot bridge."""
    data = yaml.safe_load(LOCAL_PLACEMENT.read_text())
    data["namespace"] = ns
    for svc in data["services"].values():
        svc["listen"] = [endpoint()]
        svc["config"] = str((DEPLOY_DIR / svc["config"]).resolve())
    data["services"]["robot_bridge"]["options"] = {"geofence_m": FENCE_M}
    path = tmp_path / "placement.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path), [s["listen"][0] for s in data["services"].values()]


@pytest.fixture(scope="module")
def launch(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mission")
    ns = unique_ns("mission")
    placement, endpoints = _placement(tmp, ns)
    procs = Processes(tmp)
    client = None
    rec = None
    try:
        proc = procs.start("launch", placement, "--log-dir", str(tmp / "logs"), name="launch")
        client = Client(SessionOptions(connect=tuple(endpoints)), ns)
        rec = Recorder(client)
        launched = Launch(procs, ns, endpoints, proc, rec)
        yield launched
    finally:
        if rec is not None:
            rec.stop()
        procs.stop_all()
        if client is not None:
            client.close()


def _ready(launch: Launch) -> None:
    """Every service alive with diagnostics, the planners receiving the robot's state."""
    rec = launch.rec

    def ready():
        return (rec.alive >= set(SERVICES) and set(rec.diag) >= set(SERVICES)
                and all(rec.diag[n].inputs["state"]["received"] > 0 for n in ("guidance", "mpcc")))
    wait_until(ready, UP_TIMEOUT_S, 0.1, "every service alive and linked")


def _distance_m(state: RobotState, xy) -> float:
    return math.hypot(state.x_m - xy[0], state.y_m - xy[1])


def test_a_launch_without_a_mission_never_moves_the_robot(launch):
    rec = launch.rec
    _ready(launch)
    t_ready = time.time()
    wait_until(lambda: rec.states and rec.robot.stamp_s >= t_ready + 10.0, 30.0, 0.1,
               "10 s of robot states")
    launch.check_alive()
    assert all(s.x_m == 0.0 and s.y_m == 0.0 and s.v_mps == 0.0 and s.heading_rad == 0.0
               for s in rec.states)
    assert all(s.watchdog_braking for s in rec.states)        # the bridge is in charge
    assert rec.cmds == []                                     # no mission, no path: no command
    recent = [s for s in rec.statuses if s.stamp_s >= t_ready]
    assert len(recent) >= 9 and {(s.state, s.id) for s in rec.statuses} == {("idle", "")}
    print(f"\nMISSION idle: {len(rec.states)} states over "
          f"{rec.robot.stamp_s - rec.states[0].stamp_s:.1f} s, all at rest at (0, 0)")
    out = launch.run("status", "--json")
    assert out.returncode == 0 and '"state": "idle"' in out.stdout, out
    out = launch.run("monitor", "--once", "--json")
    assert out.returncode == 0 and json.loads(out.stdout)["mission"]["state"] == "idle", out


def test_go_to_a_goal_among_pedestrians_comes_to_rest_at_it(launch):
    rec = launch.rec
    _ready(launch)
    t0 = time.time() + 1.0
    peds = load_scenario("headon-2").instantiate(0)
    inject = launch.inject("headon-2", t0)
    t_go = time.time()
    n = len(rec.statuses)
    out = launch.run("go", "--to", "25,0", "--wait", "--quiet", timeout_s=120.0)
    assert out.returncode == 0, (out.stdout, out.stderr)
    assert "succeeded" in out.stdout
    launch.procs.stop(inject)
    final = [s for s in rec.statuses[n:] if s.state == "succeeded"]
    assert final, rec.statuses[-5:]
    rest = wait_until(lambda: [s for s in rec.states if s.stamp_s >= final[0].stamp_s
                               and abs(s.v_mps) <= REST_MPS], 5.0, message="at rest")[0]
    gap_m = _distance_m(rest, (25.0, 0.0))
    assert gap_m <= GOAL_TOLERANCE_M
    # and it holds there
    wait_until(lambda: rec.robot.stamp_s >= rest.stamp_s + 2.0, 10.0, message="2 s more")
    held = [s for s in rec.states if s.stamp_s >= rest.stamp_s]
    assert max(_distance_m(s, (rest.x_m, rest.y_m)) for s in held) < 0.01
    run = [s for s in rec.states if s.stamp_s >= t_go and s.stamp_s <= rest.stamp_s]
    clear = min(float(np.min(np.hypot(*(peds.positions(s.stamp_s - t0) - [s.x_m, s.y_m]).T)))
                for s in run) - ROBOT.radius_m - 0.3
    print(f"\nMISSION goal: at rest at ({rest.x_m:.3f}, {rest.y_m:.3f}), {gap_m:.3f} m from "
          f"(25, 0) after "
          f"{rest.stamp_s - t_go:.1f} s, top speed {max(s.v_mps for s in run):.2f} m/s, "
          f"min clearance {clear:.2f} m")
    launch.check_alive()


def test_no_progress_in_a_blocked_corridor_aborts_with_the_reason(launch):
    rec = launch.rec
    _ready(launch)
    start = rec.robot
    assert start.x_m < 30.0 and abs(start.y_m) < 0.3, "the corridor test needs y = 0, x < 30"
    inject = launch.inject(str(CORRIDOR))
    n = len(rec.statuses)
    out = launch.run("go", "--to", "50,0", "--width", "1", "--wait", "--quiet", "--json",
                     timeout_s=120.0)
    launch.procs.stop(inject)
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert '"state": "aborted"' in out.stdout and "no progress for 10 s" in out.stdout
    aborted = next(s for s in rec.statuses[n:] if s.state == "aborted")
    rest = wait_until(lambda: [s for s in rec.states if s.stamp_s >= aborted.stamp_s
                               and abs(s.v_mps) <= REST_MPS], 5.0, message="at rest")[0]
    assert rest.x_m < 33.0 - ROBOT.radius_m - 0.3                 # stopped short of him
    # the no-progress timer from outside: the last time the robot got 0.1 m (progress_min_m)
    # further along the mission's path (from where it stood when taken) than the time before
    taken = next(s for s in rec.statuses[n:] if s.state == "active")
    at_start = next(s for s in rec.states if s.stamp_s >= taken.stamp_s - 1e-6)
    path = Polyline(np.array([[at_start.x_m, at_start.y_m], [50.0, 0.0]]))
    best_m, best_s = -math.inf, None
    for st in rec.states:
        s_m = path.project(np.array([st.x_m, st.y_m]))
        if at_start.stamp_s <= st.stamp_s <= aborted.stamp_s and s_m > best_m + 0.1:
            best_m, best_s = s_m, st.stamp_s
    stuck_s = aborted.stamp_s - best_s
    assert 10.0 - TICK_S <= stuck_s <= 10.0 + SLACK_S
    slowed = [s for s in rec.states if s.stamp_s <= aborted.stamp_s and s.v_mps > 0.1]
    print(f"\nMISSION corridor: stopped at x = {rest.x_m:.2f} m; aborted {stuck_s:.2f} s after "
          f"its last 0.1 m of progress, {aborted.stamp_s - slowed[-1].stamp_s:.1f} s after it "
          f"slowed below 0.1 m/s ({aborted.reason})")
    launch.check_alive()


def test_cancel_brakes_to_rest_and_a_second_go_starts_from_there(launch):
    rec = launch.rec
    start, inject, go, n = launch.go_ahead(20.0, "go")
    wait_until(lambda: rec.robot.v_mps >= 1.5 and rec.robot.x_m >= start.x_m + 3.0, 60.0, 0.02,
               "the robot driving at speed")
    out = launch.run("cancel")
    assert out.returncode == 0 and "cancelled" in out.stdout, (out.stdout, out.stderr)
    cancelled = next(s for s in rec.statuses[n:] if s.state == "cancelled")
    assert go.wait(20.0) == 1                                    # its mission did not succeed
    before = [s for s in rec.states if s.stamp_s <= cancelled.stamp_s]
    v0 = before[-1].v_mps
    rest = next(s for s in rec.states if s.stamp_s >= cancelled.stamp_s
                and abs(s.v_mps) <= REST_MPS)
    brake_s = rest.stamp_s - cancelled.stamp_s
    bound_s = v0 / abs(ROBOT.brake_accel_mps2) + TICK_S
    assert brake_s <= bound_s + SLACK_S
    out = launch.run("status")
    assert out.returncode == 0 and "cancelled" in out.stdout
    # a second go starts from where it stands
    x1, y1 = rest.x_m, rest.y_m
    n = len(rec.statuses)
    out = launch.run("go", "--to", f"{x1 + 6.0},{y1}", "--wait", "--quiet", timeout_s=60.0)
    assert out.returncode == 0, (out.stdout, out.stderr)
    second = next(s for s in rec.statuses[n:] if s.state == "active")
    assert second.progress_m + second.remaining_m == pytest.approx(6.0, abs=0.05)
    assert _distance_m(rec.robot, (x1 + 6.0, y1)) <= GOAL_TOLERANCE_M
    launch.procs.stop(inject)
    print(f"\nMISSION cancel: at rest {brake_s:.3f} s after the cancel from {v0:.2f} m/s "
          f"(bound {bound_s:.3f} s), {rest.x_m - before[-1].x_m:.2f} m on")
    launch.check_alive()


def test_a_replaced_mission_is_followed_from_where_the_robot_is_and_a_refused_one_changes_nothing(
        launch):
    rec = launch.rec
    start, inject, first, n = launch.go_ahead(25.0, "go1")
    wait_until(lambda: rec.robot.x_m >= start.x_m + 4.0, 60.0, 0.02, "the robot 4 m on")
    here = rec.robot
    goal = (here.x_m + 8.0, here.y_m + 2.0)
    second = launch.start("go", "--to", f"{goal[0]},{goal[1]}", "--wait", "--quiet",
                          "--id", "second", name="go2")
    wait_until(lambda: rec.status_of("second") is not None, 20.0, message="the second mission")
    assert first.wait(20.0) == 1                                 # replaced: not succeeded
    replaced = [s for s in rec.statuses[n:] if s.state == "cancelled"
                and "replaced by second" in s.reason]
    assert replaced
    # a mission outside the fence is refused with the reason; the second one goes on
    out = launch.run("go", "--to", f"{here.x_m},100")
    assert out.returncode == 2 and "geofence" in out.stderr, (out.stdout, out.stderr)
    assert rec.status_of("second").state == "active"
    x_refused = rec.robot.x_m
    wait_until(lambda: rec.robot.x_m > x_refused + 0.5 or rec.status_of("second").state
               == "succeeded", 20.0, message="the robot still going")
    assert second.wait(60.0) == 0, launch.procs.log(second)
    launch.procs.stop(inject)
    # its path starts where the robot was when the bridge took it (the same tick's state)
    active = next(s for s in rec.statuses if s.id == "second" and s.state == "active")
    at_switch = next(s for s in rec.states if s.stamp_s >= active.stamp_s - 1e-6)
    assert active.progress_m + active.remaining_m == pytest.approx(_distance_m(at_switch, goal),
                                                                   abs=0.1)
    assert at_switch.x_m > here.x_m and at_switch.v_mps > 1.0      # taken on the move
    assert _distance_m(rec.robot, goal) <= GOAL_TOLERANCE_M
    print(f"\nMISSION replace: taken at x = {at_switch.x_m:.2f} m at {at_switch.v_mps:.2f} m/s, "
          f"path {active.progress_m + active.remaining_m:.2f} m to the new goal; at rest "
          f"{_distance_m(rec.robot, goal):.3f} m from it")
    launch.check_alive()
