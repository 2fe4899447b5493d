"""Predictor core and node: accuracy on noisy constant-velocity pedestrians, track deletion,
association without ids (crossing pedestrians), covariance propagation."""
from __future__ import annotations

import numpy as np
import pytest

from common import keys
from common.config import ConfigError
from common.messages import PedestrianDetections, PedestrianPredictions
from common.runtime.node import Bus, BusContext
from sim.scenarios import PedestrianSet
from services.predictor.config import PredictorConfig
from services.predictor.core import Predictor, process_noise, transition
from services.predictor.node import build_node

RATE_HZ = 20.0
NOISE_STD_M = 0.05


def _crowd(n: int, seed: int) -> PedestrianSet:
    """n pedestrians on a 10 m grid, random headings, speeds 0.5..1.5 m/s: over 3 s no two come
    closer than 10 - 2 * 1.5 * 3 = 1 m."""
    rng = np.random.default_rng(seed)
    grid = np.array([(10.0 * (i % 4), 10.0 * (i // 4)) for i in range(n)])
    heading = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(0.5, 1.5, n)
    vel = np.stack([np.cos(heading), np.sin(heading)], axis=1) * speed[:, None]
    return PedestrianSet(grid, vel, NOISE_STD_M, np.random.default_rng([seed, 1]))


def _detections(peds: PedestrianSet, t_s: float, with_ids: bool, only=None) -> PedestrianDetections:
    pos = peds.detect(t_s)
    ids = np.arange(peds.count) if with_ids else -np.ones(peds.count, dtype=np.int64)
    keep = np.arange(peds.count) if only is None else np.asarray(only)
    return PedestrianDetections(stamp_s=t_s, ids=ids[keep].astype(np.int64), positions_m=pos[keep])


def _match(pred: PedestrianPredictions, peds: PedestrianSet, t_s: float,
           with_ids: bool = False) -> np.ndarray:
    """For each pedestrian, the index of its track: by id (the pedestrian's index) if the
    detections had ids, else the nearest track now."""
    if with_ids:
        return np.argsort(pred.ids)
    d = np.linalg.norm(pred.positions_m[None, :, 0, :] - peds.positions(t_s)[:, None, :], axis=2)
    return np.argmin(d, axis=1)


@pytest.mark.parametrize("with_ids", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_constant_velocity_accuracy(with_ids, seed):
    """noise std 0.05 m at 20 Hz: velocity error < 0.1 m/s and 1-s-ahead position error
    < 0.15 m (RMS over 16 pedestrians) at every step from 1 s to 3 s after the first detection.
    (Over seeds 0..39 the worst of these was 0.091 m/s and 0.127 m.)"""
    peds = _crowd(16, seed=seed)
    predictor = Predictor(PredictorConfig())
    ahead_steps = int(round(1.0 / predictor.config.dt_s))
    worst_v, worst_p = 0.0, 0.0
    for k in range(int(3.0 * RATE_HZ) + 1):
        t = k / RATE_HZ
        pred = predictor.step(_detections(peds, t, with_ids), t)
        assert pred.count == 16
        if t < 1.0 - 1e-9:
            continue
        idx = _match(pred, peds, t, with_ids)
        v_err = np.linalg.norm(pred.velocities_mps[idx] - peds.velocities_mps, axis=1)
        p_err = np.linalg.norm(pred.positions_m[idx, ahead_steps] - peds.positions(t + 1.0), axis=1)
        worst_v = max(worst_v, float(np.sqrt(np.mean(v_err ** 2))))
        worst_p = max(worst_p, float(np.sqrt(np.mean(p_err ** 2))))
    print(f"seed {seed} with_ids={with_ids}: worst RMS velocity error {worst_v:.3f} m/s, "
          f"worst RMS 1-s-ahead position error {worst_p:.3f} m over t in [1, 3] s")
    assert worst_v < 0.1
    assert worst_p < 0.15
    assert predictor.created == 16 and predictor.deleted == 0


def test_undetected_tracks_disappear_after_the_timeout():
    peds = _crowd(3, seed=5)
    predictor = Predictor(PredictorConfig(track_timeout_s=1.0))
    t = 0.0
    for k in range(41):                       # all three detected for 2 s
        t = k / RATE_HZ
        predictor.step(_detections(peds, t, True), t)
    last_seen_s = t
    k = 41
    while True:                               # then only pedestrians 0 and 2
        t = k / RATE_HZ
        pred = predictor.step(_detections(peds, t, True, only=[0, 2]), t)
        if t - last_seen_s <= 1.0 - 1e-9:
            assert sorted(pred.ids.tolist()) == [0, 1, 2], t
        elif t - last_seen_s > 1.0 + 1e-9:
            assert sorted(pred.ids.tolist()) == [0, 2], t
            break
        k += 1
    assert predictor.deleted == 1
    # no detections at all: every track goes
    pred = predictor.step(None, t + 1.01)
    assert pred.count == 0 and predictor.deleted == 3


def _two_crossing(kind: str, seed: int) -> PedestrianSet:
    v = 1.2
    if kind == "head-on":
        # opposite directions, lateral offset 1 m: 1 m apart when they pass (t = 2.5 s)
        starts = np.array([[-3.0, 0.5], [3.0, -0.5]])
        vels = np.array([[v, 0.0], [-v, 0.0]])
    else:
        # perpendicular paths through the origin, B behind by s = sqrt(2) m along its path:
        # |B - A| = sqrt((u - s)^2 + u^2) is smallest at u = s/2, where it is s / sqrt(2) = 1 m
        s = np.sqrt(2.0)
        starts = np.array([[0.0, -3.0], [-3.0 - s, 0.0]])
        vels = np.array([[0.0, v], [v, 0.0]])
    return PedestrianSet(starts, vels, NOISE_STD_M, np.random.default_rng([seed, 2]))


@pytest.mark.parametrize("kind", ["head-on", "perpendicular"])
@pytest.mark.parametrize("seed", range(5))
def test_crossing_pedestrians_1m_apart_keep_their_tracks_without_ids(kind, seed):
    peds = _two_crossing(kind, seed)
    t_grid = np.arange(0, 6.0, 0.005)
    rel0 = peds.starts_m[0] - peds.starts_m[1]
    rel_v = peds.velocities_mps[0] - peds.velocities_mps[1]
    gaps = np.linalg.norm(rel0[None, :] + rel_v[None, :] * t_grid[:, None], axis=1)
    assert gaps.min() == pytest.approx(1.0, abs=1e-3)
    predictor = Predictor(PredictorConfig())
    owner = None
    for k in range(int(5.0 * RATE_HZ) + 1):
        t = k / RATE_HZ
        pred = predictor.step(_detections(peds, t, with_ids=False), t)
        assert pred.count == 2, f"t={t}: {pred.count} tracks"
        idx = _match(pred, peds, t)
        assert idx[0] != idx[1]
        if owner is None:
            owner = pred.ids[idx].tolist()
        assert pred.ids[idx].tolist() == owner, f"t={t}: tracks swapped"
        err = np.linalg.norm(pred.positions_m[idx, 0] - peds.positions(t), axis=1)
        assert err.max() < 0.3
    assert predictor.created == 2


def test_horizon_covariance_equals_iterated_f_p_ft_plus_q():
    cfg = PredictorConfig(horizon_steps=40)
    predictor = Predictor(cfg)
    for k, t in enumerate(np.arange(0, 0.5, 0.05)):
        predictor.step(PedestrianDetections(stamp_s=float(t), ids=np.array([7]),
                                            positions_m=np.array([[1.0 + 0.9 * t, 2.0 - 0.3 * t]])), float(t))
    now_s = 0.47                            # between detections: predicted from the filter time
    pred = predictor.predict(now_s)
    track = next(iter(predictor.tracks.values()))
    dt0 = now_s - track.t_s
    x = transition(dt0) @ track.kf.x
    p = transition(dt0) @ track.kf.P @ transition(dt0).T + process_noise(dt0, cfg.accel_psd_m2ps3)
    f, q = transition(cfg.dt_s), process_noise(cfg.dt_s, cfg.accel_psd_m2ps3)
    for j in range(cfg.horizon_steps + 1):
        np.testing.assert_allclose(pred.positions_m[0, j], x[:2], atol=1e-12)
        np.testing.assert_allclose(pred.covariances_m2[0, j], p[:2, :2], rtol=1e-9, atol=1e-15)
        x, p = f @ x, f @ p @ f.T + q
    assert pred.positions_m.shape == (1, 41, 2) and pred.covariances_m2.shape == (1, 41, 2, 2)
    assert pred.stamp_s == now_s and pred.dt_s == 0.05 and pred.radius_m == 0.3
    np.testing.assert_allclose(pred.velocities_mps[0], track.kf.x[2:], atol=1e-12)


def test_default_horizon_is_6_s_and_stale_messages_are_dropped():
    predictor = Predictor(PredictorConfig())
    d = PedestrianDetections(stamp_s=1.0, ids=np.array([-1]), positions_m=np.array([[0.0, 0.0]]))
    pred = predictor.step(d, 1.0)
    assert pred.positions_m.shape == (1, 121, 2)
    assert pred.dt_s * (pred.positions_m.shape[1] - 1) == pytest.approx(6.0)
    old = PedestrianDetections(stamp_s=0.5, ids=np.array([-1]), positions_m=np.array([[5.0, 0.0]]))
    assert predictor.step(old, 1.05).count == 1
    assert predictor.stale_dropped == 1


def test_a_batch_of_messages_in_any_order_is_taken_in_stamp_order():
    """One step with several detection messages (the node's queue between two ticks) equals one
    step per message in stamp order: none is dropped as stale, the predictions are the same."""
    peds = _crowd(4, seed=3)
    batch = [_detections(peds, t, with_ids=False) for t in (0.10, 0.00, 0.05)]
    together = Predictor(PredictorConfig())
    one_by_one = Predictor(PredictorConfig())
    a = together.step(batch, 0.12)
    for d in sorted(batch, key=lambda d: d.stamp_s):
        b = one_by_one.step(d, 0.12)
    assert together.stale_dropped == 0 and together.stats() == one_by_one.stats()
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.positions_m, b.positions_m)
    np.testing.assert_array_equal(a.covariances_m2, b.covariances_m2)


def test_known_id_far_from_its_track_restarts_it():
    predictor = Predictor(PredictorConfig())
    for t in (0.0, 0.05, 0.1):
        predictor.step(PedestrianDetections(stamp_s=t, ids=np.array([4]),
                                            positions_m=np.array([[t, 0.0]])), t)
    pred = predictor.step(PedestrianDetections(stamp_s=0.15, ids=np.array([4]),
                                               positions_m=np.array([[10.0, 5.0]])), 0.15)
    assert pred.count == 1 and predictor.restarted == 1
    np.testing.assert_allclose(pred.positions_m[0, 0], [10.0, 5.0])
    np.testing.assert_allclose(pred.velocities_mps[0], [0.0, 0.0])


def test_empty_predictions_are_valid_messages():
    pred = Predictor(PredictorConfig()).step(None, 3.0)
    assert pred.count == 0
    assert pred.positions_m.shape == (0, 121, 2) and pred.covariances_m2.shape == (0, 121, 2, 2)


def test_node_processes_the_queue_in_stamp_order_and_predicts_to_now():
    bus = Bus(through_codec=True)
    node = build_node()
    ctx = BusContext(node, bus)
    out: list[PedestrianPredictions] = []
    bus.subscribe(keys.PEDS_PREDICTIONS, out.append)
    # three messages between two ticks, published out of order: none may be dropped as stale
    for t in (0.10, 0.00, 0.05):
        bus.publish(keys.PEDS_DETECTIONS, PedestrianDetections(
            stamp_s=t, ids=np.array([1]), positions_m=np.array([[1.0 * t, 0.0]])))
    ctx.tick(0.12)
    assert node.core.stale_dropped == 0 and node.core.updates == 2 and node.core.created == 1
    assert out[-1].stamp_s == 0.12 and out[-1].ids.tolist() == [1]
    extra = node.diagnostics_extra()
    assert (extra["tracks"], extra["created"], extra["deleted"], extra["messages"]) == (1, 1, 0, 3)
    ctx.tick(0.17)                       # no new detections: still predicted, to the new now
    assert len(out) == 2 and out[-1].stamp_s == 0.17
    assert node.rate_hz == 20.0


def test_node_publishes_only_while_the_detector_feed_is_live():
    """Nothing before the first detections (a started or restarted predictor must not claim an
    empty road), predictions while they arrive, silence within detections_timeout_s + one tick
    after they stop (a dead detector), predictions again once they resume. Simulated time."""
    bus = Bus(through_codec=True)
    node = build_node()
    ctx = BusContext(node, bus)
    out: list[PedestrianPredictions] = []
    bus.subscribe(keys.PEDS_PREDICTIONS, out.append)
    period_s, timeout_s = 1.0 / node.rate_hz, node.config.detections_timeout_s
    assert timeout_s == 0.5

    def run(t_from_s: float, t_to_s: float, detect: bool) -> None:
        for k in range(int(round(t_from_s / period_s)), int(round(t_to_s / period_s))):
            t = round(k * period_s, 9)
            ctx.now_s = t                 # arrivals are stamped with the runner's clock
            if detect:
                bus.publish(keys.PEDS_DETECTIONS, PedestrianDetections(
                    stamp_s=t, ids=np.array([3]), positions_m=np.array([[t, 0.0]])))
            ctx.tick(t)

    run(0.0, 1.0, detect=False)
    assert out == [] and node.diagnostics_extra()["feed_live"] is False
    assert node.diagnostics_extra()["withheld"] == 20
    run(1.0, 2.0, detect=True)            # first detections at t = 1.0: published that tick
    assert [p.stamp_s for p in out][0] == 1.0 and len(out) == 20
    assert all(p.count == 1 for p in out) and node.diagnostics_extra()["feed_live"] is True
    t_last = 1.95                          # the newest detections
    run(2.0, 4.0, detect=False)
    after = [p.stamp_s for p in out if p.stamp_s > t_last]
    assert max(after) <= t_last + timeout_s + period_s      # silent within timeout + one tick
    assert max(after) >= t_last + timeout_s - period_s - 1e-9   # ... not before the timeout
    assert all(p.count == 1 for p in out)  # the track was kept while publishing (1 s timeout)
    assert node.diagnostics_extra()["feed_live"] is False
    assert node.core.deleted == 1          # the track timeout still runs without a feed
    n = len(out)
    run(4.0, 4.2, detect=True)             # the detector is back
    assert len(out) == n + 4 and out[n].stamp_s == 4.0 and out[-1].count == 1


def test_bad_predictor_config_names_the_field():
    with pytest.raises(ConfigError, match="track_timeout_s"):
        build_node(track_timeout_s=0.0)
    with pytest.raises(ConfigError, match="horizon_step"):
        build_node(horizon_step=10)
    with pytest.raises(ConfigError, match="detections_timeout_s"):
        build_node(detections_timeout_s=0.0)
