"""Pedestrian tracks (one constant-velocity Kalman filter each) and their predictions.

Per track, state X = [x, y, vx, vy] (m, m/s), the filter is `filterpy.kalman.KalmanFilter` with

    F(dt) = [[I, dt I], [0, I]]                      (constant velocity)
    Q(dt) = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]  (continuous white acceleration noise of
                                                      power spectral density q [m^2/s^3])
    H = [I, 0],  R = sigma^2 I                        (position measurements)

A new track starts at the detected position with covariance diag(sigma^2, sigma^2, sv^2, sv^2)
(sv = initial_velocity_std_mps) and zero velocity.

One `step(detections, now_s)`: the detection messages given (one, several, or none) are
incorporated in stamp order, each at its own stamp; tracks not detected for `track_timeout_s` are
deleted; the predictions are made from now_s.

Association of one detection message at its stamp t_d: every track is first predicted to t_d
(so constant-velocity prediction keeps crossing pedestrians apart), then
- a detection with an id (>= 0) updates the track of that id (created on first sight; restarted
  when it lies more than id_jump_m from the prediction, e.g. a reused id);
- detections without id (-1) are matched to the id-less tracks by `linear_sum_assignment` on the
  squared Mahalanobis distance of the innovation, d^T S^-1 d with S = H P H^T + R, gated at
  `gate_mahalanobis2` and at `gate_max_m`; unmatched detections start new tracks.
A track not detected for `track_timeout_s` is deleted. A detection message older than one already
processed is dropped (counted): the filter cannot go back in time.

Predictions at time t (`predict`): each track's state is predicted from its filter time to t
without changing the filter, then over the horizon j = 0..N (t_j = j dt) in closed form, which
equals iterating P <- F P F^T + Q with this Q:

    p_j = p + v t_j
    P_pos,j = P_pp + t_j (P_pv + P_vp) + t_j^2 P_vv + q t_j^3 / 3 I
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from common.messages import PedestrianDetections, PedestrianPredictions
from services.predictor.config import PredictorConfig

_INFEASIBLE = 1e12   # assignment cost of a pair outside the gate


def transition(dt_s: float) -> np.ndarray:
    """F(dt) of the constant-velocity model, state [x, y, vx, vy]."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt_s
    return f


def process_noise(dt_s: float, accel_psd_m2ps3: float) -> np.ndarray:
    """Q(dt) of continuous white acceleration noise with power spectral density q."""
    dt = abs(dt_s)
    q = np.zeros((4, 4))
    q[0, 0] = q[1, 1] = accel_psd_m2ps3 * dt ** 3 / 3
    q[0, 2] = q[2, 0] = q[1, 3] = q[3, 1] = accel_psd_m2ps3 * dt ** 2 / 2
    q[2, 2] = q[3, 3] = accel_psd_m2ps3 * dt
    return q


@dataclass
class Track:
    id: int
    anonymous: bool          # started from an id-less detection (associated by position)
    kf: KalmanFilter
    t_s: float               # time of the filter's state
    last_detection_s: float
    updates: int = 1


class Predictor:
    """Kalman tracks of pedestrians; `step(detections | None, now_s) -> PedestrianPredictions`."""

    def __init__(self, config: PredictorConfig, radius_m: float = 0.3):
        self.config = config
        self.radius_m = float(config.radius_m if config.radius_m is not None else radius_m)
        self.tracks: dict[tuple[bool, int], Track] = {}   # (anonymous, id) -> track
        self._next_anonymous_id = config.anonymous_id_base
        self.last_stamp_s = -np.inf
        self._r = np.eye(2) * config.measurement_std_m ** 2
        self._h = np.hstack([np.eye(2), np.zeros((2, 2))])
        # counters (diagnostics)
        self.created = 0
        self.deleted = 0
        self.updates = 0
        self.restarted = 0
        self.stale_dropped = 0
        self.overflow_dropped = 0

    # -- tracks --------------------------------------------------------------------------------
    def _new_filter(self, position_m: np.ndarray) -> KalmanFilter:
        c = self.config
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x = np.array([position_m[0], position_m[1], 0.0, 0.0])
        kf.P = np.diag([c.measurement_std_m ** 2] * 2 + [c.initial_velocity_std_mps ** 2] * 2)
        kf.H = self._h.copy()
        kf.R = self._r.copy()
        return kf

    def _create(self, position_m: np.ndarray, stamp_s: float, det_id: int | None) -> None:
        if len(self.tracks) >= self.config.max_tracks:
            self.overflow_dropped += 1
            return
        if det_id is None:
            tid = self._next_anonymous_id
            self._next_anonymous_id += 1
        else:
            tid = det_id
        self.tracks[(det_id is None, tid)] = Track(tid, det_id is None, self._new_filter(position_m),
                                                   stamp_s, stamp_s)
        self.created += 1

    def _predict_to(self, track: Track, t_s: float, cache: dict) -> None:
        dt = t_s - track.t_s
        if dt > 0:
            fq = cache.get(dt)
            if fq is None:   # the tracks updated together share dt: build F and Q once
                fq = cache[dt] = (transition(dt), process_noise(dt, self.config.accel_psd_m2ps3))
            track.kf.predict(F=fq[0], Q=fq[1])
            track.t_s = t_s

    def _update_track(self, track: Track, position_m: np.ndarray, stamp_s: float) -> None:
        track.kf.update(position_m)
        track.last_detection_s = stamp_s
        track.updates += 1
        self.updates += 1

    def _incorporate(self, detections: PedestrianDetections) -> None:
        """Incorporate one detection message at its stamp (see the module docstring)."""
        t = float(detections.stamp_s)
        if t < self.last_stamp_s:
            self.stale_dropped += 1
            return
        self.last_stamp_s = t
        cache: dict = {}
        for track in self.tracks.values():
            self._predict_to(track, t, cache)
        ids = np.asarray(detections.ids)
        pos = np.asarray(detections.positions_m, dtype=float).reshape(-1, 2)
        seen: set[int] = set()
        for i in np.flatnonzero(ids >= 0):
            det_id = int(ids[i])
            if det_id in seen:            # a duplicated id in one message: keep the first
                continue
            seen.add(det_id)
            track = self.tracks.get((False, det_id))
            if track is None:
                self._create(pos[i], t, det_id)
            elif np.linalg.norm(pos[i] - track.kf.x[:2]) > self.config.id_jump_m:
                track.kf = self._new_filter(pos[i])
                track.t_s = track.last_detection_s = t
                self.restarted += 1
            else:
                self._update_track(track, pos[i], t)
        anon = np.flatnonzero(ids < 0)
        if anon.size:
            self._associate(pos[anon], t)

    def _associate(self, pos: np.ndarray, t: float) -> None:
        """Gated global nearest neighbour between id-less detections and id-less tracks."""
        c = self.config
        tracks = [tr for tr in self.tracks.values() if tr.anonymous]
        matched_det: set[int] = set()
        if tracks:
            pred = np.array([tr.kf.x[:2] for tr in tracks])                   # (T, 2)
            s_inv = np.linalg.inv(np.array([tr.kf.P[:2, :2] for tr in tracks]) + self._r)
            d = pos[None, :, :] - pred[:, None, :]                             # (T, N, 2)
            m2 = np.einsum("tni,tij,tnj->tn", d, s_inv, d)                     # d^T S^-1 d
            ok = (m2 <= c.gate_mahalanobis2) & (np.linalg.norm(d, axis=2) <= c.gate_max_m)
            cost = np.where(ok, m2, _INFEASIBLE)
            rows, cols = linear_sum_assignment(cost)
            for r, col in zip(rows, cols):
                if cost[r, col] < _INFEASIBLE:
                    self._update_track(tracks[r], pos[col], t)
                    matched_det.add(int(col))
        for col in range(len(pos)):
            if col not in matched_det:
                self._create(pos[col], t, None)

    def _prune(self, now_s: float) -> None:
        """Delete tracks not detected for track_timeout_s."""
        old = [k for k, tr in self.tracks.items()
               if now_s - tr.last_detection_s > self.config.track_timeout_s]
        for k in old:
            del self.tracks[k]
        self.deleted += len(old)

    # -- predictions ---------------------------------------------------------------------------
    def predict(self, now_s: float) -> PedestrianPredictions:
        """Predictions of every track from now_s over the horizon (the filters are unchanged)."""
        c = self.config
        k = c.horizon_steps + 1
        tracks = sorted(self.tracks.values(), key=lambda tr: (tr.anonymous, tr.id))
        n = len(tracks)
        ids = np.array([tr.id for tr in tracks], dtype=np.int64)
        x0 = np.zeros((n, 4))
        p0 = np.zeros((n, 4, 4))
        for i, tr in enumerate(tracks):
            dt = now_s - tr.t_s
            f = transition(dt)
            x0[i] = f @ tr.kf.x
            # a track ahead of now (a detection stamped in our future) is moved back by the mean
            # only: uncertainty does not shrink by going back in time
            p0[i] = (f @ tr.kf.P @ f.T + process_noise(dt, c.accel_psd_m2ps3)) if dt > 0 else tr.kf.P
        t = np.arange(k) * c.dt_s                                        # (k,)
        positions = x0[:, None, :2] + x0[:, None, 2:] * t[None, :, None]  # (n, k, 2)
        ppp, ppv, pvp, pvv = p0[:, :2, :2], p0[:, :2, 2:], p0[:, 2:, :2], p0[:, 2:, 2:]
        tt = t[None, :, None, None]
        cov = (ppp[:, None] + tt * (ppv + pvp)[:, None] + tt ** 2 * pvv[:, None]
               + (c.accel_psd_m2ps3 * t ** 3 / 3)[None, :, None, None] * np.eye(2))
        return PedestrianPredictions(stamp_s=float(now_s), dt_s=c.dt_s, radius_m=self.radius_m,
                                     ids=ids, positions_m=positions, velocities_mps=x0[:, 2:].copy(),
                                     covariances_m2=cov)

    def step(self, detections: PedestrianDetections | Sequence[PedestrianDetections] | None,
             now_s: float) -> PedestrianPredictions:
        """Incorporate `detections` (one message, several in any order, or None) in stamp order,
        delete the tracks not detected for track_timeout_s by now_s [s], predict from now_s."""
        if isinstance(detections, PedestrianDetections):
            detections = (detections,)
        for message in sorted(detections or (), key=lambda d: d.stamp_s):
            self._incorporate(message)
        self._prune(now_s)
        return self.predict(now_s)

    def stats(self) -> dict:
        return {"tracks": len(self.tracks), "created": self.created, "deleted": self.deleted,
                "updates": self.updates, "restarted": self.restarted,
                "stale_dropped": self.stale_dropped, "overflow_dropped": self.overflow_dropped}
