"""Visibility-PRM in state-time space (Section III-B, Algorithm 1) and the graph search.

Nodes are (x [m], y [m], t [s]) with t relative to the planner's now. The start (t = 0) and the
goal (t = T) are the first two guards. In the multi-goal extension the goal guard stands for a row
of goals: a sample sees it when it sees any goal of the row, and connects to the cheapest visible
one (the row counts as one guard, so a sample seeing two goals is not discarded as seeing 3).

Batching (the inner loop): the candidate samples of one iteration are drawn at once, and the
visibility of all of them to a guard is computed in one vectorised call when the guard is added
(start and goal first, then each new guard against the samples not processed yet).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from common.geometry import Polyline
from services.guidance.obstacles import StateTimeObstacles
from services.guidance.topology import TopologyComparator

GUARD = "guard"
CONNECTOR = "connector"
START = 0   # node index of the start guard
GOAL = 1    # node index of the goal guard


@dataclass
class PrmNode:
    """A graph node. Connectors join guards[0] (earlier) to guards[1] (later) and carry the
    segment ID alpha (Section III-C); goal_index says which goal of the row a connector uses."""

    xyt: np.ndarray
    kind: str
    guards: tuple[int, int] | None = None
    segment_id: int = -1
    goal_index: int = 0
    path_xyt: np.ndarray | None = None    # Path(L0, x, L1) of a connector (3, 3)
    length_m: float = 0.0                 # Length of that path (prm.PrmSettings.length_time_scale)


@dataclass
class PrmGraph:
    nodes: list[PrmNode]
    goals_xyt: np.ndarray                 # (G, 3), ordered by goal cost (preferred first)
    goal_costs_m: np.ndarray              # (G,) lateral distance from the preferred goal [m]
    samples_tried: int = 0
    reintroduced: int = 0
    rejected_dynamics: int = 0

    def guard_xyt(self, g: int, goal_index: int = 0) -> np.ndarray:
        return self.goals_xyt[goal_index] if g == GOAL else self.nodes[g].xyt

    def connector_path(self, c: int) -> np.ndarray:
        """Path(L0, x, L1) (3, 3) of connector c."""
        n = self.nodes[c]
        if n.path_xyt is not None:
            return n.path_xyt
        g0, g1 = n.guards
        return np.stack([self.guard_xyt(g0), n.xyt, self.guard_xyt(g1, n.goal_index)])

    @property
    def guard_count(self) -> int:
        return sum(1 for n in self.nodes if n.kind == GUARD)

    @property
    def connector_count(self) -> int:
        return sum(1 for n in self.nodes if n.kind == CONNECTOR)


@dataclass(frozen=True)
class DynamicLimits:
    """Robot limits used by NewSample and ConnectionInvalid."""

    v_max_mps: float
    accel_min_mps2: float
    accel_max_mps2: float


def lateral_offsets_m(path: Polyline, xy: np.ndarray) -> np.ndarray:
    """Signed lateral offset (left positive) [m] of points (S, 2) from the polyline, vectorised."""
    a = path.points_m[:-1]
    tan = np.diff(path.points_m, axis=0)
    seg_len = np.linalg.norm(tan, axis=1)
    tan = tan / seg_len[:, None]
    rel = xy[:, None, :] - a[None]                                     # (S, W, 2)
    along = np.einsum("swi,wi->sw", rel, tan)
    along_c = along.copy()
    along_c[:, 1:] = np.maximum(along_c[:, 1:], 0.0)                   # end segments extended
    along_c[:, :-1] = np.minimum(along_c[:, :-1], seg_len[:-1])
    foot = a[None] + tan[None] * along_c[..., None]
    dist = np.linalg.norm(xy[:, None, :] - foot, axis=2)
    w = np.argmin(dist, axis=1)
    idx = np.arange(xy.shape[0])
    cross = tan[w, 0] * rel[idx, w, 1] - tan[w, 1] * rel[idx, w, 0]
    return cross


def reachable_distance_m(t_s: np.ndarray, v0_mps: float, lim: DynamicLimits) -> tuple[np.ndarray, np.ndarray]:
    """(d_min, d_max) [m] the robot can travel in t [s] from speed v0 along a straight line,
    accelerating at accel_max up to v_max or braking at accel_min down to standstill."""
    v0 = float(np.clip(v0_mps, 0.0, lim.v_max_mps))
    a_max = max(lim.accel_max_mps2, 1e-6)
    a_min = min(lim.accel_min_mps2, -1e-6)
    t_acc = (lim.v_max_mps - v0) / a_max
    d_hi = np.where(t_s <= t_acc, v0 * t_s + 0.5 * a_max * t_s ** 2,
                    v0 * t_acc + 0.5 * a_max * t_acc ** 2 + lim.v_max_mps * (t_s - t_acc))
    t_dec = v0 / -a_min
    d_lo = np.where(t_s <= t_dec, v0 * t_s + 0.5 * a_min * t_s ** 2, v0 ** 2 / (-2.0 * a_min))
    return np.maximum(d_lo, 0.0), d_hi


def new_samples(rng: np.random.Generator, count: int, *, mode: str, start_xyt: np.ndarray,
                speed_mps: float, goals_xyt: np.ndarray, horizon_s: float, path: Polyline,
                lateral_max_m: float, lim: DynamicLimits, obstacles: StateTimeObstacles,
                arc_half_angle_rad: float, time_margin_s: float, oversampling: int) -> np.ndarray:
    """NewSample (Algorithm 1, line 8) for `count` samples at once: (<= count, 3).

    mode 'arc' (P_PRM of Section IV): time t uniform in [margin, T - margin], position uniform over
    the forward arc (around the start-goal direction) of the annulus the robot can reach in t under
    its velocity and acceleration limits; kept when inside the road, able to reach a goal by T at
    v_max (so the state is feasible from both ends), and collision-free. mode 'box': uniform over the road between the start's and the
    goal's arc length, t uniform; kept when collision-free.
    """
    if count <= 0:
        return np.zeros((0, 3))
    n = count * oversampling
    margin = min(time_margin_s, 0.25 * horizon_s)
    t = rng.uniform(margin, horizon_s - margin, n)
    if mode == "arc":
        d_lo, d_hi = reachable_distance_m(t, speed_mps, lim)
        # uniform over the area of the annulus sector (not over the radius, which would crowd
        # the samples near the start)
        d = np.sqrt(d_lo ** 2 + (d_hi ** 2 - d_lo ** 2) * rng.random(n))
        heading = np.arctan2(goals_xyt[0, 1] - start_xyt[1], goals_xyt[0, 0] - start_xyt[0])
        ang = heading + rng.uniform(-arc_half_angle_rad, arc_half_angle_rad, n)
        xy = start_xyt[None, :2] + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        keep = np.abs(lateral_offsets_m(path, xy)) <= lateral_max_m
        to_goal = np.min(np.linalg.norm(xy[:, None, :] - goals_xyt[None, :, :2], axis=2), axis=1)
        keep &= to_goal <= lim.v_max_mps * (goals_xyt[0, 2] - t)
    elif mode == "box":
        s0 = path.project(start_xyt[:2])
        s1 = path.project(goals_xyt[0, :2])
        s = rng.uniform(min(s0, s1), max(s0, s1), n)
        lat = rng.uniform(-lateral_max_m, lateral_max_m, n)
        tan = path.tangent(s)
        xy = path.point(s) + lat[:, None] * np.stack([-tan[:, 1], tan[:, 0]], axis=1)
        keep = np.ones(n, dtype=bool)
    else:
        raise ValueError(f"unknown sampling mode {mode!r}")
    xyt = np.column_stack([xy, t])[keep]
    xyt = xyt[obstacles.points_free(xyt)] if xyt.shape[0] else xyt
    return xyt[:count]


@dataclass
class PrmSettings:
    segment_mode: str = "cv"
    check_acceleration: bool = True
    time_limit_ms: float = 0.0
    min_segment_time_s: float = 0.05
    # c of Length(tau) = sum sqrt(dx^2 + dy^2 + (c dt)^2) [m] in the replacement test (0: in the plane)
    length_time_scale_mps: float = 0.0
    start_accel_min_time_s: float = 0.0  # floor of the first connection's time in the accel check


@dataclass
class _Visibility:
    """Visibility of every candidate sample to each guard, filled when the guard is added."""

    by_guard: dict[int, np.ndarray] = field(default_factory=dict)
    goal_choice: np.ndarray | None = None


def connection_invalid(a, b, lim: DynamicLimits, min_dt_s: float) -> bool:
    """ConnectionInvalid (Algorithm 1, lines 13, 15): the straight connection a -> b is not forward
    in time (by at least min_dt) or needs a speed above v_max. (Scalar maths on purpose: it runs
    once per sample, where numpy's per-call overhead would dominate.)"""
    dt = b[2] - a[2]
    if dt < min_dt_s:
        return True
    return math.hypot(b[0] - a[0], b[1] - a[1]) > lim.v_max_mps * dt + 1e-9


def acceleration_invalid(l0, x, l1, lim: DynamicLimits, v_start, start_min_time_s: float = 0.0) -> bool:
    """The velocity change at the connector over half the two connections' durations, or from
    the robot's velocity to the first connection (when l0 is the start, v_start given) over the
    first connection's duration (at least start_min_time_s), exceeds the acceleration limit (a
    piecewise-linear path has its acceleration at its nodes).

    Why the floor at the start: a reintroduced connector drifts towards t = 0, and a few
    centimetres of lateral offset over a 0.1 s first connection read as > 3 m/s^2, which dropped
    the propagated connector (and its ID) while passing a pedestrian; the smoothed spline spreads
    that change over its first control interval anyway."""
    a_lim = max(lim.accel_max_mps2, -lim.accel_min_mps2)
    dt1, dt2 = x[2] - l0[2], l1[2] - x[2]
    v1x, v1y = (x[0] - l0[0]) / dt1, (x[1] - l0[1]) / dt1
    v2x, v2y = (l1[0] - x[0]) / dt2, (l1[1] - x[1]) / dt2
    if math.hypot(v2x - v1x, v2y - v1y) > a_lim * 0.5 * (dt1 + dt2):
        return True
    return v_start is not None and (math.hypot(v1x - v_start[0], v1y - v_start[1])
                                    > a_lim * max(dt1, start_min_time_s))


def start_visible(obstacles: StateTimeObstacles, start_xyt: np.ndarray, xyt: np.ndarray,
                  mode: str) -> np.ndarray:
    """Segments start -> xyt free of collision, where a pedestrian (or a static obstacle's
    clearance) the robot already overlaps at the start (distance d_0 < R, e.g. after a near miss)
    only forbids getting closer than d_0: moving away from it stays possible instead of every
    connection from the start failing."""
    free = np.ones(xyt.shape[0], dtype=bool)
    if obstacles.static:
        d0 = obstacles.static_point_distance(start_xyt[None, :2])[0]
        threshold = np.minimum(obstacles.static_clearance_m, d0 - 1e-6)
        d = obstacles.static_segment_distance(np.broadcast_to(start_xyt, xyt.shape), xyt,
                                              obstacles.static_clearance_m)
        free &= np.all(d >= threshold[None], axis=1)
    if obstacles.count == 0:
        return free
    d = obstacles.segment_min_distance(np.broadcast_to(start_xyt, xyt.shape), xyt, mode)
    d0 = obstacles.point_min_distance(start_xyt[None])[0]
    threshold = np.minimum(obstacles.radius_m, d0 - 1e-6)
    return free & np.all(d >= threshold[None], axis=1)


def build_graph(obstacles: StateTimeObstacles, start_xyt: np.ndarray, goals_xyt: np.ndarray,
                goal_costs_m: np.ndarray, start_velocity_mps: np.ndarray,
                reintroduced: list[tuple[np.ndarray, int]], samples_xyt: np.ndarray,
                comparator: TopologyComparator, lim: DynamicLimits, settings: PrmSettings,
                new_segment_id, selected_segment_ids: frozenset = frozenset()) -> PrmGraph:
    """Algorithm 1. `reintroduced` are the previous graph's nodes (x, y, t - elapsed) with their
    segment IDs (-1 for guards), processed before the new `samples_xyt`; `new_segment_id()` gives
    an unused segment ID. Returns the graph (guards and connectors).

    `selected_segment_ids` (the previously selected trajectory's segments) win the ID transfer of
    a replacement: when two equivalent connectors meet and one carries such an ID, the survivor
    keeps that ID, whichever of the two is shorter. Why: a reintroduced node of the selected
    trajectory that is resampled halfway (its time reached zero) is processed after the other
    reintroduced connectors; as the paper's rule transfers the older node's ID, the selected
    trajectory took another trajectory's ID while passing a pedestrian."""
    t_begin = time.perf_counter()
    graph = PrmGraph([PrmNode(np.asarray(start_xyt, float), GUARD),       # AddGuard(x_0)
                      PrmNode(np.asarray(goals_xyt[0], float), GUARD)],   # AddGuard(x_N)
                     np.asarray(goals_xyt, float), np.asarray(goal_costs_m, float))
    n_re = len(reintroduced)
    cand = np.concatenate([np.reshape([r[0] for r in reintroduced], (-1, 3)), samples_xyt]) \
        if n_re else np.asarray(samples_xyt, float).reshape(-1, 3)
    cand_ids = [r[1] for r in reintroduced] + [-1] * (cand.shape[0] - n_re)
    graph.reintroduced = n_re
    if cand.shape[0] == 0:
        return graph
    vis = _Visibility()
    vis.by_guard[START] = start_visible(obstacles, start_xyt, cand, settings.segment_mode)
    n_goals = goals_xyt.shape[0]
    goal_free = obstacles.segments_free(np.repeat(cand, n_goals, axis=0),
                                        np.tile(goals_xyt, (cand.shape[0], 1)),
                                        settings.segment_mode).reshape(cand.shape[0], n_goals)
    vis.by_guard[GOAL] = goal_free.any(axis=1)
    vis.goal_choice = np.argmax(goal_free, axis=1)     # cheapest visible goal (row sorted by cost)
    v_start = np.asarray(start_velocity_mps, float).tolist() if settings.check_acceleration else None
    shared: dict[tuple[int, int], list[int]] = {}       # connectors by their guard pair
    vis_items = list(vis.by_guard.items())
    cand_list = cand.tolist()                           # python floats for the scalar checks
    # H(connector c, Path(L0, x_j, L1)) for the candidates j that see c's two guards, computed in
    # one batch the first time c is compared (UVD is symmetric), dropped when c is replaced
    equivalence: dict[int, np.ndarray] = {}

    for i in range(cand.shape[0]):
        if settings.time_limit_ms > 0 and (time.perf_counter() - t_begin) * 1e3 > settings.time_limit_ms:
            break
        graph.samples_tried += 1
        x = cand[i]
        visible = [g for g, v in vis_items if v[i]]                        # VisibleGuards
        if not visible:                                                   # AddGuard
            g_new = len(graph.nodes)
            graph.nodes.append(PrmNode(x.copy(), GUARD))
            rest = cand[i + 1:]
            v = np.zeros(cand.shape[0], dtype=bool)
            if rest.shape[0]:
                v[i + 1:] = obstacles.segments_free(np.broadcast_to(x, rest.shape), rest,
                                                    settings.segment_mode)
            vis.by_guard[g_new] = v
            vis_items = list(vis.by_guard.items())
            continue
        if len(visible) != 2:
            continue
        goal_index = int(vis.goal_choice[i]) if GOAL in visible else 0
        ga, gb = visible
        pa, pb = graph.guard_xyt(ga, goal_index), graph.guard_xyt(gb, goal_index)
        if pa[2] > pb[2]:
            ga, gb, pa, pb = gb, ga, pb, pa
        xl, pal, pbl = cand_list[i], pa.tolist(), pb.tolist()
        if (connection_invalid(pal, xl, lim, settings.min_segment_time_s)      # ConnectionInvalid
                or connection_invalid(xl, pbl, lim, settings.min_segment_time_s)
                or (settings.check_acceleration and acceleration_invalid(
                    pal, xl, pbl, lim, v_start if ga == START else None,
                    settings.start_accel_min_time_s))):
            graph.rejected_dynamics += 1
            continue
        tau = np.array([pal, xl, pbl])                                          # Path(L0, x, L1)
        c_t = settings.length_time_scale_mps
        length = (math.sqrt((xl[0] - pal[0]) ** 2 + (xl[1] - pal[1]) ** 2 + (c_t * (xl[2] - pal[2])) ** 2)
                  + math.sqrt((pbl[0] - xl[0]) ** 2 + (pbl[1] - xl[1]) ** 2 + (c_t * (pbl[2] - xl[2])) ** 2))
        node = PrmNode(x.copy(), CONNECTOR, (ga, gb), cand_ids[i], goal_index,  # InitializeConnector
                       tau, length)                     # Length(tau) with c = c_t
        neighbours = shared.setdefault((ga, gb), [])
        distinct = True
        hit = -1
        for slot, c in enumerate(neighbours):
            eq = equivalence.get(c)
            if eq is None:
                eq = equivalence[c] = _equivalence_to_candidates(
                    graph, c, i, ga, gb, cand, vis, comparator, obstacles)
            if eq[i]:
                hit = slot
                break
        if hit >= 0:
            distinct = False
            c = neighbours[hit]
            old_id = graph.nodes[c].segment_id
            if node.length_m < graph.nodes[c].length_m:
                if node.segment_id not in selected_segment_ids or old_id in selected_segment_ids:
                    node.segment_id = old_id                        # transfer the ID, replace
                graph.nodes[c] = node
                equivalence.pop(c, None)                            # its path changed
            elif node.segment_id in selected_segment_ids and old_id not in selected_segment_ids:
                graph.nodes[c].segment_id = node.segment_id         # the survivor keeps it
        if distinct:
            if node.segment_id < 0:
                node.segment_id = new_segment_id()
            neighbours.append(len(graph.nodes))
            graph.nodes.append(node)                                              # AddConnector
    return graph


def _equivalence_to_candidates(graph: PrmGraph, c: int, i: int, ga: int, gb: int, cand: np.ndarray,
                               vis: _Visibility, comparator: TopologyComparator,
                               obstacles: StateTimeObstacles) -> np.ndarray:
    """(S,) bool: connector c's path is equivalent to Path(L0, x_j, L1) for candidates j >= i
    that see both of c's guards (False elsewhere; the others are never asked)."""
    out = np.zeros(cand.shape[0], dtype=bool)
    js = i + np.flatnonzero(vis.by_guard[ga][i:] & vis.by_guard[gb][i:])
    if js.size == 0:
        return out
    paths = np.empty((js.size, 3, 3))
    paths[:, 0] = graph.guard_xyt(ga)          # the earlier guard is never the goal
    paths[:, 1] = cand[js]
    paths[:, 2] = graph.goals_xyt[vis.goal_choice[js]] if gb == GOAL else graph.guard_xyt(gb)
    out[js] = comparator.equivalent_many(graph.nodes[c].path_xyt, list(paths), obstacles)
    return out


@dataclass
class GeometricPath:
    """A start-goal path of the graph: node indices, its state-time points (m, 3), the segment IDs
    of its connectors, and the goal it ends at."""

    nodes: list[int]
    xyt: np.ndarray
    segment_ids: frozenset
    goal_index: int


def search_paths(graph: PrmGraph, comparator: TopologyComparator, obstacles: StateTimeObstacles,
                 max_paths: int, max_visits: int) -> list[GeometricPath]:
    """Depth-first search with a visited list from start to goal over guard -> connector -> guard
    edges (forward in time by construction); keeps the paths UVD-distinct from those kept before,
    up to `max_paths`, and stops after `max_visits` start-goal paths. Connectors out of a guard are
    tried shortest first, so of equivalent paths the shorter tends to be kept."""
    out: dict[int, list[int]] = {}
    for c, n in enumerate(graph.nodes):
        if n.kind == CONNECTOR:
            out.setdefault(n.guards[0], []).append(c)
    for g, cs in out.items():
        cs.sort(key=lambda c: graph.nodes[c].length_m)
    kept: list[GeometricPath] = []
    visits = 0

    def dfs(g: int, visited: set, trail: list[int]) -> None:
        nonlocal visits
        for c in out.get(g, ()):
            if len(kept) >= max_paths or visits >= max_visits:
                return
            nxt = graph.nodes[c].guards[1]
            if nxt in visited:
                continue
            if nxt == GOAL:
                visits += 1
                nodes = trail + [c, GOAL]
                gi = graph.nodes[c].goal_index
                xyt = np.stack([graph.guard_xyt(k, gi) if graph.nodes[k].kind == GUARD or k == GOAL
                                else graph.nodes[k].xyt for k in nodes])
                xyt[-1] = graph.goals_xyt[gi]
                if not np.any(comparator.equivalent_many(xyt, [p.xyt for p in kept], obstacles)):
                    seg = frozenset(graph.nodes[k].segment_id for k in nodes
                                    if graph.nodes[k].kind == CONNECTOR)
                    kept.append(GeometricPath(nodes, xyt, seg, gi))
                continue
            dfs(nxt, visited | {nxt}, trail + [c, nxt])

    dfs(START, {START}, [START])
    return kept
