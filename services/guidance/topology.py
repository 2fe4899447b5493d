"""Topology comparison H(tau_i, tau_j, O) (Section III-A, eq. 2) behind an interface.

`UvdComparator` is the uniform visibility deformation of Definition 1 (Zhou et al. 2020): two
trajectories with common ends are equivalent when the line between tau_1(s) and tau_2(s) is
collision-free for all s, checked at discrete s. Other comparisons (H-signature, winding angle)
implement `TopologyComparator`.

A trajectory here is its piecewise-linear node list (m, 3) of (x [m], y [m], t [s]) with t
increasing. s is mapped to time (t = t_0 + s (t_end - t_0)), so for trajectories with the same
start and end times each connecting line lies in one time slice: the obstacles at that instant.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from services.guidance.obstacles import StateTimeObstacles


def sample_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (len(s), 3) of a piecewise-linear state-time path at s in [0, 1] (s ~ time)."""
    t = path[0, 2] + np.asarray(s, float) * (path[-1, 2] - path[0, 2])
    return np.stack([np.interp(t, path[:, 2], path[:, 0]), np.interp(t, path[:, 2], path[:, 1]), t],
                    axis=-1)


def sample_paths(paths: np.ndarray, s: np.ndarray) -> np.ndarray:
    """sample_path for m paths with the same node count at once: (m, q, 3) -> (m, len(s), 3)."""
    t0, t1 = paths[:, :1, 2], paths[:, -1:, 2]
    t = t0 + s[None, :] * (t1 - t0)                                       # (m, k)
    inner = paths[:, 1:-1, 2]                                             # (m, q - 2)
    seg = np.sum(t[:, :, None] >= inner[:, None, :], axis=2)              # (m, k) segment index
    rows = np.arange(paths.shape[0])[:, None]
    a, b = paths[rows, seg], paths[rows, seg + 1]                         # (m, k, 3)
    frac = (t - a[..., 2]) / np.maximum(b[..., 2] - a[..., 2], 1e-12)
    out = a + (b - a) * frac[..., None]
    out[..., 2] = t
    return out


class TopologyComparator(ABC):
    """H(tau_i, tau_j, O): True when two state-time paths are topologically equivalent."""

    @abstractmethod
    def equivalent_many(self, path: np.ndarray, others: list[np.ndarray],
                        obstacles: StateTimeObstacles) -> np.ndarray:
        """(len(others),) bool: H(path, other, O) = 1 for each other path (one batch)."""

    def equivalent(self, path_a: np.ndarray, path_b: np.ndarray, obstacles: StateTimeObstacles) -> bool:
        return bool(self.equivalent_many(path_a, [path_b], obstacles)[0])


class UvdComparator(TopologyComparator):
    """Definition 1 at discrete s, spaced at most `check_dt_s` apart in time (the ends included,
    which matters only when the ends differ, e.g. two goals of a goal row: the line between them
    must be free too).

    Why a spacing in time and not a fixed count: a pedestrian walking at the robot closes in at
    ~3.5 m/s; with checks 0.5 s apart it moves ~1.8 m between two lines, more than the inflated
    disc's diameter 2 R = 1.25 m, and slips between them, so passing left and passing right were
    found "equivalent" (services/guidance/README.md). At 0.1 s it moves ~0.35 m.
    """

    def __init__(self, check_dt_s: float = 0.1, segment_mode: str = "cv", min_checks: int = 3):
        self.check_dt_s = float(check_dt_s)
        self.min_checks = int(min_checks)
        self.segment_mode = segment_mode
        self._s_cache: dict[int, np.ndarray] = {}

    def check_s(self, duration_s: float) -> np.ndarray:
        n = max(self.min_checks, int(math.ceil(duration_s / self.check_dt_s - 1e-9)) + 1)
        s = self._s_cache.get(n)
        if s is None:
            s = self._s_cache[n] = np.linspace(0.0, 1.0, n)
        return s

    @staticmethod
    def _sampled(path: np.ndarray, s: np.ndarray, obstacles: StateTimeObstacles) -> np.ndarray:
        """sample_path(path, s), memoised for this iteration in the obstacles' cache: a connector
        is compared with every later sample that sees the same two guards. The cache holds the
        path itself, so its id cannot be reused by another array while the entry lives."""
        key = ("uvd-path", id(path), s.size)
        hit = obstacles._cache.get(key)
        if hit is not None and hit[0] is path:
            return hit[1]
        pts = sample_paths(path[None], s)[0]
        obstacles._cache[key] = (path, pts)
        return pts

    def equivalent_many(self, path, others, obstacles):
        if not others:
            return np.zeros(0, dtype=bool)
        if obstacles.empty:
            return np.ones(len(others), dtype=bool)
        s = self.check_s(path[-1, 2] - path[0, 2])
        pa = sample_paths(path[None], s)[0]                               # (k, 3)
        if len(others) > 2 and all(o.shape == others[0].shape for o in others):
            pb = sample_paths(np.stack(others), s)                        # (m, k, 3) at once
        else:
            pb = np.stack([self._sampled(o, s, obstacles) for o in others])
        if np.all(np.abs(pb[:, :, 2] - pa[None, :, 2]) < 1e-9):
            # common times: every line lies in one time slice, against the discs at that instant
            static_hit = self._static_hits(pa, pb, obstacles)                 # (m,)
            if obstacles.count == 0:
                return ~static_hit
            key = ("uvd", s.size, round(float(pa[0, 2]), 9), round(float(pa[-1, 2]), 9))
            o = obstacles.positions_at_cached(key, pa[:, 2])              # (n, k, 2)
            # line pa -> pb against centre o: closest point pa + e u, u = clip(-(pa - o).e / e.e)
            dx0, dy0 = (pa[None, :, 0] - o[..., 0])[:, None], (pa[None, :, 1] - o[..., 1])[:, None]
            ex, ey = pb[..., 0] - pa[None, :, 0], pb[..., 1] - pa[None, :, 1]        # (m, k)
            u = -(dx0 * ex + dy0 * ey) / np.maximum(ex * ex + ey * ey, 1e-12)         # (n, m, k)
            u = np.minimum(np.maximum(u, 0.0), 1.0)
            cx, cy = dx0 + ex * u, dy0 + ey * u
            # a zero-length line is a point both paths share (the common start and goal): the
            # paths' own checks cover it, and a robot already touching a pedestrian at its start
            # must not make every pair "distinct"
            hit = ((cx * cx + cy * cy) < obstacles.radius_m ** 2) & ((ex * ex + ey * ey) > 1e-12)[None]
            return ~(hit.any(axis=2).any(axis=0) | static_hit)
        m = len(others)
        free = obstacles.segments_free(np.tile(pa, (m, 1)), pb.reshape(-1, 3), self.segment_mode)
        return np.all(free.reshape(m, -1), axis=1)


    @staticmethod
    def _static_hits(pa: np.ndarray, pb: np.ndarray, obstacles: StateTimeObstacles) -> np.ndarray:
        """(m,) True where a line pa(s) -> pb_i(s) comes within the static clearance of a static
        obstacle (a prism is the same at every t, so the lines' times play no part); a
        zero-length line (a shared point) is exempt as for the pedestrians."""
        m, k = pb.shape[:2]
        if not obstacles.static:
            return np.zeros(m, dtype=bool)
        a = np.broadcast_to(pa[None, :, :2], (m, k, 2)).reshape(-1, 2)
        b = pb[..., :2].reshape(-1, 2)
        d = obstacles.static_segment_distance(a, b, obstacles.static_clearance_m).min(axis=1)
        moving = np.sum((b - a) ** 2, axis=1) > 1e-12
        return ((d < obstacles.static_clearance_m) & moving).reshape(m, k).any(axis=1)


def make_comparator(name: str, check_dt_s: float, segment_mode: str = "cv") -> TopologyComparator:
    if name == "uvd":
        return UvdComparator(check_dt_s, segment_mode)
    raise ValueError(f"unknown topology comparison {name!r}")
