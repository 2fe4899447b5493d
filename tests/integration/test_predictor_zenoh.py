"""The predictor as a real process fed by `gmpcc inject` over Zenoh on loopback.

The truth is known: inject runs with `--t0`, so pedestrian i is at start_i + v_i (t_w - t0) at
wall time t_w, and predictions are stamped with the predictor's wall clock. Every check is made
in the stamps (no assumption on how fast the processes run).

The predictor publishes only while its detector feed is live (services/predictor/node.py): the
rig knows it is up from its diagnostics, and checks it said nothing before the first detections.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from common import keys
from common.messages import PedestrianDetections, PedestrianPredictions, ServiceDiagnostics
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from tests.conftest import endpoint, wait_until


def _scenario(tmp_path, name: str, pedestrians: list[dict]) -> str:
    lines = [f"name: {name}", "start_jitter_m: [0.0, 0.0]", "detection_noise_std_m: 0.05",
             "pedestrians:"]
    for p in pedestrians:
        lines.append(f"  - {{start: {p['start']}, goal: {p['goal']}, speed_mps: {p['speed_mps']}}}")
    path = tmp_path / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _truth(pedestrians, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    pos, vel = [], []
    for p in pedestrians:
        s, g = np.array(p["start"], float), np.array(p["goal"], float)
        v = (g - s) / np.linalg.norm(g - s) * p["speed_mps"]
        pos.append(s + v * t_s)
        vel.append(v)
    return np.array(pos), np.array(vel)


class Rig:
    def __init__(self, procs, ns, *inject_args, predictor_args=()):
        self.procs = procs
        self.ep = endpoint()
        self.predictor = procs.start("service", "predictor", "--listen", self.ep, "--ns", ns,
                                     *predictor_args, name="predictor")
        # the test listens too: peers do not route for each other, so inject connects to both
        self.test_ep = endpoint()
        self.client = Client(SessionOptions(connect=(self.ep,), listen=(self.test_ep,)), ns)
        self.predictions = self.client.subscribe(keys.PEDS_PREDICTIONS, PedestrianPredictions)
        self.detections = self.client.subscribe(keys.PEDS_DETECTIONS, PedestrianDetections)
        self.diag = self.client.subscribe(f"{keys.DIAG_PREFIX}/predictor", ServiceDiagnostics)
        self.seen: list[PedestrianPredictions] = []
        self.dets: list[PedestrianDetections] = []
        self.diags: list[ServiceDiagnostics] = []
        try:   # up and linked: its diagnostics reach the test (predictions need detections)
            wait_until(lambda: self.more() is not None and self.diags, 20.0,
                       message="diagnostics from the predictor")
        except AssertionError:
            raise AssertionError("predictor did not come up:\n" + procs.log(self.predictor))
        assert self.seen == [], "predictions before any detection: an empty road claimed"
        assert self.diags[-1].extra["feed_live"] is False
        self.t0_s = time.time()
        self.inject = procs.start("inject", *inject_args, "--t0", repr(self.t0_s),
                                  "--connect", self.ep, "--connect", self.test_ep, "--ns", ns,
                                  name="inject")

    def more(self, n=0):
        self.seen.extend(self.predictions.take(0.05))
        self.dets.extend(self.detections.take(0.0))
        self.diags.extend(self.diag.take(0.0))
        return self.seen if len(self.seen) >= n else []

    def close(self):
        self.client.close()


@pytest.fixture
def rig_factory(procs, ns):
    rigs = []

    def make(*inject_args, predictor_args=()):
        rig = Rig(procs, ns, *inject_args, predictor_args=predictor_args)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


PEDS = [{"start": [2.0, -2.0], "goal": [12.0, 2.0], "speed_mps": 1.2},
        {"start": [14.0, 1.0], "goal": [2.0, 1.0], "speed_mps": 1.5},
        {"start": [8.0, 3.0], "goal": [8.0, -3.0], "speed_mps": 0.7}]


DETECTIONS_TIMEOUT_S = 3.0   # longer than the 1 s track timeout: the deletion is seen published


def test_predictor_service_tracks_injected_pedestrians_then_drops_them(tmp_path, rig_factory, procs):
    scenario = _scenario(tmp_path, "three", PEDS)
    rig = rig_factory("--scenario", scenario, "--seed", "1", "--rate", "20",
                      predictor_args=("--set", f"detections_timeout_s={DETECTIONS_TIMEOUT_S}"))
    # tracks appear
    wait_until(lambda: rig.more() and rig.seen[-1].count == 3, 20.0, message="three tracks")
    t_first = next(p.stamp_s for p in rig.seen if p.count == 3)
    # 1 s later: accuracy from 1 to 2 s after the tracks appeared
    wait_until(lambda: rig.more() and rig.seen[-1].stamp_s > t_first + 2.0, 20.0)
    window = [p for p in rig.seen if t_first + 1.0 <= p.stamp_s <= t_first + 2.0 and p.count == 3]
    assert len(window) >= 5, "too few predictions in the window"
    # RMS over the window and the pedestrians (with 3 pedestrians the error of one prediction
    # varies too much from seed to seed for a per-prediction bound: in the core's simulation of
    # this case over 200 seeds the pooled RMS stayed below 0.082 m/s and 0.114 m)
    v_sq, p_sq = [], []
    for pred in window:
        order = np.argsort(pred.ids)                       # ids are the pedestrians' indices
        assert pred.ids[order].tolist() == [0, 1, 2]
        _, vel = _truth(PEDS, pred.stamp_s - rig.t0_s)
        ahead, _ = _truth(PEDS, pred.stamp_s + 1.0 - rig.t0_s)
        j = int(round(1.0 / pred.dt_s))
        v_sq.extend(np.sum((pred.velocities_mps[order] - vel) ** 2, axis=1))
        p_sq.extend(np.sum((pred.positions_m[order, j] - ahead) ** 2, axis=1))
    v_rms, p_rms = float(np.sqrt(np.mean(v_sq))), float(np.sqrt(np.mean(p_sq)))
    print(f"over Zenoh, 1-2 s after the tracks appeared: RMS velocity error {v_rms:.3f} m/s, "
          f"RMS 1-s-ahead position error {p_rms:.3f} m ({len(window)} predictions)")
    assert v_rms < 0.1
    assert p_rms < 0.15
    assert window[-1].positions_m.shape == (3, 121, 2) and window[-1].radius_m == 0.3
    # stop the detections: the tracks go after the 1 s timeout, not before
    procs.stop(rig.inject)
    wait_until(lambda: rig.more() and rig.seen[-1].count == 0, 20.0, message="tracks deleted")
    rig.more()
    last_det_s = max(d.stamp_s for d in rig.dets)
    for pred in rig.seen:
        if pred.stamp_s > t_first and pred.stamp_s < last_det_s + 1.0 - 1e-3:
            assert pred.count == 3, pred.stamp_s - last_det_s
    gone = next(p.stamp_s for p in rig.seen if p.stamp_s > last_det_s and p.count == 0)
    assert gone >= last_det_s + 1.0
    # and the predictor falls silent once the feed is older than detections_timeout_s (the
    # arrival of the last detections is a little after its stamp: 0.25 s of scheduling slack)
    time.sleep(DETECTIONS_TIMEOUT_S + 1.0)
    rig.more()
    last_pred_s = max(p.stamp_s for p in rig.seen)
    assert DETECTIONS_TIMEOUT_S - 0.05 <= last_pred_s - last_det_s <= DETECTIONS_TIMEOUT_S + 0.05 + 0.25
    wait_until(lambda: rig.more() is not None and rig.diags[-1].stamp_s > last_pred_s
               and rig.diags, 5.0, message="diagnostics after the silence")
    assert rig.diags[-1].extra["feed_live"] is False


def test_predictor_service_stops_publishing_when_the_detections_stop(tmp_path, rig_factory, procs):
    """Default detections_timeout_s (0.5 s < the 1 s track timeout): after the detector stops,
    predictions (still with the tracks) go on for 0.5 s, then nothing: never an empty road."""
    rig = rig_factory("--scenario", _scenario(tmp_path, "three", PEDS), "--seed", "3")
    wait_until(lambda: rig.more() and rig.seen[-1].count == 3, 20.0, message="three tracks")
    t_tracks = rig.seen[-1].stamp_s
    wait_until(lambda: rig.more() and rig.seen[-1].stamp_s > t_tracks + 0.5, 20.0)
    procs.stop(rig.inject)
    time.sleep(1.5)
    rig.more()
    last_det_s = max(d.stamp_s for d in rig.dets)
    after = [p for p in rig.seen if p.stamp_s > last_det_s]
    assert after and all(p.count == 3 for p in after)
    assert 0.5 - 0.05 <= after[-1].stamp_s - last_det_s <= 0.5 + 0.05 + 0.25


def test_predictor_service_keeps_crossing_pedestrians_apart_without_ids(tmp_path, rig_factory):
    # head-on, 1 m apart laterally, passing each other about 2.5 s after t0
    peds = [{"start": [-3.0, 0.5], "goal": [10.0, 0.5], "speed_mps": 1.2},
            {"start": [3.0, -0.5], "goal": [-10.0, -0.5], "speed_mps": 1.2}]
    scenario = _scenario(tmp_path, "pass", peds)
    rig = rig_factory("--scenario", scenario, "--seed", "2", "--no-ids")
    wait_until(lambda: rig.more() and rig.seen[-1].count == 2, 20.0, message="two tracks")
    wait_until(lambda: rig.more() and rig.seen[-1].stamp_s > rig.t0_s + 4.5, 20.0,
               message="the pedestrians to have passed")
    assert rig.dets and all(d.ids.tolist() == [-1, -1] for d in rig.dets)
    t_first = next(p.stamp_s for p in rig.seen if p.count == 2)
    owner = None
    for pred in rig.seen:
        if pred.stamp_s < t_first:
            continue
        assert pred.count == 2, "a track was lost or split"
        truth, _ = _truth(peds, pred.stamp_s - rig.t0_s)
        d = np.linalg.norm(pred.positions_m[None, :, 0] - truth[:, None], axis=2)
        idx = np.argmin(d, axis=1)
        assert idx[0] != idx[1]
        ids = pred.ids[idx].tolist()
        owner = owner or ids
        assert ids == owner, f"tracks swapped at t - t0 = {pred.stamp_s - rig.t0_s:.2f} s"
        assert d[[0, 1], idx].max() < 0.3
