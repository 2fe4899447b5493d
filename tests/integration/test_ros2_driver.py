"""The robot bridge's ros2 driver against the ROS 2 test base in a process of its own
(tests/ros2/base.py), each test on a ROS domain of its own, DDS on loopback: a wrong message
type on cmd_vel or odom is a clear error, non-finite odometry a counted rejection that stops
the base, and nothing non-finite is ever sent. Without the extra, the error names it."""
from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from common.config import RobotConfig
from tests.conftest import ROOT, wait_until

_DOMAINS = itertools.count(110 + os.getpid() % 50)


def test_without_the_extra_the_error_names_it():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "from services.robot_bridge.node import build_node\n"
            "try:\n    build_node(driver='ros2')\n"
            "except Exception as e:\n    print(type(e).__name__, e)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert "Ros2Unavailable" in out.stdout, out.stdout + out.stderr
    assert "pip install -e '.[ros2]'" in out.stdout


pytest.importorskip("rclpy", reason="needs the ros2 extra: pip install -e '.[ros2]'")

from services.robot_bridge.config import Ros2DriverConfig  # noqa: E402


@pytest.fixture
def domain(monkeypatch):
    d = next(_DOMAINS)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


@pytest.fixture
def base(tmp_path, domain):
    started = []

    def start(*args: str):
        log = tmp_path / f"cmds-{len(started)}.jsonl"
        p = subprocess.Popen([sys.executable, "-m", "tests.ros2.base", "--log", str(log), *args],
                             cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        p.cmds = lambda: [json.loads(line) for line in log.read_text().splitlines()
                          if line.endswith("}")] if log.exists() else []
        started.append(p)
        return p
    yield start
    for p in started:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def driver(**cfg):
    from services.robot_bridge.ros2_driver import Ros2Driver
    return Ros2Driver(Ros2DriverConfig(**cfg), RobotConfig())


@pytest.fixture
def drivers():
    """`driver(**cfg)`, each closed (zero sent, rclpy shut down) after the test."""
    made = []

    def make(**cfg):
        made.append(driver(**cfg))
        return made[-1]
    yield make
    for d in made:
        d.close()


def run_for(d, seconds: float, v: float = 1.0, omega: float = 0.1) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        d.update(time.time())
        d.send(0.0, omega, v)
        time.sleep(0.02)


def until_moving(d) -> None:
    wait_until(lambda: (run_for(d, 0.1), d.read(0).v_mps > 0.5)[1], 15.0, 0.0, "motion")


def test_wrong_type_on_odom_is_a_clear_error(base):
    base("--odom-type", "twist")
    with pytest.raises(RuntimeError, match=r"/odom carries geometry_msgs/msg/Twist, expected "
                                           r"nav_msgs/msg/Odometry"):
        driver(odom_wait_s=10.0)


def test_wrong_type_on_cmd_vel_is_a_clear_error(base, drivers):
    b = base("--twist")   # the base takes plain Twist; the driver sends TwistStamped
    d = drivers()
    wait_until(lambda: (run_for(d, 0.2), d.type_errors)[1], 15.0, 0.0, "the type error")
    assert "/cmd_vel carries geometry_msgs/msg/Twist, expected geometry_msgs/msg/TwistStamped" \
        in d.diagnostics()["driver_error"]
    assert b.cmds() == []   # DDS never matched the two


def test_plain_twist_with_cmd_vel_stamped_false(base, drivers):
    b = base("--twist")
    d = drivers(cmd_vel_stamped=False)
    until_moving(d)
    assert d.type_errors == []
    assert b.cmds()


def test_odometry_in_another_frame_is_named(base, drivers):
    base()
    d = drivers(odom_frame_id="map")
    wait_until(lambda: (run_for(d, 0.2), d.type_errors)[1], 10.0, 0.0, "the frame error")
    assert "odometry in frame 'odom', expected 'map'" in d.diagnostics()["driver_error"]


def test_non_finite_odometry_is_rejected_and_stops_the_base(base, drivers):
    b = base()
    d = drivers()
    until_moving(d)
    t_bad = time.time()
    b.send_signal(signal.SIGUSR2)
    wait_until(lambda: (run_for(d, 0.05), d.stop_reason)[1], 5.0, 0.0, "the stop")
    run_for(d, 0.3)
    assert d.base.odom_rejected > 0
    assert "odometry" in d.diagnostics()["driver_stop_reason"]
    late = [c for c in b.cmds() if c["t"] > time.time() - 0.2]
    assert late and all(c["v"] == 0.0 and c["w"] == 0.0 for c in late)
    assert all(math.isfinite(c["v"]) and math.isfinite(c["w"]) for c in b.cmds())
    assert math.isfinite(d.read(0).x_m)
    assert time.time() - t_bad < 5.0


def test_a_non_finite_request_goes_out_as_zero(base, drivers):
    b = base()
    d = drivers()
    run_for(d, 0.5)
    t = time.time()
    for _ in range(10):
        d.update(time.time())
        d.send(math.nan, math.inf, math.nan)
        time.sleep(0.02)
    wait_until(lambda: len([c for c in b.cmds() if c["t"] > t]) >= 5, 5.0, 0.05, "commands")
    late = [c for c in b.cmds() if c["t"] > t]
    assert all(c["v"] == 0.0 and c["w"] == 0.0 for c in late)
