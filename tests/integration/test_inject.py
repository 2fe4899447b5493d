"""`gmpcc inject` as a real process: refuses bad scenarios at start, publishes the scenario's
pedestrians on its time base (t = stamp - t0), stops on --duration and on SIGTERM."""
from __future__ import annotations

import subprocess
import time

import numpy as np

from common import keys
from common.messages import PedestrianDetections
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from sim.scenarios import load_scenario
from tests.conftest import ROOT, endpoint, gmpcc_cmd, wait_until


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(gmpcc_cmd("inject", *args), cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


def test_bad_scenario_file_is_refused_at_start_naming_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\npedestrians:\n  - {start: [1, 2], goal: [3, 4], speed_mps: fast}\n")
    r = _run("--scenario", str(bad), "--seed", "0", "--connect", endpoint())
    assert r.returncode == 2
    assert "pedestrians[0].speed_mps" in r.stderr and str(bad) in r.stderr
    bad.write_text("name: bad\nroad_width: 6\n")
    r = _run("--scenario", str(bad), "--connect", endpoint())
    assert r.returncode == 2 and "road_width" in r.stderr
    r = _run("--scenario", "no-such-scenario", "--connect", endpoint())
    assert r.returncode == 2 and "no-such-scenario" in r.stderr
    r = _run("--scenario", "headon-2", "--noise-std", "-1", "--connect", endpoint())
    assert r.returncode == 2 and "--noise-std" in r.stderr


def _listen(ns: str):
    ep = endpoint()
    client = Client(SessionOptions(listen=(ep,)), ns)
    return ep, client, client.subscribe(keys.PEDS_DETECTIONS, PedestrianDetections)


def test_inject_publishes_the_scenario_on_its_time_base_until_duration(procs, ns):
    ep, client, inbox = _listen(ns)
    with client:
        t0 = time.time() + 100.0      # scenario time 0 in the future: t = stamp - t0 < 0 works
        p = procs.start("inject", "--scenario", "headon-2", "--seed", "3", "--noise-std", "0",
                        "--duration", "1.5", "--t0", repr(t0), "--connect", ep, "--ns", ns,
                        name="inject")
        got: list[PedestrianDetections] = []
        wait_until(lambda: got.extend(inbox.take(0.1)) or len(got) >= 10, 20.0,
                   message="ten detection messages")
        assert p.wait(20.0) == 0, procs.log(p)           # ends by itself after --duration
        got.extend(inbox.take(0.2))
    peds = load_scenario("headon-2").instantiate(3)
    for d in got:
        assert d.ids.tolist() == [0, 1]
        np.testing.assert_allclose(d.positions_m, peds.positions(d.stamp_s - t0), atol=1e-6)
    stamps = np.array([d.stamp_s for d in got])
    assert np.all(np.diff(stamps) > 0)
    # about 20 Hz over 1.5 s: a loose count, only to see the rate option is used
    assert 10 <= len(got) <= 40


def test_inject_without_ids_stops_on_sigterm(procs, ns):
    ep, client, inbox = _listen(ns)
    with client:
        p = procs.start("inject", "--scenario", "random-4", "--seed", "0", "--no-ids",
                        "--rate", "50", "--connect", ep, "--ns", ns, name="inject")
        got: list[PedestrianDetections] = []
        wait_until(lambda: got.extend(inbox.take(0.1)) or len(got) >= 5, 20.0)
        assert procs.stop(p) == 0, procs.log(p)
    assert all(d.ids.tolist() == [-1] * 4 and d.positions_m.shape == (4, 2) for d in got)
    assert "stopped after" in procs.log(p)


def _meet_file(tmp_path) -> str:
    path = tmp_path / "meet.yaml"
    path.write_text("name: meet\npedestrian_model: social_force\ndetection_noise_std_m: 0.0\n"
                    "pedestrians:\n  - {start: [4.0, 0.1], goal: [-26.0, 0.1], speed_mps: 1.3}\n")
    return str(path)


def _inject_meeting(procs, ns, scenario: str, robot_xy) -> list[PedestrianDetections]:
    """Detections of inject over 4 s while a standing robot at `robot_xy` (None: no robot)
    publishes its state on robot/state at 20 Hz."""
    from common.messages import RobotState
    ep, client, inbox = _listen(ns)
    got: list[PedestrianDetections] = []
    with client:
        publish = client.publisher(keys.ROBOT_STATE)
        p = procs.start("inject", "--scenario", scenario, "--duration", "4", "--t0",
                        repr(time.time() + 0.5), "--connect", ep, "--ns", ns, name="inject")
        while p.poll() is None:
            if robot_xy is not None:
                publish(RobotState(stamp_s=time.time(), x_m=robot_xy[0], y_m=robot_xy[1],
                                   heading_rad=0.0, v_mps=0.0))
            got.extend(inbox.take(0.05))
        assert p.wait(20.0) == 0, procs.log(p)
        got.extend(inbox.take(0.2))
    return got


def test_social_force_pedestrians_react_to_the_robot_state(procs, ns, tmp_path):
    # one pedestrian walking down y = 0.1 towards a robot standing at (0, 0): it steps aside
    # for the robot it reads on robot/state, and walks straight on without one
    scenario = _meet_file(tmp_path)
    with_robot = _inject_meeting(procs, ns, scenario, (0.0, 0.0))
    without = _inject_meeting(procs, ns, scenario, None)
    assert len(with_robot) >= 20 and len(without) >= 20
    y_with = np.array([d.positions_m[0, 1] for d in with_robot])
    y_without = np.array([d.positions_m[0, 1] for d in without])
    assert np.allclose(y_without, 0.1, atol=0.02)
    assert np.abs(y_with - 0.1).max() > 0.3
    # and it never walked through the robot (centre distance >= the two radii, a graze aside)
    xy = np.array([d.positions_m[0] for d in with_robot])
    assert np.linalg.norm(xy, axis=1).min() > 0.3 + 0.325 - 0.03
