"""`gmpcc echo`, `gmpcc hz` and `gmpcc router` against real service processes on loopback."""
from __future__ import annotations

import json
import socket
import subprocess

import numpy as np

from common import codec, keys
from common import messages as m
from common.runtime.session import SessionOptions, open_session
from tests.conftest import endpoint, gmpcc_cmd, wait_until

TEST_NODE = "tests.integration.nodes:build_node"


def accepting(port: int) -> bool:
    """True once something accepts TCP connections on 127.0.0.1:port."""
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def run_tool(*args, timeout_s: float = 40.0) -> subprocess.CompletedProcess:
    out = subprocess.run(gmpcc_cmd(*args), capture_output=True, text=True, timeout=timeout_s)
    assert out.returncode == 0, out.stderr
    return out


def test_echo_json_and_hz(procs, ns):
    ep = endpoint()
    procs.start("service", TEST_NODE, "--name", "counter", "--rate", 25, "--ns", ns,
                "--listen", ep, name="counter")
    out = run_tool("echo", f"{ns}/robot/state", "--count", 3, "--json", "--connect", ep)
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(lines) == 3
    field_names = {f for f in m.RobotState.__dataclass_fields__}
    for line in lines:
        assert line["type"] == "robot.state" and line["key"] == f"{ns}/robot/state"
        assert set(line) == field_names | {"type", "key"}
    ticks = [line["x_m"] for line in lines]
    assert ticks == sorted(ticks) and len(set(ticks)) == 3

    # relative keys are taken under --ns; diagnostics decode too
    out = run_tool("echo", "diag/counter", "--ns", ns, "--count", 1, "--json", "--connect", ep)
    diag = json.loads(out.stdout)
    assert diag["type"] == "diag" and diag["service"] == "counter" and diag["target_hz"] == 25.0

    out = run_tool("hz", "robot/state", "--ns", ns, "--json", "--count", 2, "--period", 1.0,
                   "--connect", ep)
    report = json.loads(out.stdout.splitlines()[-1])
    assert 0.8 * 25 <= report["rate_hz"] <= 1.2 * 25, report


def test_echo_reports_rejected_messages(procs, ns, tmp_path):
    ep = endpoint()
    echo = procs.start("echo", "peds/detections", "--ns", ns, "--json", "--count", 1,
                       "--listen", ep, name="echo", stdout=subprocess.PIPE)
    with open_session(SessionOptions(connect=(ep,))) as session:
        pub = session.declare_publisher(keys.key(ns, keys.PEDS_DETECTIONS))
        wait_until(lambda: pub.matching_status.matching, 30, message="echo subscribed")
        pub.put(b"\x92garbage")
        pub.put(codec.encode(m.RobotState(stamp_s=1.0, x_m=0.0, y_m=0.0, heading_rad=0.0,
                                          v_mps=0.0)))
        pub.put(codec.encode(m.PedestrianDetections(stamp_s=2.0, ids=np.array([7]),
                                                    positions_m=np.array([[1.0, 2.0]]))))
        out, _ = echo.communicate(timeout=30)
        pub.undeclare()
    msg = json.loads(out)
    assert msg["ids"] == [7] and msg["positions_m"] == [[1.0, 2.0]]
    err = procs.log(echo)
    assert "rejected: not msgpack" in err and "'robot.state' where 'peds.detections'" in err


def test_client_mode_through_router(procs, ns):
    """No peer endpoints: a service and a tool in client mode meet at `gmpcc router`."""
    router_ep = endpoint()
    port = int(router_ep.rsplit(":", 1)[1])
    # the service first: a client with no router yet keeps retrying
    procs.start("service", TEST_NODE, "--name", "counter", "--rate", 20, "--ns", ns,
                "--mode", "client", "--connect", router_ep, name="counter")
    procs.start("router", "--listen", router_ep, name="router")
    wait_until(lambda: accepting(port), 30, message="router listening")
    out = run_tool("echo", "robot/state", "--ns", ns, "--count", 1, "--json",
                   "--mode", "client", "--connect", router_ep)
    assert json.loads(out.stdout)["type"] == "robot.state"
