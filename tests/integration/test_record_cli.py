"""`gmpcc record` as its own process (issue 14): --keys keeps only the keys asked for, --duration
ends it with a finished file."""
from __future__ import annotations

import subprocess
import threading

from common import codec, keys
from common.messages import RobotState, VelocityCommand
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from record.mcap_log import read_recording
from tests.conftest import ROOT, endpoint, gmpcc_cmd


def _publish_until(link, stop: threading.Event) -> None:
    state = link.publisher(keys.ROBOT_STATE)
    cmd = link.publisher(keys.ROBOT_CMD)
    k = 0
    while not stop.wait(0.02):
        state(RobotState(stamp_s=float(k), x_m=0.01 * k, y_m=0.0, heading_rad=0.0, v_mps=0.5))
        cmd(VelocityCommand(stamp_s=float(k), v_mps=0.5, omega_radps=0.0, accel_mps2=0.0))
        k += 1


def test_record_keys_and_duration(ns, tmp_path):
    me = endpoint()
    out_only, out_all = tmp_path / "only.mcap", tmp_path / "all.mcap"
    stop = threading.Event()
    with Client(SessionOptions(mode="peer", listen=(me,)), ns) as link:
        publisher = threading.Thread(target=_publish_until, args=(link, stop))
        publisher.start()
        try:
            runs = [subprocess.run(gmpcc_cmd("record", out, "--duration", "3", "--ns", ns,
                                             "-e", me, *extra), cwd=ROOT, capture_output=True,
                                   text=True, timeout=60)
                    for out, extra in ((out_only, ("--keys", "robot/state")), (out_all, ()))]
        finally:
            stop.set()
            publisher.join()
    for r in runs:
        assert r.returncode == 0, r.stderr
    only = read_recording(out_only)
    assert {x.key for x in only.messages if x.key} == {keys.ROBOT_STATE}
    states = [codec.decode(x.data, expected=RobotState) for x in only.on(keys.ROBOT_STATE)]
    assert len(states) > 50 and all(b.stamp_s > a.stamp_s for a, b in zip(states, states[1:]))
    everything = read_recording(out_all)
    assert {keys.ROBOT_STATE, keys.ROBOT_CMD} <= {x.key for x in everything.messages}
