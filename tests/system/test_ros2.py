"""The planner on a ROS 2 robot, with real rclpy processes (the 'ros2' extra; no ROS install):
`gmpcc launch deploy/ros2.yaml` (robot bridge with driver: ros2, the three planners, the ROS 2
gateway) against a ROS 2 test base (tests/ros2/base.py: a velocity-controlled unicycle on
cmd_vel / odom) and a ROS 2 pedestrian publisher (tests/ros2/peds.py: headon-2's pedestrians as
a PoseArray), with a ROS 2 listener (tests/ros2/listen.py) recording /diagnostics, the paths,
the markers and the mission status. DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST) on a domain of this module's own.

The tests share the launch and run in file order: head-on encounter; a goal from ROS 2's
goal_pose; odometry stopped (then a fresh base where the robot stood); MPCC killed last.
Every process is started with subprocess and stopped by PID.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy", reason="needs the ros2 extra: pip install -e '.[ros2]'")

from common import keys  # noqa: E402
from common.config import RobotConfig, WorldConfig  # noqa: E402
from common.placement import DEPLOY_DIR  # noqa: E402
from common.runtime.client import Client  # noqa: E402
from common.runtime.session import SessionOptions  # noqa: E402
from sim.scenarios import load_scenario  # noqa: E402
from tests.conftest import ROOT, Processes, endpoint, pid_alive, unique_ns, wait_until  # noqa: E402
from tests.system.test_mission import Recorder  # noqa: E402

SERVICES = ("robot_bridge", "predictor", "guidance", "mpcc")
UP_TIMEOUT_S = 120.0
ROBOT = RobotConfig()
WORLD = WorldConfig()
TICK_S = 0.02
SLACK_S = 0.15
ODOM_MAX_AGE_S = 0.2
CMD_TIMEOUT_S = 0.25
START_X_M = -1.0


def ros_env(domain: int) -> dict:
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_DOMAIN_ID": str(domain), "PYTHONPATH": str(ROOT)}


def read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:   # a line being written
            pass
    return out


class RosLaunch:
    def __init__(self, tmp: Path, domain: int):
        self.tmp, self.domain = tmp, domain
        self.env = ros_env(domain)
        self.procs = Processes(tmp)
        self.ns = unique_ns("ros2")
        self.base = None
        self.base_log = None
        self.n_base = 0

    def script(self, module: str, *args: str, name: str) -> subprocess.Popen:
        err = open(self.tmp / f"{name}.err", "w")
        p = subprocess.Popen([sys.executable, "-m", module, *map(str, args)], cwd=ROOT,
                             env=self.env, stdout=subprocess.DEVNULL, stderr=err, text=True)
        err.close()
        p.log_path = err.name
        self.procs.started.append(p)
        return p

    def start_base(self, x0: float = 0.0, y0: float = 0.0) -> None:
        self.n_base += 1
        self.base_log = self.tmp / f"cmds-{self.n_base}.jsonl"
        self.base = self.script("tests.ros2.base", "--log", self.base_log, "--x0", x0,
                                "--y0", y0, name=f"base-{self.n_base}")

    def cmds(self) -> list[dict]:
        return read_jsonl(self.base_log)

    def placement(self) -> tuple[str, list[str]]:
        data = yaml.safe_load((DEPLOY_DIR / "ros2.yaml").read_text())
        data["namespace"] = self.ns
        for svc in data["services"].values():
            svc["listen"] = [endpoint()]
            svc["config"] = str((DEPLOY_DIR / svc["config"]).resolve())
        path = self.tmp / "placement.yaml"
        path.write_text(yaml.safe_dump(data))
        return str(path), [s["listen"][0] for s in data["services"].values()]

    def gmpcc(self, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cli", *args, "--ns", self.ns, "--connect",
                               self.endpoints[0]], cwd=ROOT, env=self.env, capture_output=True,
                              text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros2")
    launch = RosLaunch(tmp, 1 + os.getpid() % 100)
    client = rec = None
    try:
        launch.start_base(START_X_M)
        launch.listen_log = tmp / "listen.jsonl"
        launch.script("tests.ros2.listen", "--out", launch.listen_log, name="listen")
        placement, launch.endpoints = launch.placement()
        err = open(tmp / "launch.err", "w")
        p = subprocess.Popen([sys.executable, "-m", "cli", "launch", placement, "--log-dir",
                              str(tmp / "logs")], cwd=ROOT, env=launch.env,
                             stdout=subprocess.DEVNULL, stderr=err, text=True)
        err.close()
        launch.procs.started.append(p)
        client = Client(SessionOptions(connect=tuple(launch.endpoints)), launch.ns)
        rec = launch.rec = Recorder(client)
        launch.plans = client.subscribe(keys.MPCC_PLAN)

        def ready():
            return (rec.alive >= {*SERVICES, "ros2_gateway"} and set(rec.diag) >= set(SERVICES)
                    and all(rec.diag[n].inputs["state"]["received"] > 0 for n in ("guidance", "mpcc")))
        wait_until(ready, UP_TIMEOUT_S, 0.1, "every service alive and linked")
        yield launch
    finally:
        if rec is not None:
            rec.stop()
        launch.procs.stop_all()
        if client is not None:
            client.close()


def _report(what: str, **figures) -> None:
    print(f"\n[ros2] {what}: " + ", ".join(f"{k}={v}" for k, v in figures.items()))


def test_the_robot_starts_where_odometry_says(ros):
    """The base starts 1 m behind the bridge's configured start (0, 0): the bridge's state is
    its odometry."""
    s = ros.rec.robot
    assert abs(s.x_m - START_X_M) < 1e-6 and abs(s.y_m) < 1e-6 and s.v_mps == 0.0


def test_headon_with_guidance_on_a_ros2_base(ros):
    rec = ros.rec
    t0 = time.time()
    peds = ros.script("tests.ros2.peds", "--t0", repr(t0), name="peds")
    wait_until(lambda: (d := rec.diag.get("mpcc")) is not None and d.stamp_s > t0 + 0.5
               and 0.0 <= d.inputs["predictions"]["age_s"] < 0.5, 30.0, 0.05,
               "predictions from ROS 2 pedestrians reaching the MPCC")
    n0 = len(rec.states)
    ros.plans.take()
    out = ros.gmpcc("go", "--to", "25,0", "--end", "pass", "--wait", "--quiet", "--json",
                    timeout_s=120.0)
    ros.procs.stop(peds)
    assert out.returncode == 0, out.stdout + out.stderr
    states = rec.states[n0:]
    moving = [s for s in states if s.v_mps > 0.05]
    assert moving
    truth = load_scenario("headon-2").instantiate(0)
    clearance = min(float(np.min(np.hypot(*(truth.positions(s.stamp_s - t0) - [s.x_m, s.y_m]).T)))
                    for s in moving) - ROBOT.radius_m - WORLD.pedestrian_radius_m
    x_max = max(s.x_m for s in states)
    methods = [p.method for p in ros.plans.take()]
    guided = methods.count("guidance") / max(len(methods), 1)
    _report("head-on", duration_s=round(moving[-1].stamp_s - moving[0].stamp_s, 2),
            min_clearance_m=round(clearance, 3), x_max=round(x_max, 2),
            plans_following_guidance=f"{100 * guided:.0f}%")
    assert guided > 0.5, f"{guided:.2f} of the plans followed guidance"
    assert clearance > 0.0, f"collision: clearance {clearance:.3f} m"
    assert x_max > 25.0
    # every command the base got is finite, within the robot's limits
    cmds = ros.cmds()
    assert cmds and all(math.isfinite(c["v"]) and math.isfinite(c["w"]) for c in cmds)
    assert max(c["v"] for c in cmds) <= ROBOT.v_max_mps + 1e-9
    assert max(abs(c["w"]) for c in cmds) <= ROBOT.omega_max_radps + 1e-9


def test_ros2_topics_carry_paths_markers_diagnostics_and_status(ros):
    recs = read_jsonl(ros.listen_log)
    topics = {r["topic"] for r in recs}
    assert {"/gmpcc/plan", "/gmpcc/guidance", "/gmpcc/markers", "/diagnostics",
            "/gmpcc/mission_status"} <= topics, topics
    assert max(r["n"] for r in recs if r["topic"] == "/gmpcc/plan") > 10
    assert any({"pedestrians", "predictions", "guidance"} <= set(r["ns"])
               for r in recs if r["topic"] == "/gmpcc/markers")
    last = [r for r in recs if r["topic"] == "/diagnostics"][-1]
    by_name = {s["name"]: s for s in last["status"]}
    assert set(by_name) >= set(SERVICES)
    rates = {}
    for name in SERVICES:
        v = by_name[name]["values"]
        assert v["alive"] == "True"
        for k in ("rate_hz", "target_hz", "compute_ms_p50", "compute_ms_p95", "compute_ms_max",
                  "overruns", "rejected"):
            assert k in v, (name, k)
        rates[name] = float(v["rate_hz"])
        assert abs(rates[name] - float(v["target_hz"])) < 0.2 * float(v["target_hz"]), (name, v)
    _report("/diagnostics", **rates)
    assert any(r["status"]["state"] == "succeeded" for r in recs
               if r["topic"] == "/gmpcc/mission_status")


def test_a_goal_pose_from_ros2_starts_a_mission(ros):
    rec = ros.rec
    x0 = rec.robot.x_m
    goal = ros.tmp / "goal.jsonl"
    p = ros.script("tests.ros2.listen", "--out", goal, "--goal", f"{x0 + 4:.2f},0",
                   name="goal")
    try:
        st = wait_until(lambda: next((s for s in reversed(rec.statuses)
                                      if s.id.startswith("ros2-") and s.state == "succeeded"),
                                     None), 60.0, 0.1, "the goal_pose mission to succeed")
    finally:
        ros.procs.stop(p)
    assert abs(rec.robot.x_m - (x0 + 4)) < 0.35
    statuses = [r for r in read_jsonl(goal) if r["topic"] == "/gmpcc/mission_status"]
    assert any(r["status"]["id"] == st.id for r in statuses), "status not on ROS 2"
    _report("goal_pose", mission=st.id, at=round(rec.robot.x_m, 2))


def _drive(ros, dx_m: float) -> None:
    """Start a mission dx_m ahead (no pedestrians) and wait until the robot is at speed."""
    rec = ros.rec
    if getattr(ros, "empty", None) is None:   # without detections the MPCC crawls
        ros.empty = ros.script("tests.ros2.peds", "--empty", name="empty")
    x0 = rec.robot.x_m
    out = ros.gmpcc("go", "--to", f"{x0 + dx_m:.2f},0", "--quiet")
    assert out.returncode == 0, out.stdout + out.stderr
    wait_until(lambda: rec.robot.v_mps > 1.2, 30.0, 0.02, "the robot at speed")


def _first_zero_after(cmds: list[dict], t_s: float) -> float | None:
    """The time of the first zero set-point after t_s, of a run of zeros from there on."""
    after = [c for c in cmds if c["t"] > t_s]
    for i, c in enumerate(after):
        if c["v"] == 0.0 and all(d["v"] == 0.0 for d in after[i:]):
            return c["t"]
    return None


def test_odometry_stopped_the_bridge_stops_the_base(ros):
    rec = ros.rec
    _drive(ros, 30.0)
    v = rec.robot.v_mps
    t_kill = time.time()
    ros.base.send_signal(signal.SIGUSR1)   # odometry stops; the base still takes commands
    wait_until(lambda: len([c for c in ros.cmds() if c["t"] > t_kill + 1.0]) > 5, 10.0, 0.05,
               "commands after the odometry stopped")
    t_zero = _first_zero_after(ros.cmds(), t_kill)
    assert t_zero is not None, "the base was not stopped"
    dt = t_zero - t_kill
    d = rec.diag["robot_bridge"]
    wait_until(lambda: "odometry" in rec.diag["robot_bridge"].extra.get("driver_stop_reason", ""),
               5.0, 0.05, "the reason in the bridge's diagnostics")
    reason = rec.diag["robot_bridge"].extra["driver_stop_reason"]
    _report("odometry stopped", v_mps=round(v, 2), zero_after_s=round(dt, 3), reason=reason)
    assert dt <= ODOM_MAX_AGE_S + 0.02 + TICK_S + SLACK_S
    assert d is not None
    # a new base where the robot stood: odometry is back, the robot can go on
    last = rec.robot
    ros.procs.stop(ros.base)
    ros.start_base(last.x_m, last.y_m)
    wait_until(lambda: rec.diag["robot_bridge"].extra.get("driver_stop_reason") == ""
               and rec.diag["robot_bridge"].stamp_s > time.time() - 1.5, 30.0, 0.1,
               "odometry back")


def test_mpcc_killed_the_base_gets_zero_velocity_within_the_watchdog_bound(ros):
    rec = ros.rec
    out = ros.gmpcc("cancel", "--quiet")
    wait_until(lambda: rec.robot.v_mps < 0.02, 30.0, 0.05, "at rest after the cancel")
    _drive(ros, 30.0)
    pid = rec.diag["mpcc"].pid
    v = rec.robot.v_mps
    t_kill = time.time()
    os.kill(pid, signal.SIGKILL)
    wait_until(lambda: not pid_alive(pid), 5.0, 0.01, "the MPCC gone")
    bound_s = CMD_TIMEOUT_S + v / abs(ROBOT.brake_accel_mps2) + TICK_S + SLACK_S
    wait_until(lambda: _first_zero_after(ros.cmds(), t_kill) is not None
               and ros.cmds()[-1]["t"] > t_kill + bound_s + 0.5, 15.0, 0.05, "zero commands")
    t_zero = _first_zero_after(ros.cmds(), t_kill)
    dt = t_zero - t_kill
    _report("MPCC killed", v_mps=round(v, 2), zero_after_s=round(dt, 3), bound_s=round(bound_s, 3))
    assert out.returncode in (0, 1, 2, 3), out
    assert dt <= bound_s
    # decreasing set-points down to zero (the watchdog brakes, it does not jump)
    ramp = [c["v"] for c in ros.cmds() if t_kill + CMD_TIMEOUT_S - 0.05 <= c["t"] <= t_zero]
    assert all(b <= a + 1e-9 for a, b in zip(ramp, ramp[1:]))
    assert len(ramp) > 3


def test_bench_latency_ros2_detection_to_cmd_vel(tmp_path):
    """`gmpcc bench latency --ros2`, small: every completed trial has its cmd_vel."""
    out_json = tmp_path / "lat.json"
    env = ros_env(101 + os.getpid() % 50)
    p = subprocess.run([sys.executable, "-m", "cli", "bench", "latency", "--ros2", "--launches",
                        "1", "--trials", "8", "--json", str(out_json)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    doc = json.loads(out_json.read_text())
    assert doc["ros2"] is True
    lat = doc["latency_ms"]
    assert lat["e2e_cmd_vel"]["count"] >= 6
    assert lat["e2e_cmd_vel"]["p50"] >= lat["e2e"]["p50"]
    _report("bench latency --ros2", e2e_cmd_vel_p50=lat["e2e_cmd_vel"]["p50"],
            e2e_p50=lat["e2e"]["p50"])
