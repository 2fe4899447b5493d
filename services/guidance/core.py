"""The guidance planner core (de Groot et al., ICRA 2023, Section III): one `step` per iteration.

    GuidancePlanner(config, world).step(state, predictions, path, now_s) -> GuidanceResult

Stages: state-time obstacles from the predictions (re-sampled to the planner's times by their
stamps) and the path's static obstacles (vertical prisms, grown by the robot's radius and the
clearance margin) -> goal (Section IV: the reference path point reached at v_ref at the horizon, projected
to the nearest collision-free position, horizon reduced when unreachable) -> Visibility-PRM
(Algorithm 1) with the previous graph reintroduced (propagation) -> depth-first search for
UVD-distinct geometric trajectories -> trajectory IDs re-identified from segment IDs -> point
optimisation and cubic splines -> J_select. No transport, no plotting: `debug` carries plain
arrays for `services.guidance.plotting`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import GuidanceTrajectories, PedestrianPredictions, ReferencePath, RobotState
from common.world import Obstacle, parse_obstacles
from services.guidance.config import GuidanceConfig
from services.guidance.obstacles import StateTimeObstacles
from services.guidance.prm import (CONNECTOR, GOAL, GUARD, START, DynamicLimits, GeometricPath,
                                   PrmGraph, PrmSettings, build_graph, new_samples, search_paths)
from services.guidance.selection import selection_costs
from services.guidance.smoothing import (PointsProblem, SplineSampler, geometric_points,
                                         solve_points_batch, velocity_points)
from services.guidance.topology import make_comparator, sample_path


@dataclass
class GuidanceResult:
    """`trajectories`: the message (count 0 when nothing was found); `debug`: plain arrays for
    plots (None unless config.debug or step(..., debug=True)); `stats`: counts and stage ms."""

    trajectories: GuidanceTrajectories
    debug: dict | None = None
    stats: dict = field(default_factory=dict)

    @property
    def selected_id(self) -> int:
        t = self.trajectories
        return int(t.ids[t.selected]) if t.selected >= 0 else -1


@dataclass
class _PrevNode:
    """A node of the previous graph, kept for ReintroduceSample: where it was, its segment ID
    (-1 for guards) and the geometric trajectory it lay on (for resampling halfway along it)."""

    xyt: np.ndarray
    segment_id: int
    kind: str
    trajectory: np.ndarray | None


class GuidancePlanner:
    """Globally guided trajectory search in (x, y, t). Deterministic for a given config.seed."""

    def __init__(self, config: GuidanceConfig, world: WorldConfig):
        self.config = config
        self.world = world
        self.comparator = make_comparator(config.topology, config.topology_check_dt_s, config.segment_check)
        robot = world.robot
        self.limits = DynamicLimits(robot.v_max_mps, robot.accel_min_mps2, robot.accel_max_mps2)
        self.settings = PrmSettings(config.segment_check, config.check_acceleration,
                                    config.time_limit_ms, min_segment_time_s=config.dt_s)
        # R = r + r_obs (+ a clearance margin beyond the paper: see config.clearance_margin_m)
        self.radius_m = robot.radius_m + world.pedestrian_radius_m + config.clearance_margin_m
        # a static obstacle is kept clear of by the robot's radius and the same margin
        self.static_clearance_m = robot.radius_m + config.clearance_margin_m
        self._static_key: list | None = None
        self._static: tuple[Obstacle, ...] = ()
        self._samplers: dict[tuple, SplineSampler] = {}
        self._polyline_key: bytes | None = None
        self._polyline: Polyline | None = None
        self.reset()

    def reset(self) -> None:
        """Forget everything of the previous run (graph, IDs, random stream)."""
        self._rng = np.random.default_rng(self.config.seed)
        self._next_segment_id = 1
        self._next_trajectory_id = 1
        self._trajectory_ids: dict[frozenset, int] = {}     # beta -> {alpha}: kept as {alpha} -> beta
        self._previous_selected_id = -1
        self._previous_nodes: list[_PrevNode] = []
        self._previous_now_s: float | None = None
        self._previous_level = 0                            # horizon reduction level last used
        self._previous_paths: list[tuple[int, np.ndarray]] = []   # (trajectory ID, geometric path)

    def follow_class(self, trajectory_id: int) -> None:
        """Take `trajectory_id` as the previously selected trajectory (the class of the plan a
        T-MPC selected, config.consistency_from_plan); a negative ID (no guided plan) leaves
        this planner's own selection in place."""
        if trajectory_id >= 0:
            self._previous_selected_id = int(trajectory_id)

    # ------------------------------------------------------------------ helpers
    def _new_segment_id(self) -> int:
        self._next_segment_id += 1
        return self._next_segment_id - 1

    def _new_trajectory_id(self) -> int:
        self._next_trajectory_id += 1
        return self._next_trajectory_id - 1

    def _path(self, path: ReferencePath) -> Polyline:
        key = np.ascontiguousarray(path.waypoints_m, dtype=float).tobytes()
        if key != self._polyline_key:
            self._polyline = Polyline(path.waypoints_m)
            self._polyline_key = key
        return self._polyline

    def _static_obstacles(self, path: ReferencePath) -> tuple[Obstacle, ...]:
        """The path's static obstacles, parsed once per distinct list (the bridge re-publishes
        the same path every second)."""
        raw = getattr(path, "obstacles", None) or []
        if raw != self._static_key:
            self._static = parse_obstacles(raw)
            self._static_key = list(raw)
        return self._static

    def _sampler(self, knots: np.ndarray, samples: np.ndarray) -> SplineSampler:
        key = (knots.size, round(float(knots[-1]), 9), samples.size, round(float(samples[-1]), 9))
        sampler = self._samplers.get(key)
        if sampler is None:
            if len(self._samplers) > 32:
                self._samplers.clear()
            sampler = self._samplers[key] = SplineSampler(knots, samples)
        return sampler

    def _goals(self, polyline: Polyline, start_xy: np.ndarray, horizon_s: float, v_ref_mps: float,
               lateral_max_m: float, obstacles: StateTimeObstacles):
        """Goal(s) at t = horizon: the point of the reference path v_ref * T ahead of the robot's
        projection, moved sideways to the nearest collision-free position (None if there is none
        within the road or it is out of reach at v_max). With multi_goal, also a row of free goals
        across the road; costs are lateral distances from the preferred goal [m], cheapest first."""
        cfg = self.config
        s_goal = polyline.project(start_xy) + v_ref_mps * horizon_s
        base = polyline.point(s_goal)
        tan = polyline.tangent(s_goal)
        normal = np.array([-tan[1], tan[0]])
        steps = np.arange(1, int(lateral_max_m / cfg.goal_lateral_step_m) + 1) * cfg.goal_lateral_step_m
        offsets = np.concatenate([[0.0], np.ravel(np.column_stack([steps, -steps]))])
        if cfg.multi_goal and cfg.goal_count > 1:
            offsets = np.concatenate([offsets, np.linspace(-lateral_max_m, lateral_max_m, cfg.goal_count)])
        pts = np.column_stack([base + offsets[:, None] * normal, np.full(offsets.size, horizon_s)])
        ok = obstacles.points_free(pts)
        ok &= np.linalg.norm(pts[:, :2] - start_xy, axis=1) <= self.limits.v_max_mps * horizon_s
        n_proj = 1 + 2 * steps.size
        proj = np.flatnonzero(ok[:n_proj])
        if proj.size == 0:
            return None, None
        chosen = [proj[0]]
        if cfg.multi_goal:
            chosen += [k for k in range(n_proj, offsets.size)
                       if ok[k] and abs(offsets[k] - offsets[proj[0]]) > 1e-6]
        chosen = np.asarray(chosen)
        costs = np.abs(offsets[chosen])
        order = np.argsort(costs, kind="stable")
        return pts[chosen[order]], costs[order]

    def _reintroduce(self, elapsed_s: float, horizon_s: float) -> list[tuple[np.ndarray, int]]:
        """ReintroduceSample: the previous nodes at (x, y, t - elapsed), guards first; a node whose
        time reaches (nearly) zero is resampled halfway along the trajectory it lay on (dropped if
        it lay on none); nodes at or beyond the horizon are dropped."""
        out = []
        for kind in (GUARD, CONNECTOR):
            for node in self._previous_nodes:
                if node.kind != kind:
                    continue
                t_new = node.xyt[2] - elapsed_s
                xyt = np.array([node.xyt[0], node.xyt[1], t_new])
                if t_new < self.config.resample_min_time_s:
                    if node.trajectory is None:
                        continue
                    traj = node.trajectory.copy()
                    traj[:, 2] -= elapsed_s
                    t_half = 0.5 * (max(traj[0, 2], 0.0) + traj[-1, 2])
                    if t_half < self.config.resample_min_time_s:
                        continue
                    s = (t_half - traj[0, 2]) / (traj[-1, 2] - traj[0, 2])
                    xyt = sample_path(traj, np.array([s]))[0]
                if xyt[2] >= horizon_s - self.config.dt_s:
                    continue
                out.append((xyt, node.segment_id))
        return out

    # --------------------------------------------------------------------- step
    def step(self, state: RobotState, predictions: PedestrianPredictions | None, path: ReferencePath,
             now_s: float, debug: bool | None = None) -> GuidanceResult:
        """One guidance iteration at time now_s [s] (the caller's clock)."""
        cfg = self.config
        want_debug = cfg.debug if debug is None else debug
        ms: dict[str, float] = {}
        tic = time.perf_counter()
        k_out = cfg.horizon_steps
        horizon_full_s = cfg.horizon_s
        obstacles = StateTimeObstacles.from_predictions(predictions, now_s, cfg.dt_s, k_out, self.radius_m,
                                                        self._static_obstacles(path),
                                                        self.static_clearance_m,
                                                        cfg.clearance_growth_mps, cfg.clearance_growth_max_m)
        polyline = self._path(path)
        v_ref = path.v_ref_mps if path.v_ref_mps > 0 else self.world.v_ref_mps
        lateral_max = max(0.5 * path.road_width_m - self.world.robot.radius_m, 0.0)
        v0 = state.v_mps * np.array([np.cos(state.heading_rad), np.sin(state.heading_rad)])
        # the state was measured at its stamp: move it to now at its velocity (a state older than
        # the horizon is taken as it is rather than extrapolated far)
        age = now_s - state.stamp_s
        lead = v0 * age if 0.0 < age < horizon_full_s else np.zeros(2)
        start = np.array([state.x_m + lead[0], state.y_m + lead[1], 0.0])
        elapsed = 0.0 if self._previous_now_s is None else max(now_s - self._previous_now_s, 0.0)
        ms["obstacles"] = _lap(tic)

        graph: PrmGraph | None = None
        paths: list[GeometricPath] = []
        goals = goal_costs = None
        horizon = horizon_full_s
        attempts = 0
        ms["goal"] = ms["prm"] = ms["search"] = 0.0
        # adaptive_horizon: begin one reduction level above the previous iteration's, so that in a
        # crowd that blocks the full horizon for many iterations each one does not first fail at
        # every longer horizon again (the horizon grows back one level per iteration)
        first_level = max(self._previous_level - 1, 0) if cfg.adaptive_horizon else 0
        level = first_level
        for level in range(first_level, cfg.horizon_reductions + 1):
            attempt = level
            attempts += 1
            steps = max(int(round(cfg.horizon_steps * cfg.horizon_reduction_factor ** attempt)), 2)
            horizon = steps * cfg.dt_s
            t = time.perf_counter()
            goals, goal_costs = self._goals(polyline, start[:2], horizon, v_ref, lateral_max, obstacles)
            ms["goal"] += _lap(t)
            if goals is None:
                continue
            t = time.perf_counter()
            reintro = self._reintroduce(elapsed, horizon) if cfg.propagation else []
            samples = new_samples(self._rng, cfg.max_samples, mode=cfg.sampling, start_xyt=start,
                                  speed_mps=state.v_mps, goals_xyt=goals, horizon_s=horizon,
                                  path=polyline, lateral_max_m=lateral_max, lim=self.limits,
                                  obstacles=obstacles, arc_half_angle_rad=cfg.arc_half_angle_rad,
                                  time_margin_s=cfg.sample_time_margin_s, oversampling=cfg.oversampling)
            settings = replace(self.settings, length_time_scale_mps=(
                v_ref if cfg.replace_length == "state_time" else 0.0),
                start_accel_min_time_s=horizon / (cfg.smoothing.control_points - 1))
            graph = build_graph(obstacles, start, goals, goal_costs, v0, reintro, samples,
                                self.comparator, self.limits, settings, self._new_segment_id,
                                self._selected_segment_ids()
                                if cfg.propagation and cfg.reidentify_by_topology else frozenset())
            ms["prm"] += _lap(t)
            t = time.perf_counter()
            paths = search_paths(graph, self.comparator, obstacles, cfg.max_trajectories,
                                 cfg.max_search_paths)
            ms["search"] += _lap(t)
            if paths:
                break
        self._previous_level = level if paths else 0

        # ---- step 1 and 2 of the spline optimisation
        t = time.perf_counter()
        p = cfg.smoothing.control_points
        knots = np.linspace(0.0, horizon, p)
        out_times = np.arange(k_out + 1) * cfg.dt_s
        control_initial = np.zeros((0, p, 2))
        control = np.zeros((0, p, 2))
        pos = vel = np.zeros((0, k_out + 1, 2))
        if paths:
            obst_knots = obstacles.positions_at(knots) if obstacles.count else np.zeros((0, p, 2))
            problems = []
            for gp in paths:
                qbar = geometric_points(gp.xyt, knots)
                qbar[0] = start[:2]
                problems.append(PointsProblem(qbar, velocity_points(qbar, knots[1], v_ref), obst_knots,
                                              self.radius_m, cfg.smoothing))
            control_initial = np.stack([pr.qbar for pr in problems])
            control = solve_points_batch(problems)
            pos, vel, _ = self._sampler(knots, out_times).sample(control, v0)
            if cfg.beyond_horizon == "along_path":
                pos, vel = along_path_beyond(pos, vel, out_times, horizon, polyline, lateral_max)
        ms["smoothing"] = _lap(t)

        # ---- IDs (propagation) and selection
        t = time.perf_counter()
        ids = np.zeros(len(paths), dtype=np.int64)
        known = [self._trajectory_ids.get(gp.segment_ids) if cfg.propagation else None for gp in paths]
        if cfg.propagation and cfg.reidentify_by_topology:
            known = self._reidentify(paths, known, elapsed, obstacles)
        new_map: dict[frozenset, int] = {}
        for i, gp in enumerate(paths):
            ids[i] = known[i] if known[i] is not None else self._new_trajectory_id()
            new_map[gp.segment_ids] = int(ids[i])
        costs = np.zeros(len(paths))
        selected = -1
        if paths:
            sel_times = np.linspace(0.0, horizon, cfg.selection.samples)
            sp, sv, sa = self._sampler(knots, sel_times).sample(control, v0)
            goal_cost = goal_costs[[gp.goal_index for gp in paths]] if cfg.multi_goal else None
            previous = self._previous_selected_id if cfg.propagation else -1
            costs = selection_costs(sp, sv, sa, v_ref, ids, previous, cfg.selection, goal_cost)
            selected = int(np.argmin(costs))
            self._previous_selected_id = int(ids[selected])
        if paths or not cfg.propagation:
            self._trajectory_ids = new_map
            self._previous_paths = [(int(i), gp.xyt) for i, gp in zip(ids, paths)]
        self._remember(graph, paths, selected)
        self._previous_now_s = now_s
        ms["selection"] = _lap(t)
        ms["total"] = _lap(tic)

        pred_stamp_s = -1.0
        if predictions is not None and math.isfinite(predictions.stamp_s):
            pred_stamp_s = float(predictions.stamp_s)
        msg = GuidanceTrajectories(stamp_s=float(now_s), dt_s=cfg.dt_s, selected=selected, ids=ids,
                                   costs=costs, positions_m=np.ascontiguousarray(pos),
                                   velocities_mps=np.ascontiguousarray(vel),
                                   predictions_stamp_s=pred_stamp_s)
        stats = {
            "guards": graph.guard_count if graph else 0,
            "connectors": graph.connector_count if graph else 0,
            "samples": graph.samples_tried if graph else 0,
            "reintroduced": graph.reintroduced if graph else 0,
            "rejected_dynamics": graph.rejected_dynamics if graph else 0,
            "trajectories": len(paths),
            "attempts": attempts,
            "horizon_s": horizon,
            **{f"ms_{k}": v for k, v in ms.items()},
        }
        dbg = None
        if want_debug:
            dbg = self._debug(graph, paths, obstacles, start, goals, knots, control_initial, control,
                              out_times, pos, ids, costs, selected, now_s)
        return GuidanceResult(msg, dbg, stats)

    def _selected_segment_ids(self) -> frozenset:
        for segments, tid in self._trajectory_ids.items():
            if tid == self._previous_selected_id:
                return segments
        return frozenset()

    def _reidentify(self, paths: list[GeometricPath], known: list, elapsed_s: float,
                    obstacles: StateTimeObstacles) -> list:
        """Beyond the paper: a path whose segment set maps to no previous trajectory takes the ID
        of a previous trajectory it is UVD-equivalent to (not taken by another path), the
        previously selected one first. Equivalence is taken against the pedestrians' bodies,
        over the common time span, the previous path shifted by the elapsed time (t - elapsed)
        and clipped at t = 0.

        Why: segment IDs alone lose a trajectory whenever one of its connectors is dropped or a
        goal of the row changes (the connector to the goal is then another one), which happens
        most while passing close to a pedestrian, and exactly then a new ID costs the selected
        trajectory its consistency bonus: in the head-on encounter with the goal row the selected
        trajectory switched IDs without this and keeps its ID with it (services/guidance/README.md)."""
        missing = [i for i, k in enumerate(known) if k is None]
        if not self._previous_paths or (not missing and self._previous_selected_id in known):
            return known
        taken = {k for k in known if k is not None}
        previous = sorted(self._previous_paths, key=lambda p: p[0] != self._previous_selected_id)
        shifted = []
        for tid, xyt in previous:
            if tid in taken:
                continue
            prev = xyt.copy()
            prev[:, 2] -= elapsed_s
            if prev[-1, 2] <= self.config.dt_s:
                continue
            shifted.append((tid, prev))
        if not shifted:
            return known
        # the same way past the pedestrians when no pedestrian's body (r_obs, without the robot's
        # radius) lies between the two: paths that both graze an inflated disc otherwise read as
        # distinct where a chord between them cuts the disc's rim
        bodies = StateTimeObstacles(obstacles.positions_m, obstacles.dt_s, self.world.pedestrian_radius_m,
                                    obstacles.static, 0.0)

        def same(cur: np.ndarray, prev: np.ndarray) -> bool:
            t_end = min(cur[-1, 2], prev[-1, 2])
            return self.comparator.equivalent(_clip_path(cur, t_end), _clip_path(prev, t_end), bodies)

        out = list(known)
        for i in missing:
            for slot, (tid, prev) in enumerate(shifted):
                if same(paths[i].xyt, prev):
                    out[i] = tid
                    del shifted[slot]
                    break
        # the selected trajectory lost: a path equivalent to it carries on its ID, even one that
        # had an ID of its own (two same-way alternatives merge when the selected one vanishes)
        if shifted and shifted[0][0] == self._previous_selected_id:
            for i, gp in enumerate(paths):
                if same(gp.xyt, shifted[0][1]):
                    out[i] = self._previous_selected_id
                    break
        return out

    def _remember(self, graph: PrmGraph | None, paths: list[GeometricPath], selected: int) -> None:
        """Keep the graph's guards and connectors (not start and goal) for ReintroduceSample."""
        if not self.config.propagation or graph is None:
            self._previous_nodes = []
            return
        on_path: dict[int, np.ndarray] = {}
        order = ([paths[selected]] if selected >= 0 else []) + list(paths)
        for gp in order:
            for k in gp.nodes:
                on_path.setdefault(k, gp.xyt)
        nodes = []
        for k, n in enumerate(graph.nodes):
            if k in (START, GOAL):
                continue
            traj = on_path.get(k)
            if traj is None and n.kind == CONNECTOR:
                traj = graph.connector_path(k)
            nodes.append(_PrevNode(n.xyt.copy(), n.segment_id, n.kind, traj))
        self._previous_nodes = nodes

    def _debug(self, graph, paths, obstacles, start, goals, knots, control_initial, control,
               out_times, pos, ids, costs, selected, now_s) -> dict:
        """Plain arrays for plotting (services.guidance.plotting); times relative to now_s."""
        nodes = graph.nodes if graph else []
        kinds = []
        for k, n in enumerate(nodes):
            kinds.append("start" if k == START else "goal" if k == GOAL else n.kind)
        edges = [graph.connector_path(k) for k, n in enumerate(nodes) if n.kind == CONNECTOR] if graph else []
        return {
            "now_s": float(now_s),
            "start_xyt": start.copy(),
            "goals_xyt": np.zeros((0, 3)) if goals is None else np.asarray(goals),
            "nodes_xyt": np.array([n.xyt for n in nodes]).reshape(-1, 3),
            "node_kind": np.array(kinds, dtype="U9"),          # start, goal, guard, connector
            "segment_ids": np.array([n.segment_id for n in nodes], dtype=np.int64),
            "edges_xyt": np.array(edges).reshape(-1, 3, 3),
            "geometric_paths": [gp.xyt.copy() for gp in paths],
            "control_times_s": knots.copy(),
            "control_points_initial": control_initial.copy(),
            "control_points": control.copy(),
            "times_s": out_times.copy(),
            "spline_positions": pos.copy(),
            "ids": ids.copy(),
            "costs": costs.copy(),
            "selected": int(selected),
            "obstacle_positions": obstacles.positions_m.copy(),
            "obstacle_times_s": np.arange(obstacles.steps + 1) * obstacles.dt_s,
            "obstacle_radius_m": float(self.world.pedestrian_radius_m),
            "robot_radius_m": float(self.world.robot.radius_m),
        }


def _clip_path(xyt: np.ndarray, t_end_s: float) -> np.ndarray:
    """The piecewise-linear state-time path (m, 3) restricted to t in [0, t_end] [s]."""
    t = xyt[:, 2]
    inner = t[(t > 0.0) & (t < t_end_s)]
    times = np.concatenate([[0.0], inner, [t_end_s]])
    return np.column_stack([np.interp(times, t, xyt[:, 0]), np.interp(times, t, xyt[:, 1]), times])


def _lap(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def along_path_beyond(pos_m: np.ndarray, vel_mps: np.ndarray, times_s: np.ndarray, horizon_s: float,
                      path: Polyline, lateral_max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories (M, K, 2) beyond the planned horizon (a shortened one: `horizon_reductions`)
    continued along the reference path: from the last sample within the horizon, at its speed
    [m/s], at its lateral offset from the path clamped to +-lateral_max_m. Why: the spline's own
    continuation is a straight line at its end velocity, which after a lane change led through
    the corridor's wall (docs/worlds.md)."""
    beyond = np.nonzero(times_s > horizon_s + 1e-9)[0]
    if beyond.size == 0 or beyond[0] == 0:
        return pos_m, vel_mps
    k_end = beyond[0] - 1
    pos, vel = pos_m.copy(), vel_mps.copy()
    dt_beyond = times_s[beyond] - times_s[k_end]
    for m in range(pos.shape[0]):
        s_end = path.project(pos[m, k_end])
        tangent = path.tangent(s_end)
        normal = np.array([-tangent[1], tangent[0]])
        offset = float(np.clip(np.dot(pos[m, k_end] - path.point(s_end), normal),
                               -lateral_max_m, lateral_max_m))
        speed = float(np.linalg.norm(vel[m, k_end]))
        s = s_end + speed * dt_beyond
        tangents = path.tangent(s)
        normals = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
        pos[m, beyond] = path.point(s) + offset * normals
        vel[m, beyond] = speed * tangents
    return pos, vel
