"""`gmpcc view` (issue 14): a client speaking the Foxglove WebSocket protocol connects, finds
the scene and timing channels advertised, subscribes and receives messages. The messages come
from this test's Zenoh session (a plan, a robot state, diagnostics), the viewer is a process."""
from __future__ import annotations

import json
import re
import struct
import subprocess
import time

import numpy as np
import pytest

from common import keys
from common.messages import MpccPlan, RobotState, ServiceDiagnostics
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from tests.conftest import ROOT, endpoint, gmpcc_cmd, stop_processes, wait_until

websockets_sync = pytest.importorskip("websockets.sync.client")
pytest.importorskip("foxglove")

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01        # server binary opcode: a message on a subscription


def _publish_tick(pub_plan, pub_state, pub_diag, k: int) -> None:
    now = time.time()
    pub_state(RobotState(stamp_s=now, x_m=0.1 * k, y_m=0.0, heading_rad=0.0, v_mps=1.0))
    states = np.column_stack([np.linspace(0, 3, 11), np.zeros((11, 4))])
    pub_plan(MpccPlan(stamp_s=now, dt_s=0.2, method="lmpcc", status="ok", states=states,
                      inputs=np.zeros((10, 2))))
    pub_diag(ServiceDiagnostics(stamp_s=now, service="mpcc", host="h", pid=1, target_hz=20.0,
                                rate_hz=20.0, ticks=20, overruns=0, compute_ms_mean=3.0,
                                compute_ms_p50=3.0, compute_ms_p95=4.0, compute_ms_max=5.0,
                                rejected=0))


def _frames(ws, pubs, done, what, timeout_s: float = 30.0):
    """The server's frames until `done()`, publishing a tick before each wait (what goes out
    before the viewer's link is up is lost); fails with `what()` at the deadline."""
    deadline = time.monotonic() + timeout_s
    k = 0
    while not done():
        assert time.monotonic() < deadline, what()
        _publish_tick(*pubs, k)
        k += 1
        try:
            yield ws.recv(timeout=0.1)
        except TimeoutError:
            continue


def test_foxglove_client_sees_scene_and_timing(ns, tmp_path):
    me = endpoint()
    err = open(tmp_path / "view.err", "w")
    with Client(SessionOptions(mode="peer", listen=(me,)), ns) as link:
        view = subprocess.Popen(gmpcc_cmd("view", "--port", "0", "--ns", ns, "-e", me),
                                cwd=ROOT, stderr=err, text=True)
        try:
            port = int(wait_until(lambda: re.search(r"ws://127\.0\.0\.1:(\d+)", (
                tmp_path / "view.err").read_text()), 60.0, message="the viewer's port")[1])
            # published again at every wait below: what goes out before the link is lost
            pubs = [link.publisher(k) for k in (keys.MPCC_PLAN, keys.ROBOT_STATE,
                                                f"{keys.DIAG_PREFIX}/mpcc")]
            with websockets_sync.connect(f"ws://127.0.0.1:{port}",
                                         subprotocols=SUBPROTOCOLS) as ws:
                channels: dict[str, dict] = {}
                for frame in _frames(ws, pubs, lambda: {"/scene", "/timing/mpcc"} <= set(
                        channels), lambda: f"advertised only {sorted(channels)}"):
                    if isinstance(frame, str):
                        doc = json.loads(frame)
                        if doc.get("op") == "advertise":
                            channels.update({c["topic"]: c for c in doc["channels"]})
                assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
                assert channels["/scene"]["encoding"] == "json"
                assert channels["/timing/mpcc"]["schemaName"] == "gmpcc.Timing"
                subs = {1: "/scene", 2: "/timing/mpcc"}
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": sid, "channelId": channels[t]["id"]} for sid, t in subs.items()]}))
                got: dict[str, list] = {"/scene": [], "/timing/mpcc": []}
                for frame in _frames(ws, pubs, lambda: all(got.values()),
                                     lambda: {t: len(v) for t, v in got.items()}):
                    if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                        sid, _t_ns = struct.unpack_from("<IQ", frame, 1)
                        got[subs[sid]].append(json.loads(frame[13:]))
            scene = got["/scene"][0]
            assert {"robot", "plan"} <= {e["id"] for e in scene["entities"]}
            assert got["/timing/mpcc"][0]["compute_ms_p95"] == 4.0
        finally:
            stop_processes({"view": view})
            err.close()
    assert view.returncode == 0, (tmp_path / "view.err").read_text()
