"""Plane geometry shared by the planners: a polyline path parameterised by arc length."""
from __future__ import annotations

import numpy as np


class Polyline:
    """A piecewise-linear path through waypoints (w, 2), parameterised by arc length s [m]."""

    def __init__(self, waypoints_m: np.ndarray):
        pts = np.asarray(waypoints_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError("a path needs at least two 2-D waypoints")
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = np.concatenate([[True], seg_len > 1e-9])
        pts = pts[keep]
        if pts.shape[0] < 2:
            raise ValueError("a path needs two distinct waypoints")
        self.points_m = pts
        seg = np.diff(pts, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        self._tangents = seg / self._seg_len[:, None]
        self.s_m = np.concatenate([[0.0], np.cumsum(self._seg_len)])

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def _segment(self, s_m: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.s_m, s_m, side="right") - 1, 0, len(self._seg_len) - 1)

    def point(self, s_m) -> np.ndarray:
        """Position at arc length s (extrapolated along the end segments beyond the ends)."""
        s = np.asarray(s_m, dtype=float)
        i = self._segment(s)
        return self.points_m[i] + self._tangents[i] * (s - self.s_m[i])[..., None]

    def tangent(self, s_m) -> np.ndarray:
        """Unit tangent at arc length s."""
        return self._tangents[self._segment(np.asarray(s_m, dtype=float))]

    def project(self, p_m: np.ndarray) -> float:
        """Arc length of the point of the path nearest to p (the end segments extended)."""
        p = np.asarray(p_m, dtype=float)
        rel = p[None, :] - self.points_m[:-1]
        t = np.einsum("ij,ij->i", rel, self._tangents)
        t_clipped = t.copy()
        t_clipped[1:] = np.maximum(t_clipped[1:], 0.0)
        t_clipped[:-1] = np.minimum(t_clipped[:-1], self._seg_len[:-1])
        d = np.linalg.norm(rel - self._tangents * t_clipped[:, None], axis=1)
        i = int(np.argmin(d))
        return float(self.s_m[i] + t_clipped[i])

    def distance_m(self, p_m, segments=None) -> np.ndarray:
        """Distance [m] from each point (..., 2) to the path, its first and last segments
        extended beyond the ends (the road goes on), as in `project`. `segments`: indices of
        the segments to measure to (default all), to keep long paths cheap."""
        p = np.asarray(p_m, dtype=float)
        last = len(self._seg_len) - 1
        idx = np.arange(last + 1) if segments is None else np.asarray(segments, dtype=int)
        rel = p[..., None, :] - self.points_m[idx]                  # (..., segments, 2)
        along = np.einsum("...sj,sj->...s", rel, self._tangents[idx])
        along = np.clip(along, np.where(idx == 0, -np.inf, 0.0),
                        np.where(idx == last, np.inf, self._seg_len[idx]))
        d = np.linalg.norm(rel - along[..., None] * self._tangents[idx], axis=-1)
        return d.min(axis=-1)

    def past_end(self, p_m: np.ndarray) -> bool:
        """True once p lies beyond the path's end (across the normal through the last point):
        the success condition of EXPERIMENTS.md (x > 25 on the straight road)."""
        return float(np.dot(np.asarray(p_m, float) - self.points_m[-1], self._tangents[-1])) > 0.0


def road_edges(waypoints_m: np.ndarray, half_width_m: float, extend_m: float):
    """The road's two edges as straight pieces: yields (side, normal, a, b) per path segment and
    side (+1 left, -1 right), a and b the edge's end points at `half_width_m` from the path, the
    first and last segments extended by `extend_m` beyond the path's ends (the road goes on)."""
    pts = np.asarray(waypoints_m, dtype=float)
    for i in range(len(pts) - 1):
        a, b = pts[i], pts[i + 1]
        tangent = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-tangent[1], tangent[0]])
        a = a - tangent * (extend_m if i == 0 else 0.0)
        b = b + tangent * (extend_m if i == len(pts) - 2 else 0.0)
        for side in (1.0, -1.0):
            yield side, normal, a + side * half_width_m * normal, b + side * half_width_m * normal
