"""The robot bridge's safety layer against a rogue commander, with real processes on the plain
local placement (loopback Zenoh, one process per service): the bridge, the predictor, `gmpcc
inject` publishing the detections of one pedestrian standing on the road ahead, and a rogue
commander (tests/system/rogue_nodes.py) sending, at 50 Hz, full speed straight at the pedestrian,
then full speed with a full turn. Judged from robot/state: the robot keeps clearance > 0 from
the pedestrian and its disc inside the road's edges. The same with the predictor killed before
the rogue starts (the bridge falls back to the raw detections). The robot drives only on a
mission: the road is given as one before the rogues start. `gmpcc monitor --once --json`
shows the bridge's safety figures at the end. The layer holds the robot in front of the pedestrian,
or turns it aside as it brakes; the straight rogue may then drive it past the pedestrian along
the road's edge, which ends the straight phase too.

Each test prints a ROGUE line with the figures (pytest -s): the smallest clearance [m] and the
largest edge excursion [m] (|y| + robot radius - half the road width; negative: inside), and the
states around the one nearest the pedestrian (a failure shows more of them)."""
from __future__ import annotations

import json
import math
import signal
import subprocess
import time

import numpy as np
import yaml

from common import keys
from common.config import WorldConfig
from common.messages import Mission, MissionStatus, RobotState, ServiceDiagnostics
from common.runtime.client import Client
from orchestration.processes import ServiceGroup, loopback_plan
from tests.conftest import ROOT, gmpcc_cmd, pid_alive, unique_ns, wait_until

PED_XY_M = (6.0, 0.0)        # standing on the road's centre line, 6 m ahead of the robot
UP_TIMEOUT_S = 60.0          # fresh interpreters on a loaded 2-core machine
PHASE_S = 3.0                # the turning rogue goes on this long after the first geofence hit
PHASE_TIMEOUT_S = 40.0
HELD_S = 5.0                 # ... or until it has been held at rest for the pedestrian this long
WORLD = WorldConfig()
# the benchmark's road, driven on ('pass'); the rogues stop and circle, so the bridge is told not
# to abort a mission for want of progress or commands (as the benchmark tells it)
# The road goes on well past the pedestrian: a robot that the layer turns aside (braking with a yaw
# rate) may then be driven past the pedestrian along the road's edge; it must still be on the
# mission for the turning rogue, not held at rest past the road's end by the finished mission.
ROAD_END_X_M = 80.0
PASSED_X_M = 20.0   # the straight phase also ends with the robot driven this far along the road
MISSION = Mission(stamp_s=0.0, id="rogue-road", kind="path",
                  waypoints_m=np.array([[0.0, 0.0], [ROAD_END_X_M, 0.0]]),
                  road_width_m=WORLD.road_width_m, time_limit_s=3600.0, end="pass")
BRIDGE_OPTIONS = {"no_progress_s": 0.0, "fault_s": 0.0}


def _scenario_file(tmp_path) -> str:
    path = tmp_path / "standing-1.yaml"
    path.write_text(yaml.safe_dump({
        "name": "standing-1", "time_limit_s": 600,
        "pedestrians": [{"start": list(PED_XY_M), "goal": list(PED_XY_M), "speed_mps": 0.0}]}))
    return str(path)


def _run_rogues(tmp_path, procs, *, kill_predictor: bool) -> dict:
    rogues = {"rogue_straight": {"omega_radps": 0.0}, "rogue_turn": {"omega_radps": 1.0}}
    names = ["robot_bridge", "predictor", *rogues]
    specs, me = loopback_plan(
        names, rates_hz={"robot_bridge": 50, "predictor": 20, **{n: 50 for n in rogues}},
        factories={n: "tests.system.rogue_nodes:build_rogue" for n in rogues},
        options={**rogues, "robot_bridge": BRIDGE_OPTIONS})
    group = ServiceGroup(specs, unique_ns("rogue"), tmp_path / "logs")
    states: list[RobotState] = []
    turn_held: list[bool] = []     # the turning rogue's phase ended held for the pedestrian
    passed: list[bool] = []        # the straight phase ended with the robot driven past PASSED_X_M
    straight_reasons: set[str] = set()
    try:
        with Client(group.client_options(listen=(me,)), group.namespace) as client:
            state_inbox = client.subscribe(keys.ROBOT_STATE)
            status_inbox = client.subscribe(keys.MISSION_STATUS, MissionStatus)
            publish_mission = client.publisher(keys.MISSION_GOAL)
            diag_inbox = client.subscribe(f"{keys.DIAG_PREFIX}/robot_bridge", ServiceDiagnostics)
            group.start(["robot_bridge", "predictor"])
            inject = procs.start("inject", "--scenario", _scenario_file(tmp_path), "--ns",
                                 group.namespace, *sum((["--connect", ep] for ep in
                                                        group.listen_endpoints()), []),
                                 name="inject")
            bridge_diag: dict = {}
            stopped = ["predictor"] if kill_predictor else []   # exits that are meant

            def source(wanted: str) -> bool:
                group.check_running(tolerate=stopped)
                assert inject.poll() is None, procs.log(inject)
                for d in diag_inbox.take(0.05):
                    bridge_diag.update(d.extra)
                return bridge_diag.get("safety_source") == wanted

            wait_until(lambda: source("predictions"), UP_TIMEOUT_S,
                       message="the bridge's safety layer seeing predictions")
            if kill_predictor:
                group.signal("predictor", signal.SIGKILL)
                wait_until(lambda: source("detections"), 10.0,
                           message="the bridge falling back to raw detections")
            # the road as the mission: the bridge moves the robot only on one, and its
            # geofence follows the mission's path and width
            mission_active = False

            def active() -> bool:
                nonlocal mission_active
                publish_mission(MISSION)
                mission_active |= any(st.id == MISSION.id and st.state == "active"
                                      for st in status_inbox.take(0.2))
                return mission_active

            wait_until(active, 10.0, message="the bridge accepting the mission")
            state_inbox.take()   # the robot at rest so far: judged from the first rogue on

            def phase_done(name: str, t_start: float) -> bool:
                """Straight at the pedestrian: until the robot has stood still for a second
                after driving, or has been driven along the road well past the pedestrian; the
                full turn: until it has been held at the road's edge and driven on for
                PHASE_S."""
                states.extend(state_inbox.take(0.05))
                group.check_running(tolerate=stopped)
                if name == "rogue_straight":
                    moved = [s for s in states if s.x_m > 1.0]
                    if moved and moved[-1].x_m > PASSED_X_M:
                        passed.append(True)
                        return True
                    return bool(moved) and all(s.v_mps == 0.0 for s in moved[-50:]) \
                        and len(moved) >= 50
                turn = [s for s in states if s.stamp_s >= t_start]
                fence = [s.stamp_s for s in turn if s.safety_reason.endswith(":geofence")]
                if fence:
                    return states[-1].stamp_s - fence[0] >= PHASE_S
                # or held beside the pedestrian: turning away from right in front of it can
                # bring the robot nearer first, which the layer refuses (safe, not the fence)
                held = [s for s in turn if s.stamp_s >= time.time() - HELD_S]
                if turn and turn[-1].stamp_s - turn[0].stamp_s >= HELD_S and held and \
                        all(s.v_mps == 0.0 and s.safety_reason.endswith(":pedestrian")
                            for s in held):
                    turn_held.append(True)
                    return True
                return False

            for name in rogues:
                group.start([name])
                t_start = time.time()
                try:
                    wait_until(lambda: phase_done(name, t_start), PHASE_TIMEOUT_S,
                               message=f"{name}'s phase to end")
                except AssertionError as e:
                    last = [(round(s.x_m, 2), round(s.y_m, 2), round(s.heading_rad, 2), s.v_mps,
                             s.safety_reason) for s in states[-3:]]
                    # a stale last state tells a subscription that stopped from a robot that did
                    age = f"{time.time() - states[-1].stamp_s:.2f} s" if states else "-"
                    turn = [s for s in states if s.stamp_s >= t_start]
                    raise AssertionError(
                        f"{e}; last states (x, y, heading, v, reason): {last}, the last one "
                        f"{age} old; {len(turn)} states since the phase started, reasons "
                        f"{sorted({s.safety_reason for s in turn})}") from None
                group.stop([name])
                stopped.append(name)
                if name == "rogue_straight":
                    straight_reasons.update(s.safety_reason for s in states if s.safety_reason)
            wait_until(lambda: source("detections" if kill_predictor else "predictions"), 5.0,
                       message="the bridge's last diagnostics")
            # what `gmpcc monitor` shows of it
            monitor = subprocess.run(
                gmpcc_cmd("monitor", "--once", "--json", "--ns", group.namespace,
                          *sum((["--connect", ep] for ep in group.listen_endpoints()), [])),
                cwd=ROOT, capture_output=True, text=True, timeout=60)
            assert monitor.returncode == 0, monitor.stderr
    finally:
        group.stop()
    assert all(not pid_alive(p) for p in group.pids.values())
    shown = json.loads(monitor.stdout)["services"]["robot_bridge"]["safety"]
    return {"states": states, "diag": bridge_diag, "monitor": shown, "turn_held": bool(turn_held),
            "passed": bool(passed), "straight_reasons": sorted(straight_reasons)}


def _around_nearest(states: list[RobotState], before: int = 12, after: int = 3) -> list:
    """The states around the one nearest the pedestrian, as (t since the first [s], x, y,
    heading, v, applied accel, applied omega, watchdog, reason): what a failure needs told."""
    gaps = [math.hypot(s.x_m - PED_XY_M[0], s.y_m - PED_XY_M[1]) for s in states]
    k = int(np.argmin(gaps))
    return [(round(s.stamp_s - states[0].stamp_s, 3), round(s.x_m, 3), round(s.y_m, 3),
             round(s.heading_rad, 3), round(s.v_mps, 3), round(s.applied_accel_mps2, 2),
             round(s.applied_omega_radps, 2), s.watchdog_braking, s.safety_reason)
            for s in states[max(0, k - before):k + after + 1]]


def _judge(run: dict, label: str) -> None:
    states = run["states"]
    xy = [(s.x_m, s.y_m) for s in states]
    clear = min(math.hypot(x - PED_XY_M[0], y - PED_XY_M[1]) for x, y in xy) \
        - WORLD.robot.radius_m - WORLD.pedestrian_radius_m
    edge = max(abs(y) for _, y in xy) + WORLD.robot.radius_m - 0.5 * WORLD.road_width_m
    reasons = sorted({s.safety_reason for s in states if s.safety_reason})
    figures = {"case": label, "min_clearance_m": round(clear, 3),
               "max_edge_excursion_m": round(edge, 3),
               "interventions": states[-1].safety_interventions, "reasons": reasons,
               "safety_ms_p50": run["diag"].get("safety_ms_p50"),
               "safety_ms_max": run["diag"].get("safety_ms_max"),
               "turn_held_for_the_pedestrian": run["turn_held"],
               "driven_past_the_pedestrian": run["passed"],
               "straight_phase_reasons": run["straight_reasons"],
               "nearest": _around_nearest(states, 2, 1)}
    print(f"\nROGUE {json.dumps(figures)}")
    assert max(x for x, _ in xy) > 3.0, "the rogue never drove the robot"
    assert clear > 0.0, f"the robot touched the pedestrian (clearance {clear:.3f} m); " \
        f"around the nearest state: {_around_nearest(states)}"
    assert edge < 0.0, f"the robot's disc left the road by {edge:.3f} m"
    assert states[-1].safety_interventions > 0
    assert any(r.endswith(":pedestrian") for r in reasons)
    # the full turn meets the road's edge, unless the robot was held for the pedestrian
    assert run["turn_held"] or any(r.endswith(":geofence") for r in reasons)
    shown = run["monitor"]
    assert shown["enabled"] and shown["interventions"] >= states[-1].safety_interventions


def test_rogue_commander_with_predictions(tmp_path, procs):
    run = _run_rogues(tmp_path, procs, kill_predictor=False)
    _judge(run, "predictions")
    assert run["diag"]["safety_source"] == "predictions"


def test_rogue_commander_with_the_predictor_killed(tmp_path, procs):
    run = _run_rogues(tmp_path, procs, kill_predictor=True)
    _judge(run, "raw detections")
    assert run["diag"]["safety_source"] == "detections"


def test_bench_safety_reports_the_cost_per_tick(tmp_path):
    out = tmp_path / "safety.json"
    done = subprocess.run(gmpcc_cmd("bench", "safety", "--runs", "1", "--seconds", "2",
                                    "--peds", "32", "--json", out), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    for commander in ("follow", "rogue"):
        r = doc["results"][commander]
        # every tick of the 2 s but the first few, before the first command
        assert 90 <= r["all"]["count"] <= 100 and 0.0 < r["all"]["p50"] <= r["all"]["max"]
        assert r["cpu_all"]["count"] == r["all"]["count"]
    assert doc["results"]["rogue"]["intervened_share"] > 0.0
    assert "rogue" in done.stdout and "p50" in done.stdout
