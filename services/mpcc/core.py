"""The MPCC planner core (paper Sec. IV): one `step` per control update, no transport inside.

`Mpcc(config, world).step(state, predictions, path, guidance, now_s) -> MpccResult`

- LMPCC (no usable guidance): contouring + lag to the reference path (w_c = 0.01), velocity
  tracking to the path's preferred speed.
- Guidance-MPCC (the last guidance with a selected trajectory, not older than
  `guidance_max_age_s`; an empty guidance message does not replace it): contouring to the selected
  guidance trajectory (w_c = 0.5), velocity tracking to the guidance speed at t = now + k h; the
  solver is initialised from the guidance trajectory the first time it is used and whenever the
  selected guidance ID changes (otherwise from the shifted previous solution, which already lies
  in the same homotopy class and is a better linearisation point).
- Collision constraints (paper Eq. 4): A = (o_k - pbar_k)/||o_k - pbar_k||,
  b = A^T (o_k - A (r + r_obs)), A^T p_k <= b with pbar_k the shifted previous plan; the nearest
  `max_pedestrians` pedestrians by predicted distance; unused slots are dummies (A = 0).
- Road: n_k^T p_k within +-(road_width/2 - r) of the reference path, linearised at pbar_k.
- Static obstacles (the path's, common.world): per stage, for the `static_obstacle_slots` nearest
  to pbar_k, the half-space through the nearest boundary point q with the outward normal n,
  n^T p_k >= n^T q + r + static_margin_m (a convex obstacle lies entirely on the other side);
  unused slots are dummies. Solved in a second problem built with these rows the first time a
  path has obstacles, so that a world without them solves exactly the problem it did before.
- Safety: a failed solve, a non-finite or infeasible plan (one whose roll-out brings the robot's
  disc onto a predicted pedestrian's or a static obstacle's) is never sent; the robot brakes
  along the last feasible plan (curvature kept, deceleration `robot.brake_accel_mps2`, steered
  off a static obstacle it would touch; braking.py).
  Predictions older than `predictions_max_age_s`, lost after having been present, or never
  received (with `predictions_required`, the default: a predictor or detector not up yet is not
  an empty road) cap the speed at `unknown_speed_mps`. A predictions message with no pedestrians from a live
  predictor is an empty road.
- No driving back down the path: a plan ending more than `backward_limit_m` behind its start
  along the reference path brakes (braking:backwards); at rest and facing more than
  `turn_to_path_rad` away from the path's direction, the robot turns in place towards it before
  planning (braking:turning), unless a pedestrian is near enough for braking's turn away from
  it; either gives way to the plan when its braking motion would bring a pedestrian onto the
  robot.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import (GuidanceTrajectories, MpccPlan, PedestrianPredictions, ReferencePath,
                             RobotState, VelocityCommand)
from common.world import DiscObstacle, Obstacle, clearance_m, nearest, parse_obstacles
from services.mpcc.braking import Braking, LastPlan
from services.mpcc.config import MpccConfig
from services.mpcc.model import NX, PathWindow, Rollout, project_points
from services.mpcc.solver import OcpProblem, make_solver

_ABSURD = 1e4  # a warm-start value beyond this (m, rad, m/s) is garbage: re-initialise
REST_SPEED_MPS = 0.05  # at or below this speed the robot counts as at rest (a measured speed is noisy)


@dataclass
class MpccResult:
    """One update: the command to send, the plan (sent on mpcc/plan), the outcome."""

    command: VelocityCommand
    plan: MpccPlan
    status: str                 # 'ok', 'escape', or 'braking:<reason>'
    method: str                 # 'guidance' | 'lmpcc'
    compute_ms: float           # whole update: parameters, solve, checks
    extra: dict = field(default_factory=dict)   # diagnostics: solve_ms, iterations, ages, ...


@dataclass
class _Motion:
    """What one update sends: plan states (N+1, 5), inputs (N, 2) [m/s^2, rad/s], the command's
    acceleration [m/s^2], and the outcome."""

    status: str
    method: str
    guidance_id: int
    states: np.ndarray
    inputs: np.ndarray
    accel_mps2: float
    solve_ms: float = 0.0


@dataclass
class _Brake:
    """No plan to send: brake for `reason` from x0 (None: no usable state) among `peds`."""

    reason: str
    method: str
    guidance_id: int
    x0: np.ndarray | None
    peds: np.ndarray | None = None
    heading_rad: float | None = None    # at rest, turn towards it (braking.py)


def drives_back(reference: Polyline, states: np.ndarray, limit_m: float) -> bool:
    """Whether the plan (states (N+1, >=2)) ends more than `limit_m` [m] behind where it starts,
    measured along the reference path (arc length of the projections)."""
    start, end = reference.project(states[0, :2]), reference.project(states[-1, :2])
    return bool(end - start < -limit_m)


def path_heading_rad(reference: Polyline, xy_m: np.ndarray) -> float:
    """The reference path's direction [rad] at the projection of xy_m."""
    t = reference.tangent(reference.project(np.asarray(xy_m, float)))
    return math.atan2(float(t[1]), float(t[0]))


def _measured(state: RobotState) -> np.ndarray:
    """The robot's state [p_x, p_y, psi, v, s] with progress s = 0."""
    return np.array([state.x_m, state.y_m, state.heading_rad, state.v_mps, 0.0], float)


class Mpcc:
    """Model predictive contouring control of the unicycle among predicted pedestrians."""

    def __init__(self, config: MpccConfig, world: WorldConfig):
        self.config = config
        self.world = world
        self.robot = world.robot
        self.h = config.dt_s
        self.N = config.horizon_steps
        self.problem = OcpProblem(config, self.h)
        self.layout = self.problem.L
        self.solver = make_solver(self.problem, config)
        self._static_solver: tuple | None = None    # (problem, solver) with static half-spaces
        self._static_key: list | None = None
        self._static: tuple[Obstacle, ...] = ()
        self._roll = Rollout(self.N, self.h)
        self._braking = Braking(config, world, self._roll)
        self._ref_cache: tuple | None = None
        self.reset()

    # ------------------------------------------------------------------ state of a run
    def reset(self) -> None:
        """Forget everything of the previous run (warm start, last plan, guidance, predictions)."""
        self._warm: np.ndarray | None = None     # previous solution w (solver layout)
        self._warm_stamp: float | None = None
        self._last_plan: LastPlan | None = None
        self._guidance_id: int | None = None
        self._last_guidance: GuidanceTrajectories | None = None   # last one with a selection
        self._last_predictions: PedestrianPredictions | None = None
        self._seq = 0

    def set_warm_start(self, states: np.ndarray, inputs: np.ndarray, stamp_s: float) -> None:
        """Impose a warm start (states (N+1, 5), inputs (N, 2 or 4)): for tests and tools.
        Garbage (NaN, huge values) is accepted here and handled by `step`."""
        self._warm = self.layout.join(np.asarray(states, float), np.asarray(inputs, float))
        self._warm_stamp = float(stamp_s)

    # ------------------------------------------------------------------ the update
    def step(self, state: RobotState, predictions: PedestrianPredictions | None, path: ReferencePath,
             guidance: GuidanceTrajectories | None, now_s: float) -> MpccResult:
        """One update at time now_s [s]: the command (first step of the plan, or braking), the plan
        and the outcome. Never raises: an unexpected error brakes with status braking:internal-error."""
        t0 = time.perf_counter()
        extra: dict = {}
        try:
            result = self._step(state, predictions, path, guidance, now_s, extra)
        except Exception as exc:  # noqa: BLE001 - the control loop must always get a command
            self._warm = None
            extra = {"error": f"{type(exc).__name__}: {exc}"[:200]}
            result = self._send(self._brake(_Brake("internal-error", "lmpcc", -1, _measured(state)), now_s),
                                now_s)
        result = self._finish(result, t0, extra)
        if predictions is not None and math.isfinite(predictions.stamp_s):
            result.plan = dataclasses.replace(result.plan,
                                              predictions_stamp_s=float(predictions.stamp_s))
        if self._last_guidance is not None:   # the guidance whose age chose the method
            result.plan = dataclasses.replace(result.plan,
                                              guidance_stamp_s=float(self._last_guidance.stamp_s))
        return result

    def _step(self, state, predictions, path, guidance, now_s, extra: dict) -> MpccResult:
        """The plan, or the braking plan when there is none to send: the one exit of an update."""
        motion = self._plan(state, predictions, path, guidance, now_s, extra)
        if isinstance(motion, _Brake):
            motion = self._brake(motion, now_s)
        return self._send(motion, now_s)

    def _plan(self, state, predictions, path, guidance, now_s, extra: dict) -> _Motion | _Brake:
        """Solve and check one plan (diagnostics into `extra`); _Brake when it cannot be sent."""
        c, N, h = self.config, self.N, self.h
        try:
            ref = self._reference(path)
        except ValueError:   # fewer than two distinct waypoints: nothing to follow
            return _Brake("bad-path", "lmpcc", -1, _measured(state))
        # ---------------- method: guidance if usable
        method, g_path, g_speed, g_id = "lmpcc", None, None, -1
        g_age = -1.0
        # an iteration that found no trajectory (count 0) does not end the guidance: the last
        # selected trajectory is followed until it is older than guidance_max_age_s (the paper's
        # rule). Why: in a crowd the planner finds none for one or two iterations while passing
        # close to a pedestrian, and switching to the reference path there turned the robot back
        # towards the pedestrians (services/mpcc/README.md).
        if guidance is not None and 0 <= guidance.selected < guidance.count:
            self._last_guidance = guidance
        guidance = self._last_guidance
        if guidance is not None:
            g_age = float(now_s - guidance.stamp_s)
            usable = (0 <= guidance.selected < guidance.count and g_age <= c.guidance_max_age_s
                      and g_age >= -1.0)
            if usable:
                g_path, g_speed = self._guidance_path(guidance, now_s)
                if g_path is not None:
                    method = "guidance"
                    g_id = int(guidance.ids[guidance.selected])
        extra["guidance_age_s"] = g_age
        # ---------------- pedestrians
        peds, peds_margin, ped_r, unknown, p_age = self._pedestrians(predictions, now_s)
        extra["predictions_age_s"] = p_age
        extra["peds_unknown"] = unknown
        x_meas = np.array([state.x_m, state.y_m, state.heading_rad, state.v_mps], float)
        if not np.all(np.isfinite(x_meas)):
            return _Brake("bad-state", method, g_id, None)
        # ---------------- at rest and facing away from the path: turn in place to it first. Why:
        # at rest the plan's cost does not change with the turn rate (the unicycle covers no
        # ground), so a solve from rest facing back along the path, or into the road's edge, keeps
        # the robot standing there. Not with a pedestrian to turn away from (braking.py: the plan
        # is to leave its path from there), nor when one is predicted onto the robot where it
        # stands (then the plan may dodge).
        heading_path = path_heading_rad(ref, x_meas[:2])
        static = self._static_obstacles(path)   # the path's, for the turn's check and the solve
        x_rest = np.append(x_meas, 0.0)
        if (x_meas[3] <= REST_SPEED_MPS
                and abs(math.remainder(x_meas[2] - heading_path, 2.0 * math.pi)) > c.turn_to_path_rad
                and self._braking.escape_heading(x_rest, 0.0, peds) is None):
            turn = self._safe_brake(_Brake("turning", method, g_id, x_rest, peds, heading_path),
                                    now_s, ped_r)
            if turn is not None:
                return turn
        # ---------------- contouring path and the robot's progress on it
        cpath = g_path if method == "guidance" else ref
        s0 = float(cpath.project(x_meas[:2]))
        # ---------------- warm start
        new_id = method == "guidance" and g_id != self._guidance_id
        w0, init = self._initial_guess(x_meas, s0, now_s, cpath, method, guidance if new_id else None,
                                       g_speed, path.v_ref_mps)
        self._guidance_id = g_id if method == "guidance" else None
        extra["init"] = init
        states0, _ = self.layout.split(w0)
        x0 = states0[0].copy()
        # ---------------- parameters
        wts = c.weights
        win = PathWindow(cpath, s0, c.spline.segments, c.spline.segment_length_m, c.spline.back_m)
        times = now_s + h * np.arange(N + 1)
        if method == "guidance":
            v_ref = g_speed(times)
        else:
            v_ref = np.full(N + 1, float(path.v_ref_mps))
        v_cap = self.robot.v_max_mps
        if unknown:
            v_cap = min(v_cap, c.unknown_speed_mps)
            v_ref = np.minimum(v_ref, c.unknown_speed_mps)
        pbar = states0[1:, :2]                                     # shifted previous plan, k = 1..N
        _, foot, tang = project_points(ref, pbar)
        nrm = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
        half = 0.5 * float(path.road_width_m) - self.robot.radius_m
        centre = np.einsum("kd,kd->k", nrm, foot)
        ped_a, ped_b, used = self._collision_params(peds, peds_margin, ped_r, pbar, x0)
        extra["n_peds"] = int(used)
        problem, solver, static_a, static_b = self.problem, self.solver, None, None
        if static and c.static_obstacle_slots > 0:
            problem, solver = self._with_static()
            static_a, static_b = self._static_params(static, pbar, x0, nrm)
        p = problem.L.pack(
            weights=[wts.contour_guidance if method == "guidance" else wts.contour,
                     wts.lag, wts.velocity, wts.acceleration, wts.angular_velocity],
            s_start_m=win.s_start_m, knots_p_m=win.knots_p, knots_t=win.knots_t, v_ref_mps=v_ref,
            road_n=nrm, road_lo_m=centre - half, road_hi_m=centre + half, ped_a=ped_a, ped_b=ped_b,
            static_a=static_a, static_b=static_b)
        kk = np.arange(N + 1)
        v0 = x0[3]
        v_lo = np.minimum(self.robot.v_min_mps, v0 + self.robot.accel_max_mps2 * h * kk)
        v_hi = np.maximum(v_cap, v0 + self.robot.accel_min_mps2 * h * kk)
        lbw, ubw = self.problem.bounds(x0, v_lo, v_hi, self.robot)
        # ---------------- solve
        out = solver.solve(w0, p, lbw, ubw)
        extra["solve_ms"] = out.solve_ms
        extra["iterations"] = out.iterations
        extra["solver_status"] = out.status
        if not out.ok:
            self._warm = None
            return _Brake(out.status, method, g_id, x0, peds)
        # ---------------- check: roll the inputs out through the model, test the clearance;
        # a refused plan gets up to `max_extra_iterations` more Gauss-Newton steps (the
        # linearisation error of one real-time iteration is what usually refuses it)
        check = self._check(out.w, x0, peds, ped_r)
        extra_it = 0
        while check[0] == "violates" and extra_it < c.max_extra_iterations:
            more = solver.solve(out.w, p, lbw, ubw)
            extra_it += 1
            extra["solve_ms"] += more.solve_ms
            if not more.ok:
                break
            out = more
            check = self._check(out.w, x0, peds, ped_r)
        extra["extra_iterations"] = extra_it
        status, plan_states, u, viol = check
        if viol is not None:
            extra["min_predicted_clearance_m"] = float(-np.max(viol))
        if status == "non-finite":
            self._warm = None
            return _Brake("non-finite", method, g_id, x0, peds)
        if status == "violates":
            # Infeasible plan: brake, unless braking violates the margin even more (a pedestrian
            # walking into the robot): then the plan that gets least close is the escape.
            brake = self._brake(_Brake("infeasible", method, g_id, x0, peds), now_s)
            b_viol = self._violation(brake.states, peds, ped_r)
            self._warm = out.w.copy()   # the iterate is the best linearisation point for the next update
            self._warm_stamp = now_s
            if b_viol is None or np.max(viol[1:]) >= np.max(b_viol[1:]) - c.collision_tolerance_m:
                return brake
            status = "escape"
        if status == "ok" and drives_back(ref, plan_states, c.backward_limit_m):
            # the unicycle cannot reverse: a plan that drives back along the path comes from a
            # robot turned away from it (swerving round pedestrians), and the velocity term
            # rewards speed in any direction, so every later plan would go on backwards
            # (docs/faults.md). Brake and, at rest, turn to the path's direction, unless braking
            # runs into a pedestrian (then the plan is the way out).
            back = self._safe_brake(_Brake("backwards", method, g_id, x0, peds, heading_path),
                                    now_s, ped_r)
            if back is not None:
                return back
        if out.status == "qp-max-iter":
            extra["qp_note"] = "qp-max-iter"
        if c.planner == "tmpc":   # T-MPC compares the solves' objectives (services/mpcc/tmpc.py)
            extra["objective"] = float(self.problem.cost(out.w, p))
        self._warm = out.w.copy()
        self._warm_stamp = now_s
        self._last_plan = LastPlan(now_s, plan_states, u)
        return _Motion(status, method, g_id, plan_states, u, float(u[0, 0]), out.solve_ms)

    def _safe_brake(self, stop: _Brake, now_s: float, ped_r: float) -> _Motion | None:
        """The braking motion for `stop` if it keeps clear of the predicted pedestrians and the
        static obstacles (the plan check's margin), else None. The warm start is dropped with
        it: it lies in the way the robot is not to go, so the next solve starts along the path."""
        brake = self._brake(stop, now_s)
        viol = self._violation(brake.states, stop.peds, ped_r)
        if viol is not None and np.max(viol[1:]) > self.config.collision_tolerance_m:
            return None
        self._warm = None
        return brake

    def _brake(self, stop: _Brake, now_s: float) -> _Motion:
        """The braking motion along the last sent plan (braking.py), status braking:<reason>."""
        b = self._braking.plan(stop.x0, now_s, self._last_plan, stop.peds, self._static,
                               stop.heading_rad)
        return _Motion(f"braking:{stop.reason}", stop.method, stop.guidance_id, b.states, b.inputs,
                       b.accel_mps2)

    def _send(self, motion: _Motion, now_s: float) -> MpccResult:
        """The command (the motion's first step, next sequence number) and the plan message."""
        self._seq += 1
        cmd = VelocityCommand(stamp_s=now_s, v_mps=float(motion.states[1, 3]),
                              omega_radps=float(motion.inputs[0, 1]), accel_mps2=motion.accel_mps2,
                              valid_for_s=self.config.command_valid_for_s, seq=self._seq,
                              status=motion.status)
        plan = MpccPlan(stamp_s=now_s, dt_s=self.h, method=motion.method, status=motion.status,
                        states=motion.states, inputs=motion.inputs, guidance_id=motion.guidance_id,
                        solve_ms=motion.solve_ms)
        return MpccResult(cmd, plan, motion.status, motion.method, 0.0)

    # ------------------------------------------------------------------ helpers
    def _violation(self, states: np.ndarray, peds, ped_r: float):
        """Per stage k (N+1,): the deepest intrusion [m], max_j (r + r_obs - ||p_k - o_jk||) over
        the pedestrians and r - (signed distance of p_k) over this update's static obstacles
        (`self._static`, the path's), or None with neither."""
        viol = None
        if peds is not None and peds.shape[0] > 0:
            d_need = self.robot.radius_m + ped_r
            dist = np.linalg.norm(states[None, :, :2] - peds, axis=2)
            viol = np.max(d_need - dist, axis=0)
        if self._static:
            into = -clearance_m(self._static, states[:, :2], self.robot.radius_m)
            viol = into if viol is None else np.maximum(viol, into)
        return viol

    def _check(self, w: np.ndarray, x0: np.ndarray, peds, ped_r: float):
        """('ok' | 'violates' | 'non-finite', plan states (N+1, 5), inputs (N, 2), violation)."""
        r, tol = self.robot, self.config.collision_tolerance_m
        if not (np.all(np.isfinite(w)) and np.all(np.abs(w) < _ABSURD)):
            return "non-finite", None, None, None
        _, inputs = self.layout.split(w)
        u = np.column_stack([np.clip(inputs[:, 0], r.accel_min_mps2, r.accel_max_mps2),
                             np.clip(inputs[:, 1], -r.omega_max_radps, r.omega_max_radps)])
        states = self._roll(x0, u)
        if not np.all(np.isfinite(states)):
            return "non-finite", None, None, None
        viol = self._violation(states, peds, ped_r)
        if viol is None or np.max(viol[1:]) <= tol:
            return "ok", states, u, viol
        # already inside the margin now: a plan that does not get worse and leaves it by the end
        # of the horizon is an escape, not a violation
        if viol[0] > tol and np.all(viol[1:] <= viol[0] + tol) and viol[-1] <= tol:
            return "escape", states, u, viol
        return "violates", states, u, viol

    def _finish(self, result: MpccResult, t0: float, extra: dict) -> MpccResult:
        result.compute_ms = (time.perf_counter() - t0) * 1e3
        result.extra = {**extra, "method": result.method, "status": result.status,
                        "compute_ms": result.compute_ms}
        return result

    def _reference(self, path: ReferencePath) -> Polyline:
        key = (id(path), path.stamp_s, path.waypoints_m.shape)
        if self._ref_cache is None or self._ref_cache[0] != key:
            self._ref_cache = (key, Polyline(path.waypoints_m))
        return self._ref_cache[1]

    def _guidance_path(self, g: GuidanceTrajectories, now_s: float):
        """The selected guidance trajectory from now on as a polyline, and its speed [m/s] vs time [s]."""
        pos = g.positions_m[g.selected]
        vel = g.velocities_mps[g.selected]
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))) or pos.shape[0] < 2:
            return None, None
        t = g.stamp_s + g.dt_s * np.arange(pos.shape[0])
        j0 = int(np.clip(math.floor((now_s - g.stamp_s) / g.dt_s), 0, pos.shape[0] - 2))
        try:
            poly = Polyline(pos[j0:])
        except ValueError:
            return None, None     # a standing guidance: no path to contour
        if poly.length_m < 0.05:
            return None, None
        speed = np.linalg.norm(vel, axis=1)

        def speed_at(times):
            return np.interp(times, t, speed)   # held at the ends

        return poly, speed_at

    def _pedestrians(self, pred: PedestrianPredictions | None, now_s: float):
        """Predicted positions (n, N+1, 2) at now + k h, their uncertainty margins (n, N+1) [m],
        radius, unknown flag, age.

        The margin is `uncertainty_sigmas` standard deviations of the prediction along its most
        uncertain axis (capped at `uncertainty_margin_max_m`): with noisy detections the Kalman
        predictor's predictions are off by more than the bare safety margin, which let the robot
        overlap pedestrians that exact predictions kept clear of (services/mpcc/README.md).
        """
        c = self.config
        if pred is not None:
            self._last_predictions = pred
        pred = self._last_predictions
        if pred is None:   # never received: unknown unless the caller has no predictor at all
            return None, None, self.world.pedestrian_radius_m, c.predictions_required, -1.0
        age = float(now_s - pred.stamp_s)
        unknown = age > c.predictions_max_age_s
        radius = float(pred.radius_m) if math.isfinite(pred.radius_m) else self.world.pedestrian_radius_m
        if age > c.predictions_forget_age_s or pred.count == 0:
            return None, None, radius, unknown, age
        times = now_s + self.h * np.arange(self.N + 1)
        pos = pred.positions_at(times)
        margin = np.minimum(c.uncertainty_sigmas * pred.position_std_at(times), c.uncertainty_margin_max_m)
        margin = margin + self.growth_margin_m()[None, :]
        ok = np.all(np.isfinite(pos.reshape(pos.shape[0], -1)), axis=1) & np.all(np.isfinite(margin), axis=1)
        return pos[ok], margin[ok], radius, unknown, age

    def growth_margin_m(self) -> np.ndarray:
        """The horizon-growing margin [m] per stage k = 0..N: min(margin_growth_mps * k h,
        margin_growth_max_m). Why: a pedestrian who reacts to the robot (slows, steps aside)
        leaves the constant-velocity prediction by an error that grows with the lead time, well
        beyond the Kalman covariance of a constant-velocity track (docs/worlds.md)."""
        c = self.config
        return np.minimum(c.margin_growth_mps * self.h * np.arange(self.N + 1), c.margin_growth_max_m)

    def _static_obstacles(self, path: ReferencePath) -> tuple[Obstacle, ...]:
        """The path's static obstacles, parsed once per distinct list."""
        raw = getattr(path, "obstacles", None) or []
        if raw != self._static_key:
            self._static = parse_obstacles(raw)
            self._static_key = list(raw)
        return self._static

    def prepare_static(self) -> None:
        """Build the problem with static half-space rows now (a service does at start, so that
        the first path with obstacles does not stall an update by the build)."""
        if self.config.static_obstacle_slots > 0:
            self._with_static()

    def _with_static(self) -> tuple:
        """The problem and solver with static half-space rows, built on first use."""
        if self._static_solver is None:
            pb = OcpProblem(self.config, self.h, self.config.static_obstacle_slots)
            self._static_solver = (pb, make_solver(pb, self.config))
        return self._static_solver

    def _static_params(self, static: tuple[Obstacle, ...], pbar: np.ndarray, x0: np.ndarray,
                       road_n: np.ndarray):
        """S (N, slots, 2) and c (N, slots) of the half-spaces S^T p_k <= c at the stages' pbar_k
        for the nearest static obstacles: S = -n, c = -(n^T q + r + static_margin_m), with q the
        nearest boundary point and n the outward normal there (from q towards pbar_k). Unused
        slots: S = 0, c = 1.

        A pbar_k inside an obstacle (a warm start through it) takes the sideways half-space
        instead: n = the road's normal at pbar_k (`road_n`), towards the side of the obstacle's
        centre that pbar_k is on (left on a tie), q the obstacle's extreme point along n. Why: the
        nearest-point normals of the stages inside point backwards for some and forwards for
        others, and no plan meets both, so the slack let a plan run straight through a box
        across the road; the sideways half-spaces agree and lead round it."""
        N, slots = self.N, self.config.static_obstacle_slots
        a = np.zeros((N, slots, 2))
        b = np.ones((N, slots))
        near, dist = nearest(static, pbar)                         # (N, m, 2), (N, m)
        used = min(slots, len(static))
        order = np.argsort(dist, axis=1, kind="stable")[:, :used]   # (N, used)
        rows = np.arange(N)[:, None]
        q, d = near[rows, order], dist[rows, order]                 # (N, used, 2), (N, used)
        diff = pbar[:, None, :] - q
        norm = np.linalg.norm(diff, axis=2)
        n = diff / np.maximum(norm, 1e-12)[..., None]
        centres = np.array([o.center_m if isinstance(o, DiscObstacle) else o.vertices_m.mean(axis=0)
                            for o in static])
        side = (d < 0.0) | (norm <= 1e-9)
        if np.any(side):
            off = np.einsum("kjd,kd->kj", pbar[:, None, :] - centres[order], road_n)
            sign = np.where(off < 0.0, -1.0, 1.0)
            lateral = road_n[:, None, :] * sign[..., None]            # (N, used, 2)
            n = np.where(side[..., None], lateral, n)
            for j, ob in enumerate(static):
                pick = side & (order == j)
                if not np.any(pick):
                    continue
                if isinstance(ob, DiscObstacle):
                    q[pick] = ob.center_m + ob.radius_m * n[pick]
                else:
                    ext = np.argmax(n[pick] @ ob.vertices_m.T, axis=1)
                    q[pick] = ob.vertices_m[ext]
        keep = self.robot.radius_m + self.config.static_margin_m
        a[:, :used] = -n
        b[:, :used] = -(np.einsum("kjd,kjd->kj", n, q) + keep)
        return a, b

    def _collision_params(self, peds, peds_margin, ped_r, pbar, x0):
        """A (N, n_peds, 2) and b (N, n_peds) of Eq. (4) per stage for the nearest pedestrians,
        dummies elsewhere, and how many pedestrians are used. The distance kept [m] is
        r + r_obs + safety_margin_m + the prediction's uncertainty margin."""
        L = self.layout
        n_slots, N = L.n_peds, self.N
        a = np.zeros((N, n_slots, 2))
        b = np.ones((N, n_slots))
        if L.nonconvex:
            a[:] = x0[:2] + 1e3         # far-away dummies, distance form stays well scaled
            b[:] = self.robot.radius_m + ped_r + self.config.safety_margin_m
        used = 0
        if peds is not None and peds.shape[0] > 0 and n_slots > 0:
            o = peds[:, 1:, :]                                       # (n, N, 2) at k = 1..N
            diff = o - pbar[None]
            dist = np.sqrt(np.einsum("nkd,nkd->nk", diff, diff))    # (n, N)
            order = np.argsort(dist.min(axis=1))[:n_slots]
            used = order.size
            o, diff, dist = o[order], diff[order], dist[order]
            d = self.robot.radius_m + ped_r + self.config.safety_margin_m + peds_margin[order, 1:]  # (used, N)
            if L.nonconvex:
                a[:, :used, :] = np.transpose(o, (1, 0, 2))
                b[:, :used] = d.T
            else:
                A = diff / np.maximum(dist, 1e-12)[..., None]
                close = dist <= 1e-6
                if np.any(close):
                    # previous plan exactly on the pedestrian: push along the direction from the
                    # robot's position now (or its heading if that coincides too)
                    alt = o[close] - x0[:2]
                    alt_n = np.linalg.norm(alt, axis=1, keepdims=True)
                    heading = np.array([math.cos(x0[2]), math.sin(x0[2])])
                    A[close] = np.where(alt_n > 1e-6, alt / np.maximum(alt_n, 1e-12), heading)
                bb = np.einsum("mkd,mkd->mk", A, o) - d              # A^T (o - A d) = A^T o - d
                a[:, :used, :] = np.transpose(A, (1, 0, 2))
                b[:, :used] = bb.T
        return a, b, used

    def _initial_guess(self, x_meas, s0, now_s, cpath, method, new_guidance, g_speed, v_ref):
        """w0: the shifted previous solution, or (new guidance ID) the guidance trajectory, or a
        path-following ramp to the reference speed (cold start, garbage warm start)."""
        N, h = self.N, self.h
        L = self.layout
        if new_guidance is not None and self.config.init_from_guidance:
            return self._guess_from_guidance(x_meas, s0, now_s, new_guidance, cpath), "guidance"
        w = self._warm
        if w is not None and self._warm_stamp is not None:
            shift = int(round((now_s - self._warm_stamp) / h))
            if 0 <= shift <= N // 2 and np.all(np.isfinite(w)) and np.all(np.abs(w) < _ABSURD):
                states, inputs = L.split(w)
                if shift > 0:
                    extra_u = np.repeat(inputs[-1:], shift, axis=0)
                    inputs = np.vstack([inputs[shift:], extra_u])
                    tail = self._euler_tail(states[-1], extra_u[:, :2])
                    states = np.vstack([states[shift:], tail])
                psi = x_meas[2] + 2 * math.pi * round((states[0, 2] - x_meas[2]) / (2 * math.pi))
                states = states.copy()
                states[:, 4] = s0 + (states[:, 4] - states[0, 4])
                states[0, :4] = [x_meas[0], x_meas[1], psi, x_meas[3]]
                return L.join(states, inputs[:, :2]), "shifted"   # slacks start at zero
            init = "reset-garbage" if not (np.all(np.isfinite(w)) and np.all(np.abs(w) < _ABSURD)) else "cold"
        else:
            init = "cold"
        return self._guess_along_path(x_meas, s0, cpath, v_ref), init

    def _euler_tail(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States after x under inputs (explicit Euler: an initial guess needs no accuracy)."""
        out = np.empty((inputs.shape[0], NX))
        for i, (a, w) in enumerate(inputs):
            x = x + self.h * np.array([x[3] * math.cos(x[2]), x[3] * math.sin(x[2]), w, a, x[3]])
            out[i] = x
        return out

    def _guess_along_path(self, x_meas, s0, cpath, v_ref) -> np.ndarray:
        N, h, r = self.N, self.h, self.robot
        v = np.empty(N + 1)
        v[0] = x_meas[3]
        for k in range(N):
            v[k + 1] = np.clip(v_ref, v[k] + r.accel_min_mps2 * h, v[k] + r.accel_max_mps2 * h)
        s = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * h)])
        pos = cpath.point(s)
        tan = cpath.tangent(s)
        psi = np.unwrap(np.arctan2(tan[:, 1], tan[:, 0]))
        psi = psi + 2 * math.pi * round((x_meas[2] - psi[0]) / (2 * math.pi))
        states = np.column_stack([pos, psi, v, s])
        states[0, :4] = x_meas
        inputs = np.zeros((N, 2))
        inputs[:, 0] = np.diff(v) / h
        inputs[:, 1] = np.clip(np.diff(states[:, 2]) / h, -r.omega_max_radps, r.omega_max_radps)
        return self.layout.join(states, inputs)

    def _guess_from_guidance(self, x_meas, s0, now_s, g: GuidanceTrajectories, cpath) -> np.ndarray:
        """The paper's initialisation: states sampled from the guidance trajectory at now + k h."""
        N, h, r = self.N, self.h, self.robot
        pos_g, vel_g = g.positions_m[g.selected], g.velocities_mps[g.selected]
        tg = g.stamp_s + g.dt_s * np.arange(pos_g.shape[0])
        times = now_s + h * np.arange(N + 1)
        pos = np.column_stack([np.interp(times, tg, pos_g[:, 0]), np.interp(times, tg, pos_g[:, 1])])
        vel = np.column_stack([np.interp(times, tg, vel_g[:, 0]), np.interp(times, tg, vel_g[:, 1])])
        v = np.clip(np.linalg.norm(vel, axis=1), r.v_min_mps, r.v_max_mps)
        psi = np.unwrap(np.where(v > 1e-3, np.arctan2(vel[:, 1], vel[:, 0]), x_meas[2]))
        psi = psi + 2 * math.pi * round((x_meas[2] - psi[0]) / (2 * math.pi))
        s = s0 + np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        states = np.column_stack([pos, psi, v, s])
        states[0, :4] = x_meas
        inputs = np.zeros((N, 2))
        inputs[:, 0] = np.clip(np.diff(v) / h, r.accel_min_mps2, r.accel_max_mps2)
        inputs[:, 1] = np.clip(np.diff(psi) / h, -r.omega_max_radps, r.omega_max_radps)
        return self.layout.join(states, inputs)
