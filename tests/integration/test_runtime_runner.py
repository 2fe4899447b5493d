"""The Zenoh runner in this process (real session on loopback, node on a thread): the
drift-free schedule, overrun counting, latest vs queue inputs, diagnostics contents."""
from __future__ import annotations

import threading
import time

import numpy as np

from common import codec, keys
from common import messages as m
from common.runtime.session import SessionOptions, open_session
from common.runtime.zenoh_runner import ZenohRunner
from tests.conftest import endpoint, unique_ns, wait_until
from tests.integration.nodes import CounterNode


class Running:
    """A ZenohRunner ticking on a thread of this process, over its own session."""

    def __init__(self, node, ns, ep, **kw):
        self.session = open_session(SessionOptions(listen=(ep,)))
        self.runner = ZenohRunner(node, self.session, ns, **kw)
        self.runner.declare()
        self.thread = threading.Thread(target=self.runner.run, daemon=True)
        self.thread.start()

    def close(self):
        self.runner.stop()
        self.thread.join(10)
        self.runner.undeclare()
        self.session.close()


def detections(n: int, stamp_s: float) -> m.PedestrianDetections:
    return m.PedestrianDetections(stamp_s=stamp_s, ids=np.arange(n),
                                  positions_m=np.zeros((n, 2)))


def test_rate_inputs_and_diagnostics():
    ns, ep = unique_ns(), endpoint()
    node = CounterNode(name="inproc", rate_hz=40.0)
    run = Running(node, ns, ep, diag_period_s=0.5)
    try:
        with open_session(SessionOptions(connect=(ep,))) as s:
            det = s.declare_publisher(keys.key(ns, keys.PEDS_DETECTIONS))
            cmd = s.declare_publisher(keys.key(ns, keys.ROBOT_CMD))
            wait_until(lambda: det.matching_status.matching and cmd.matching_status.matching, 10)
            for i in range(1, 6):   # latest: the node sees the newest only
                det.put(codec.encode(detections(i, float(i))))
            for seq in range(20):    # queue: the node sees every one, in order
                cmd.put(codec.encode(m.VelocityCommand(stamp_s=0.0, v_mps=0.0, omega_radps=0.0,
                                                       accel_mps2=0.0, seq=seq)))
            wait_until(lambda: len(node.drained) == 20, 10, message="every command drained")
            assert [c.seq for c in node.drained] == list(range(20))
            state = run.runner.inputs["detections"]
            wait_until(lambda: state.latest is not None and state.latest.stamp_s == 5.0, 10)
            assert state.received == 5 and state.rejected == 0
            ticks0, t0 = node.ticks, run.runner.ticks
            diag = wait_until(lambda: run.runner.ticks >= t0 + 40 and
                              run.runner.diagnostics(1.0), 10)
            assert diag.inputs["cmds"]["received"] == 20
            assert 0.0 <= diag.inputs["detections"]["age_s"] < 5.0
            assert diag.inputs["cmds"]["dropped"] == 0
            assert diag.extra["cmds_total"] == 20 and diag.extra["tick_errors"] == 0
            assert node.ticks > ticks0
            det.undeclare()
            cmd.undeclare()
            # the published diagnostics decode, with a rate near the target
            got = []
            with open_session(SessionOptions(connect=(ep,))) as s2:
                sub = s2.declare_subscriber(keys.diag_key(ns, "inproc"),
                                            lambda smp: got.append(smp.payload.to_bytes()))
                wait_until(lambda: len(got) >= 2, 10, message="two diagnostics windows")
                sub.undeclare()
            d = codec.decode(got[-1], expected=m.ServiceDiagnostics)
            assert d.service == "inproc" and d.target_hz == 40.0
            assert 0.8 * 40 <= d.rate_hz <= 1.2 * 40, d.rate_hz
    finally:
        run.close()


def test_overruns_counted_and_missed_slots_skipped():
    """A 20 Hz node whose tick takes 70 ms: every tick overruns; the loop does not run ticks
    back to back to catch up but takes the next slot of its grid (every 0.1 s: 10 Hz)."""
    ns, ep = unique_ns(), endpoint()
    node = CounterNode(name="slow", rate_hz=20.0, work_s=0.07)
    run = Running(node, ns, ep)
    try:
        wait_until(lambda: run.runner.ticks >= 2, 15, message="first ticks")
        t0, n0 = time.monotonic(), run.runner.ticks
        wait_until(lambda: time.monotonic() - t0 >= 2.0, 5, interval_s=0.05)  # a 2 s window
        rate = (run.runner.ticks - n0) / (time.monotonic() - t0)
        r = run.runner
        assert r.overruns >= r.ticks - 1  # all but perhaps one still being counted
        # catching up back to back would give 1 / 0.07 s = 14 Hz; the grid gives 10 Hz
        assert 5.0 <= rate <= 12.5, rate
    finally:
        run.close()


def test_schedule_does_not_drift():
    ns, ep = unique_ns(), endpoint()
    node = CounterNode(name="steady", rate_hz=50.0)
    run = Running(node, ns, ep)
    try:
        wait_until(lambda: run.runner.ticks >= 1, 10)
        t0, n0 = time.monotonic(), run.runner.ticks
        wait_until(lambda: time.monotonic() - t0 >= 2.0, 5, interval_s=0.05)
        rate = (run.runner.ticks - n0) / (time.monotonic() - t0)
        assert 0.9 * 50 <= rate <= 1.05 * 50, rate
    finally:
        run.close()
