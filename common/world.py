"""Static obstacles of a world (EXPERIMENTS.md, "Harder worlds"): discs and convex polygons.

Plain geometry shared by the simulator (social-force repulsion, collision judging), the planners
(guidance prisms, MPCC half-spaces) and the robot bridge's safety layer. In state-time an
obstacle is a vertical prism: the same footprint at every t.

Scenario-file form (`obstacles:`), also the wire form inside messages:
  {disc: [x, y], radius_m: r}
  {polygon: [[x, y], ...]}      # convex, clockwise or counter-clockwise (stored counter-clockwise)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Union

import numpy as np

from common.config import ConfigError


@dataclass(frozen=True, eq=False)
class DiscObstacle:
    """A disc of centre `center_m` (2,) and radius `radius_m` [m]."""

    center_m: np.ndarray
    radius_m: float

    def to_wire(self) -> dict:
        return {"disc": [float(self.center_m[0]), float(self.center_m[1])],
                "radius_m": float(self.radius_m)}


@dataclass(frozen=True, eq=False)
class PolygonObstacle:
    """A convex polygon, vertices `vertices_m` (n, 2) counter-clockwise, n >= 3."""

    vertices_m: np.ndarray

    def to_wire(self) -> dict:
        return {"polygon": self.vertices_m.tolist()}

    @property
    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Edge start points (n, 2) and outward unit normals (n, 2)."""
        a = self.vertices_m
        d = np.roll(a, -1, axis=0) - a
        normals = np.stack([d[:, 1], -d[:, 0]], axis=1)   # right of each edge: outside of a CCW polygon
        return a, normals / np.linalg.norm(normals, axis=1, keepdims=True)


Obstacle = Union[DiscObstacle, PolygonObstacle]


def parse_obstacle(raw: Any, field: str = "obstacles[0]") -> Obstacle:
    """One obstacle from its scenario-file / wire form; ConfigError names the field."""
    if not isinstance(raw, dict):
        raise ConfigError(field, "an obstacle is {disc: [x, y], radius_m: r} or {polygon: [...]}")
    kinds = {"disc", "polygon"} & set(raw)
    if len(kinds) != 1:
        raise ConfigError(field, "give exactly one of disc, polygon")
    if "disc" in raw:
        unknown = set(raw) - {"disc", "radius_m"}
        if unknown:
            raise ConfigError(f"{field}.{sorted(unknown)[0]}", "unknown field")
        center = np.asarray(_numbers(raw["disc"], f"{field}.disc"), dtype=float)
        if center.shape != (2,):
            raise ConfigError(f"{field}.disc", "is [x, y]")
        if "radius_m" not in raw:
            raise ConfigError(f"{field}.radius_m", "missing")
        radius = _numbers([raw["radius_m"]], f"{field}.radius_m")[0]
        if not radius > 0:
            raise ConfigError(f"{field}.radius_m", f"{radius} must be > 0")
        return DiscObstacle(center, float(radius))
    unknown = set(raw) - {"polygon"}
    if unknown:
        raise ConfigError(f"{field}.{sorted(unknown)[0]}", "unknown field")
    pts = raw["polygon"]
    if not isinstance(pts, (list, tuple)) or len(pts) < 3:
        raise ConfigError(f"{field}.polygon", "needs at least three [x, y] vertices")
    rows = [_numbers(p, f"{field}.polygon[{i}]") for i, p in enumerate(pts)]
    if any(len(r) != 2 for r in rows):
        raise ConfigError(f"{field}.polygon", "every vertex is [x, y]")
    return PolygonObstacle(_convex_ccw(np.array(rows, dtype=float), f"{field}.polygon"))


def _numbers(value: Any, field: str) -> list[float]:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(field, f"{value!r} is not a list of numbers")
    out = []
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
            raise ConfigError(field, f"{x!r} is not a finite number")
        out.append(float(x))
    return out


def _convex_ccw(v: np.ndarray, field: str) -> np.ndarray:
    d = np.roll(v, -1, axis=0) - v
    if np.any(np.linalg.norm(d, axis=1) < 1e-9):
        raise ConfigError(field, "has repeated vertices")
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    if np.all(cross <= 1e-12):
        v, cross = v[::-1].copy(), -cross[::-1]
    if not np.all(cross > 1e-12):
        raise ConfigError(field, "is not a convex polygon with its vertices in order")
    return v


def parse_obstacles(raw: Any, field: str = "obstacles") -> tuple[Obstacle, ...]:
    """A list of obstacles (scenario file `obstacles:` or a message's wire form)."""
    if raw is None:
        return ()
    if not isinstance(raw, (list, tuple)):
        raise ConfigError(field, "is a list of obstacles")
    return tuple(parse_obstacle(o, f"{field}[{i}]") for i, o in enumerate(raw))


def to_wire(obstacles: tuple[Obstacle, ...]) -> list[dict]:
    return [o.to_wire() for o in obstacles]


def nearest(obstacles: tuple[Obstacle, ...], points_m: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """For each point (k, 2) and obstacle (m): the nearest point of the obstacle's boundary
    (k, m, 2) and the signed distance to the obstacle (k, m) [m], negative inside.

    Outside a convex polygon the nearest boundary point is the nearest point of the polygon;
    inside, it is the nearest point of its nearest edge.
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    k, m = p.shape[0], len(obstacles)
    near = np.zeros((k, m, 2))
    dist = np.full((k, m), np.inf)
    for j, ob in enumerate(obstacles):
        if isinstance(ob, DiscObstacle):
            rel = p - ob.center_m
            n = np.linalg.norm(rel, axis=1)
            unit = np.where(n[:, None] > 1e-12, rel / np.maximum(n, 1e-12)[:, None],
                            np.array([1.0, 0.0]))
            near[:, j] = ob.center_m + unit * ob.radius_m
            dist[:, j] = n - ob.radius_m
            continue
        a, normals = ob.edges
        b = np.roll(a, -1, axis=0)
        ab = b - a                                              # (n, 2)
        t = np.einsum("kne,ne->kn", p[:, None, :] - a[None], ab) / np.einsum("ne,ne->n", ab, ab)
        q = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]     # (k, n, 2)
        d_edge = np.linalg.norm(p[:, None, :] - q, axis=2)          # (k, n)
        i = np.argmin(d_edge, axis=1)
        near[:, j] = q[np.arange(k), i]
        side = np.einsum("kne,ne->kn", p[:, None, :] - a[None], normals)   # > 0 outside edge n
        inside = np.all(side <= 0.0, axis=1)
        dist[:, j] = np.where(inside, -d_edge[np.arange(k), i], d_edge[np.arange(k), i])
    return near, dist


def clearance_m(obstacles: tuple[Obstacle, ...], points_m: np.ndarray, radius_m: float
                ) -> np.ndarray:
    """Per point (k,): the gap [m] between a disc of `radius_m` there and the nearest obstacle
    (inf without obstacles); negative means overlap."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    if not obstacles:
        return np.full(p.shape[0], np.inf)
    return nearest(obstacles, p)[1].min(axis=1) - float(radius_m)


def segment_distances(obstacles: tuple[Obstacle, ...], a_m: np.ndarray, b_m: np.ndarray,
                      cutoff_m: float | None = None) -> np.ndarray:
    """For each segment a -> b ((M, 2) each) and obstacle (m): the minimum over the segment of the
    signed distance to the obstacle (M, m) [m]: the gap when the segment stays outside, minus the
    deepest penetration when it enters (a segment of zero length is its point).

    Disc: the segment's closest point to the centre. Convex polygon: inside, the signed distance
    is max_i n_i.(p - a_i) over the edges i, piecewise linear along the segment, so its minimum
    is at an end or where two edge lines cross; when that minimum is positive the segment misses
    the polygon and the gap is the least end-point-to-edge distance of the two.

    With `cutoff_m`, a polygon's distance is computed exactly only for the segments that come
    within `cutoff_m` of its bounding disc; for the others a lower bound >= `cutoff_m` is given
    (enough for a test "distance >= cutoff", at a fraction of the cost).
    """
    a = np.asarray(a_m, dtype=float).reshape(-1, 2)
    b = np.asarray(b_m, dtype=float).reshape(-1, 2)
    M = a.shape[0]
    out = np.full((M, len(obstacles)), np.inf)
    e = b - a
    ee = np.einsum("mi,mi->m", e, e)
    for j, ob in enumerate(obstacles):
        if isinstance(ob, DiscObstacle):
            u = np.clip(np.einsum("mi,mi->m", ob.center_m - a, e) / np.maximum(ee, 1e-12), 0.0, 1.0)
            q = a + u[:, None] * e
            out[:, j] = np.linalg.norm(q - ob.center_m, axis=1) - ob.radius_m
            continue
        if cutoff_m is not None:
            centre = ob.vertices_m.mean(axis=0)
            reach = float(np.max(np.linalg.norm(ob.vertices_m - centre, axis=1)))
            u = np.clip(np.einsum("mi,mi->m", centre - a, e) / np.maximum(ee, 1e-12), 0.0, 1.0)
            bound = np.linalg.norm(a + u[:, None] * e - centre, axis=1) - reach
            near_rows = bound < cutoff_m
            out[:, j] = bound
            if np.any(near_rows):
                out[near_rows, j] = _polygon_segment_distance(ob, a[near_rows], b[near_rows])
            continue
        out[:, j] = _polygon_segment_distance(ob, a, b)
    return out


def _polygon_segment_distance(ob: PolygonObstacle, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """segment_distances for one convex polygon and segments a -> b ((M, 2) each): (M,)."""
    M = a.shape[0]
    e = b - a
    v, normals = ob.edges
    c = np.einsum("ni,mni->mn", normals, a[:, None, :] - v[None])       # (M, n) at u = 0
    k = e @ normals.T                                                   # (M, n) slope in u
    # crossings of edge lines i and j: c_i + u k_i = c_j + u k_j
    dk = k[:, :, None] - k[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        u_x = (c[:, None, :] - c[:, :, None]) / dk
    u_x = np.where(np.isfinite(u_x), np.clip(u_x, 0.0, 1.0), 0.0).reshape(M, -1)
    u_all = np.concatenate([np.zeros((M, 1)), np.ones((M, 1)), u_x], axis=1)   # (M, U)
    g = np.max(c[:, None, :] + u_all[..., None] * k[:, None, :], axis=2).min(axis=1)
    inside = g <= 0.0
    if np.all(inside):
        return g
    # outside: least distance between the segment and the polygon's edges (no crossing)
    w = np.roll(v, -1, axis=0)
    d = np.minimum.reduce([_point_segment(a[:, None], v[None], w[None]),
                           _point_segment(b[:, None], v[None], w[None]),
                           _point_segment(v[None], a[:, None], b[:, None]),
                           _point_segment(w[None], a[:, None], b[:, None])])   # (M, n)
    return np.where(inside, g, d.min(axis=1))


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments a -> b (broadcast over the leading axes, last axis 2)."""
    e = b - a
    u = np.clip(np.sum((p - a) * e, axis=-1) / np.maximum(np.sum(e * e, axis=-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[..., None] * e), axis=-1)
