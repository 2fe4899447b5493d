"""`gmpcc launch`: placement files, services as processes started and stopped by PID, no
orphans, and the local placement's peer mesh (no router) on loopback."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import threading

import pytest
import yaml

from common import keys
from common.config import ConfigError
from common.placement import DEPLOY_DIR, LOCAL_PLACEMENT, load_placement
from common.runtime.session import SessionOptions, open_session
from common.runtime.tap import LivelinessWatch, Tap
from tests.conftest import endpoint, gmpcc_cmd, pid_alive, unique_ns, wait_until

TEST_NODE = "tests.integration.nodes:build_node"


def local_with_test_nodes(tmp_path, ns: str) -> tuple[str, dict]:
    """deploy/local.yaml with fresh loopback ports and the counter test node in every slot."""
    data = yaml.safe_load(LOCAL_PLACEMENT.read_text())
    data["namespace"] = ns
    for svc in data["services"].values():
        svc["listen"] = [endpoint()]
        svc["module"] = TEST_NODE
        svc.pop("config", None)  # the real services' configs; the test node takes none
    path = tmp_path / "placement.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path), data


class Launch:
    """A `gmpcc launch` process whose 'started NAME pid N' lines are collected."""

    def __init__(self, procs, placement: str):
        self.proc = procs.start("launch", placement, name="launch", stdout=subprocess.PIPE)
        self.pids: dict[str, int] = {}
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            hit = re.match(r"launch: started (\S+) pid (\d+)", line)
            if hit:
                self.pids[hit.group(1)] = int(hit.group(2))


def test_deploy_placements_load():
    for name in ("local", "robot", "laptop"):
        p = load_placement(DEPLOY_DIR / f"{name}.yaml")
        assert p.services and all(svc.listen for svc in p.services.values())
    robot, laptop = load_placement(DEPLOY_DIR / "robot.yaml"), load_placement(DEPLOY_DIR / "laptop.yaml")
    assert set(robot.services) == {"robot_bridge", "mpcc"}
    assert set(laptop.services) == {"predictor", "guidance"}
    # one dial per pair of services: the robot dials each of the laptop's, the laptop none, and
    # in a file each service dials those listed before it
    assert set(robot.connect) == {s.listen[0] for s in laptop.services.values()}
    assert laptop.connect == []
    assert robot.connect_for("robot_bridge") == tuple(robot.connect)
    assert robot.connect_for("mpcc") == (robot.services["robot_bridge"].listen[0], *robot.connect)
    assert laptop.connect_for("predictor") == ()
    assert laptop.connect_for("guidance") == (laptop.services["predictor"].listen[0],)


@pytest.mark.parametrize("change, field", [
    ({"rate_hz": -5}, "services.predictor.rate_hz"),
    ({"listen": ["127.0.0.1:7452"]}, "services.predictor.listen[0]"),
    ({"colour": "red"}, "services.predictor.colour"),
    ({"config": "no/such/file.yaml"}, "services.predictor.config"),
])
def test_bad_placement_refused_naming_the_field(tmp_path, change, field):
    data = yaml.safe_load(LOCAL_PLACEMENT.read_text())
    for svc in data["services"].values():
        svc.pop("config", None)  # relative to deploy/, not to tmp_path
    data["services"]["predictor"].update(change)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_placement(path)
    assert err.value.path == field
    out = subprocess.run(gmpcc_cmd("launch", path), capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and field in out.stderr


def test_launch_local_mesh_and_stop_by_pid(procs, tmp_path):
    ns = unique_ns()
    placement, data = local_with_test_nodes(tmp_path, ns)
    launch = Launch(procs, placement)
    names = set(data["services"])
    wait_until(lambda: set(launch.pids) == names, 30, message="every service started")
    # a tool connected to ONE service's endpoint sees all four: the peers form a mesh
    first = data["services"]["robot_bridge"]["listen"][0]
    with open_session(SessionOptions(connect=(first,))) as session:
        watch = LivelinessWatch(session, f"{ns}/{keys.ALIVE_PREFIX}/**")
        tap = Tap(session, f"{ns}/{keys.DIAG_PREFIX}/**")
        alive: set[str] = set()
        heard: set[str] = set()

        def all_seen():
            for key, up, _t in watch.changes():
                (alive.add if up else alive.discard)(key.rsplit("/", 1)[1])
            heard.update(key.rsplit("/", 1)[1] for key, _p, _t in tap.take())
            return alive == names and heard == names
        wait_until(all_seen, 40, message="all four services alive and publishing")
        tap.close()
        watch.close()
    children = dict(launch.pids)
    assert all(pid_alive(pid) for pid in children.values())
    os.kill(launch.proc.pid, signal.SIGTERM)
    assert launch.proc.wait(30) == 0
    assert not [n for n, pid in children.items() if pid_alive(pid)]


def test_services_exit_when_launch_is_killed(procs, tmp_path):
    ns = unique_ns()
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"namespace": ns, "services": {
        "solo": {"module": TEST_NODE, "rate_hz": 10, "listen": [endpoint()]}}}))
    launch = Launch(procs, str(path))
    pid = wait_until(lambda: launch.pids.get("solo"), 30, message="solo started")
    wait_until(lambda: "up at" in procs.log(launch.proc), 30,
               message="solo running")
    os.kill(launch.proc.pid, signal.SIGKILL)
    launch.proc.wait(10)
    # the orphan notices at its next diagnostics window (about 1 s) and stops cleanly
    wait_until(lambda: not pid_alive(pid), 15, message="solo exiting with its launcher")
