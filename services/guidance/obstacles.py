"""State-time obstacles (Section III-A): pedestrian discs moving along their predictions.

The obstacle set is O = U_t (O_t, t) in X = R^2 x [0, T]. Pedestrian j's centre o_j(t) is stored on
the planner's time grid t_k = k * dt_s (k = 0..K, relative to the planner's `now`), linear between
grid steps and linearly extrapolated beyond the ends (the predictions are piecewise linear in time).
A point (x, y, t) collides when ||p - o_j(t)|| < R with R = r + r_obs (robot + pedestrian radius).

The inner loop of the planner is `segment_min_distance`: the minimum over a straight (x, y, t)
segment of the distance to every pedestrian, vectorised over segments and pedestrians.

Static obstacles (common.world: discs, convex polygons) are vertical prisms: the same footprint at
every t, grown by `static_clearance_m` (robot radius + the guidance's margin). A point collides
with one when its signed distance is below that clearance; a segment, when its xy-projection comes
within it (time plays no part).
"""
from __future__ import annotations

import numpy as np

from common.messages import PedestrianPredictions
from common.world import Obstacle, nearest, segment_distances

_EPS = 1e-12


def closest_time_on_relative_motion(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """The u in [0, 1] at which ||d0 + (d1 - d0) u|| is least (the minimiser of
    `closest_on_relative_motion`)."""
    d0, d1 = np.broadcast_arrays(d0, d1)
    e = d1 - d0
    ee = np.einsum("...i,...i->...", e, e)
    return np.clip(-np.einsum("...i,...i->...", d0, e) / np.maximum(ee, _EPS), 0.0, 1.0)


def closest_on_relative_motion(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """min over u in [0, 1] of ||d0 + (d1 - d0) u|| (arrays (..., 2)) in closed form: the relative
    position is linear in u, so ||.||^2 is a quadratic in u minimised at u* = -d0.e / e.e, clipped."""
    # written per component: for these small arrays numpy's per-call overhead dominates, and
    # plain ufuncs are cheaper than einsum/clip
    d0, d1 = np.broadcast_arrays(d0, d1)
    x0, y0 = d0[..., 0], d0[..., 1]
    ex, ey = d1[..., 0] - x0, d1[..., 1] - y0
    ee = ex * ex + ey * ey
    u = -(x0 * ex + y0 * ey) / np.maximum(ee, _EPS)
    u = np.minimum(np.maximum(u, 0.0), 1.0)
    cx, cy = x0 + ex * u, y0 + ey * u
    return np.sqrt(cx * cx + cy * cy)


class StateTimeObstacles:
    """Pedestrian discs on the planner's time grid.

    positions_m: (n, K + 1, 2) centres at t_k = k * dt_s [s] (relative time); radius_m: R = r + r_obs.
    static: static obstacles (prisms), kept `static_clearance_m` [m] clear of.
    radius_growth_mps, radius_growth_max_m: R grows with the relative time t [s] of the check,
    R(t) = radius_m + min(radius_growth_mps t, radius_growth_max_m) (0: a constant R, the paper's).
    """

    def __init__(self, positions_m: np.ndarray, dt_s: float, radius_m: float,
                 static: tuple[Obstacle, ...] = (), static_clearance_m: float = 0.0,
                 radius_growth_mps: float = 0.0, radius_growth_max_m: float = 0.0):
        pos = np.asarray(positions_m, dtype=float)
        if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[1] < 2:
            raise ValueError("positions_m must be (n, K + 1 >= 2, 2)")
        self.positions_m = pos
        self.dt_s = float(dt_s)
        self.radius_m = float(radius_m)
        # velocity of each grid step (n, K, 2): positions_at is then one gather and one multiply-add
        self._step_velocity = np.diff(pos, axis=1) / self.dt_s
        # constant-velocity predictions (the Kalman predictor's and the oracle's) need no gather:
        # o(t) = o_0 + v t, exactly what the grid interpolation gives for them
        # (np.allclose's test with atol 1e-9 and its rtol 1e-5, written out: allclose costs more
        # than the rest of this constructor; the two differ only for infinite velocities)
        v0 = self._step_velocity[:, :1, :]
        cv = np.all(np.abs(self._step_velocity - v0) <= 1e-9 + 1e-5 * np.abs(v0))
        self._cv_velocity = v0[:, 0, :] if cv else None
        self._p0 = pos[:, 0, :]
        self._cache: dict = {}
        self.static = tuple(static)
        self.static_clearance_m = float(static_clearance_m)
        self.radius_growth_mps = float(radius_growth_mps)
        self.radius_growth_max_m = float(radius_growth_max_m)

    def radius_at(self, t_s: np.ndarray) -> np.ndarray:
        """R(t) [m] at relative times t [s]: radius_m + min(radius_growth_mps t, radius_growth_max_m)."""
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        return self.radius_m + np.minimum(self.radius_growth_mps * t, self.radius_growth_max_m)

    @property
    def grows(self) -> bool:
        return self.radius_growth_mps > 0.0 and self.radius_growth_max_m > 0.0

    @classmethod
    def from_predictions(cls, predictions: PedestrianPredictions | None, now_s: float, dt_s: float,
                         steps: int, radius_m: float, static: tuple[Obstacle, ...] = (),
                         static_clearance_m: float = 0.0, radius_growth_mps: float = 0.0,
                         radius_growth_max_m: float = 0.0) -> "StateTimeObstacles":
        """Re-sample predictions (by their stamp, `positions_at`) onto t_k = now_s + k dt_s."""
        times = now_s + np.arange(steps + 1) * dt_s
        grow = (radius_growth_mps, radius_growth_max_m)
        if predictions is None or predictions.count == 0:
            return cls(np.zeros((0, steps + 1, 2)), dt_s, radius_m, static, static_clearance_m, *grow)
        return cls(predictions.positions_at(times), dt_s, radius_m, static, static_clearance_m, *grow)

    @property
    def count(self) -> int:
        """The number of pedestrians (static obstacles: `static`)."""
        return int(self.positions_m.shape[0])

    @property
    def empty(self) -> bool:
        """Neither pedestrians nor static obstacles."""
        return self.count == 0 and not self.static

    # ------------------------------------------------------- static prisms
    def static_point_distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance (S, m) [m] from points (S, 2) to each static obstacle."""
        return nearest(self.static, np.asarray(xy, dtype=float).reshape(-1, 2))[1]

    def static_points_free(self, xyt: np.ndarray) -> np.ndarray:
        """(S,) True where a point (x, y, t) keeps `static_clearance_m` from every static obstacle."""
        xyt = np.asarray(xyt, dtype=float).reshape(-1, 3)
        if not self.static:
            return np.ones(xyt.shape[0], dtype=bool)
        return np.all(self.static_point_distance(xyt[:, :2]) >= self.static_clearance_m, axis=1)

    def static_segment_distance(self, a: np.ndarray, b: np.ndarray,
                                cutoff_m: float | None = None) -> np.ndarray:
        """Least signed distance (M, m) [m] of the xy-projections of segments a -> b ((M, >= 2))
        to each static obstacle (exact below `cutoff_m`, a lower bound above it)."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        return segment_distances(self.static, a.reshape(-1, a.shape[-1])[:, :2],
                                 b.reshape(-1, b.shape[-1])[:, :2], cutoff_m)

    def static_segments_free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(M,) True where the xy-projection of a -> b keeps `static_clearance_m` from every
        static obstacle."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        if not self.static:
            return np.ones(a.shape[0], dtype=bool)
        return np.all(self.static_segment_distance(a, b, self.static_clearance_m)
                      >= self.static_clearance_m, axis=1)

    @property
    def steps(self) -> int:
        return int(self.positions_m.shape[1] - 1)

    def positions_at(self, t_s: np.ndarray) -> np.ndarray:
        """Centres (n, *t.shape, 2) at relative times t [s]: linear in each grid step, linearly
        extrapolated before 0 and after the last step."""
        t = np.asarray(t_s, dtype=float)
        if self._cv_velocity is not None:
            if t.ndim == 1:
                return self._p0[:, None, :] + self._cv_velocity[:, None, :] * t[None, :, None]
            shape = (self.count,) + t.shape + (2,)
            return (self.positions_m[:, 0, :].reshape((self.count,) + (1,) * t.ndim + (2,))
                    + self._cv_velocity.reshape((self.count,) + (1,) * t.ndim + (2,))
                    * t[None, ..., None]).reshape(shape)
        j0 = np.minimum(np.maximum(np.floor(t / self.dt_s).astype(np.intp), 0), self.steps - 1)
        tau = (t - j0 * self.dt_s)[None, ..., None]
        return self.positions_m[:, j0, :] + self._step_velocity[:, j0, :] * tau

    def positions_at_cached(self, key, t_s: np.ndarray) -> np.ndarray:
        """positions_at memoised under `key` (for check times that repeat within one iteration)."""
        out = self._cache.get(key)
        if out is None:
            out = self._cache[key] = self.positions_at(t_s)
        return out

    # ---------------------------------------------------------------- points
    def point_min_distance(self, xyt: np.ndarray) -> np.ndarray:
        """Distance (S, n) [m] from points (S, 3) = (x, y, t) to each pedestrian centre at t."""
        xyt = np.asarray(xyt, dtype=float).reshape(-1, 3)
        o = self.positions_at(xyt[:, 2])                      # (n, S, 2)
        d = xyt[None, :, :2] - o
        return np.sqrt(np.einsum("nsi,nsi->sn", d, d))

    def points_free(self, xyt: np.ndarray) -> np.ndarray:
        """(S,) True where a point is collision-free (clearance >= R from every pedestrian, and
        the static clearance from every static obstacle)."""
        free = self.static_points_free(xyt)
        if self.count == 0:
            return free
        if self.grows:
            return free & np.all(self.point_min_distance(xyt) >= self.radius_at(xyt[:, 2])[:, None], axis=1)
        return free & np.all(self.point_min_distance(xyt) >= self.radius_m, axis=1)

    # -------------------------------------------------------------- segments
    def segment_min_distance(self, a: np.ndarray, b: np.ndarray, mode: str = "cv") -> np.ndarray:
        """Minimum distance (M, n) [m] over straight state-time segments a -> b ((M, 3) each) to
        each pedestrian, at every time the segment spans.

        The segment is p(u) = a + (b - a) u, u in [0, 1], at time t(u) = t_a + (t_b - t_a) u.
        mode 'cv': the pedestrian moves linearly from o(t_a) to o(t_b) over the segment (exact for
        constant-velocity predictions); the relative position is linear in u, so the minimum is one
        closed-form quadratic minimisation per (segment, pedestrian): O(M n).
        mode 'piecewise': the segment is cut at every prediction step it spans; within each piece
        both motions are linear, so each piece is the same closed form: exact for any piecewise
        linear prediction, O(M n K).
        A segment at one instant (t_a = t_b) is a line in the plane against static discs.
        """
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        if self.count == 0:
            return np.full((a.shape[0], 0), np.inf)
        return self._segment_min_distance(a, b, mode, *self._relative_ends(a, b))

    def _relative_ends(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segments' ends relative to each pedestrian at their times: (n, M, 2) each."""
        o = self.positions_at(np.concatenate([a[:, 2], b[:, 2]]))   # one call for both ends
        return a[None, :, :2] - o[:, :a.shape[0]], b[None, :, :2] - o[:, a.shape[0]:]

    def _segment_min_distance(self, a: np.ndarray, b: np.ndarray, mode: str, rel_a: np.ndarray,
                              rel_b: np.ndarray) -> np.ndarray:
        d_cv = closest_on_relative_motion(rel_a, rel_b).T        # (M, n)
        if mode == "cv":
            return d_cv
        if mode != "piecewise":
            raise ValueError(f"unknown segment check mode {mode!r}")
        t_lo = np.minimum(a[:, 2], b[:, 2])
        t_hi = np.maximum(a[:, 2], b[:, 2])
        first = np.where((a[:, 2] <= b[:, 2])[:, None], a, b)
        last = np.where((a[:, 2] <= b[:, 2])[:, None], b, a)
        span = t_hi - t_lo
        grid = np.arange(self.steps + 1) * self.dt_s
        # breakpoints per segment: its ends and every grid time inside (others clip onto the ends,
        # giving zero-length pieces that are exact point checks)
        bp = np.concatenate([t_lo[:, None], np.clip(grid[None, :], t_lo[:, None], t_hi[:, None]),
                             t_hi[:, None]], axis=1)            # (M, K + 3)
        u = (bp - t_lo[:, None]) / np.maximum(span, _EPS)[:, None]
        p = first[:, None, :2] + (last[:, None, :2] - first[:, None, :2]) * u[..., None]  # (M, B, 2)
        o = self.positions_at(bp)                             # (n, M, B, 2)
        rel = p[None] - o
        d = closest_on_relative_motion(rel[:, :, :-1], rel[:, :, 1:]).min(axis=2).T   # (M, n)
        # an instantaneous segment has no time pieces: the cv form is exact for it
        return np.where((span < 1e-9)[:, None], d_cv, d)

    def segments_free(self, a: np.ndarray, b: np.ndarray, mode: str = "cv") -> np.ndarray:
        """(M,) True where the segment a -> b keeps clearance >= R from every pedestrian (and its
        xy-projection the static clearance from every static obstacle)."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        free = self.static_segments_free(a, b)
        if self.count == 0:
            return free
        if self.grows:
            # the distance and the radius from the same relative ends (computed once)
            rel = self._relative_ends(a, b)
            return free & np.all(self._segment_min_distance(a, b, mode, *rel)
                                 >= self._segment_radius(a, b, *rel), axis=1)
        return free & np.all(self.segment_min_distance(a, b, mode) >= self.radius_m, axis=1)

    def segment_radius(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """R (M, n) [m] a segment a -> b must keep from each pedestrian with a growing R: R(t*) at
        the time t* of the closest approach on the constant-velocity form (R is checked there,
        not its least margin over the whole segment)."""
        a = np.asarray(a, dtype=float).reshape(-1, 3)
        b = np.asarray(b, dtype=float).reshape(-1, 3)
        return self._segment_radius(a, b, *self._relative_ends(a, b))

    def _segment_radius(self, a: np.ndarray, b: np.ndarray, rel_a: np.ndarray,
                        rel_b: np.ndarray) -> np.ndarray:
        u = closest_time_on_relative_motion(rel_a, rel_b).T     # (M, n)
        return self.radius_at(a[:, 2:3] + (b[:, 2:3] - a[:, 2:3]) * u)
