"""The robot bridge's safety layer: the last check between whatever commands the robot and its
motors, independent of the planners (it shares only `common/` geometry and config with them).

Every tick the bridge hands `SafetyLayer.check` the robot's state, the command it is about to
apply, the pedestrians it knows (`Obstacles`: discs at constant velocity) and the time; the
layer holds the geofence and the world's static obstacles (`set_obstacles`: common/world.py's
discs and convex polygons); it returns a `Decision`: the input to apply and why.

1. Rollouts, over `horizon_s` (default 1 s) in `rollout_dt_s` samples, on the robot's
   second-order unicycle: an input (acceleration and yaw rate clipped to the robot's limits,
   the acceleration acting for at least one bridge tick and then until the speed reaches the
   command's v_mps, itself within [v_min, v_max]) either held over the whole horizon, or held
   for `commit_s` (a bridge tick, with room for a late one; longer by as much as the bridge's
   ticks have lately been late) and then followed by a way out:
   braking at `brake_accel_mps2` with the input's yaw rate, with none or with +-omega_max, or
   steering at +-omega_max at the same speed. Obstacles move at their constant velocity; a
   pedestrian estimated slower than `walking_speed_mps` counts twice, so moving and standing
   (a standing pedestrian's estimated velocity is noise: carried over the horizon it would let
   the robot brake to rest short of where the pedestrian was thought to be going).
2. A rollout is clear when the robot's disc stays inside the geofence (the road: within half
   the road width of the reference path, its ends extended; or a configured polygon;
   `geofence_margin_m` inside), its disc stays `stop_margin_m` off every static obstacle and,
   wherever the robot moves, every pedestrian's centre stays at least robot radius +
   pedestrian radius + `stop_margin_m` away. Nearer is allowed only where
   standing still would be as near (a pedestrian walking up to the robot, or one already
   within the margin: the robot may always move away) and, likewise, a robot already partly
   outside the geofence must not go further out. A robot at rest is never the one coming near
   (passive safety), so holding still is always clear of obstacles.
3. The command passes unchanged (reason "") when its held rollout is clear, or one of its ways
   out is: it leaves the robot a way to stay clear, whatever the planner does next. Only the
   robot's own input limits are applied, as the driver would.
4. Otherwise slower: the command's speed scaled by each of `speed_factors` (highest first; the
   yaw rate kept, so a turn that would leave the road becomes a tighter one), reached at the
   normal deceleration; the first with a clear rollout is applied: "safety:slow:<what>".
5. Otherwise the emergency brake at `brake_accel_mps2` ("safety:stop:<what>"), straight when
   that is clear, else with the yaw rate among the command's and +-omega_max that is; at rest
   it holds (a = 0, omega = 0), like the watchdog; else hard steering at the same speed
   ("safety:swerve:<what>") when that is clear. When nothing is clear, the command (or its best
   slower version) is applied if its worst violation is smaller than braking's by
   `stop_margin_m`, else the brake that keeps clearest.

6. A last line of safety must not make things worse: when the input steps 3-5 chose, held,
   leaves a walking pedestrian within `stop_margin_m` over the horizon (the pedestrians moving,
   counted even where they walk up to a robot at rest; one slower than `walking_speed_mps` is
   taken as standing) and the command held keeps clearer of them, the command is applied
   unchanged (reason "", `unclear`): braking to rest in the path of a pedestrian who does not
   react is no safer than the planner's way past. So braking or slowing is chosen over the
   command only when it is no worse for the pedestrians, or keeps them beyond the margin.

<what> is what the command's held rollout ran into first: `pedestrian`, `obstacle` (a static
obstacle) or `geofence`. A non-finite or absurd state or command (the codec
refuses non-finite numbers on the wire, so only a buggy caller) gives "safety:stop:invalid".
Every output is finite and within the robot's limits.

The bridge's watchdog (no command for cmd_timeout_s) asks `brake` instead of `check`: braking
to rest is not negotiable, but its yaw rate is chosen as in step 5, so that a robot heading
for the road's edge at speed when its planner went quiet does not brake straight over it.

Cost: one rollout and its distances to the obstacles within reach when the command's held
rollout is clear; all candidates and their ways out at once (vectorised) when it is not.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.config import ConfigError, RobotConfig, bounded, choice
from common.geometry import Polyline
from common.world import Obstacle, clearance_m

PEDESTRIAN, OBSTACLE, GEOFENCE, INVALID = "pedestrian", "obstacle", "geofence", "invalid"
# beyond these a value is a caller's bug, not a place or a speed: the state is refused (brake)
# and such obstacles are left out
ABSURD_M, ABSURD_MPS = 1e6, 1e3
SLOW, STOP, SWERVE = "safety:slow", "safety:stop", "safety:swerve"


@dataclass(frozen=True)
class SafetyConfig:
    """The safety layer of the robot bridge (`safety:` in its config.yaml). Units in the names."""

    enabled: bool = True
    horizon_s: float = bounded(1.0, 0.05, 10.0)           # rollout length [s]
    # how long a checked input surely acts before the robot can do anything else: a bridge
    # tick, with room for a late one [s]
    commit_s: float = bounded(0.05, 0.0, 1.0)
    rollout_dt_s: float = bounded(0.05, 0.005, 0.5)       # rollout sample step [s]
    stop_margin_m: float = bounded(0.05, 0.0, 5.0)        # kept beyond both radii [m]
    # scaled speeds tried (fractions of the command's speed, highest first) before braking
    speed_factors: tuple[float, ...] = bounded((0.8, 0.6, 0.4, 0.2, 0.0), 0.0, 1.0)
    # pedestrians: the predictor's predictions while younger than this [s] ...
    predictions_max_age_s: float = bounded(0.5, 0.0, 60.0)
    # a predicted pedestrian's disc grows by this many standard deviations of the prediction's
    # position now, at most by predictions_margin_max_m [m]
    predictions_sigmas: float = bounded(1.0, 0.0, 10.0)
    predictions_margin_max_m: float = bounded(0.1, 0.0, 5.0)
    # ... else the raw detections while younger than this [s] (else none are known)
    detections_max_age_s: float = bounded(0.5, 0.0, 60.0)
    # a detected pedestrian's position and velocity: a straight-line fit to its track over
    # this window [s] (DetectionTracker)
    detections_window_s: float = bounded(1.0, 0.05, 5.0)
    detections_margin_m: float = bounded(0.1, 0.0, 5.0)   # extra margin on raw detections [m]
    # geofence: the road (reference path and width), a polygon, or none
    geofence: str = choice("road", ("road", "polygon", "none"))
    geofence_polygon_m: list[tuple[float, float]] | None = None   # vertices [[x_m, y_m], ...]
    geofence_margin_m: float = bounded(0.002, 0.0, 5.0)   # disc kept this far inside [m]
    # a pedestrian estimated slower than this counts also as standing (step 1), and as
    # standing only in step 6 [m/s]
    walking_speed_mps: float = bounded(0.2, 0.0, 5.0)
    # numerical slack [m] of "no nearer" for something already within the margin
    tolerance_m: float = bounded(1e-3, 0.0, 0.1)

    def validate(self, prefix: str) -> None:
        p = f"{prefix}." if prefix else ""
        if self.geofence == "polygon" and (self.geofence_polygon_m is None
                                           or len(self.geofence_polygon_m) < 3):
            raise ConfigError(f"{p}geofence_polygon_m", "geofence polygon needs three vertices")
        if not self.speed_factors or list(self.speed_factors) != sorted(self.speed_factors,
                                                                        reverse=True):
            raise ConfigError(f"{p}speed_factors", "needs factors from highest to lowest")


@dataclass(frozen=True)
class Obstacles:
    """Pedestrians as discs at constant velocity: centres `positions_m` (n, 2) [m] at `stamp_s`
    [s], velocities (n, 2) [m/s], radii (n,) [m] (any extra margin included)."""

    stamp_s: float
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    radii_m: np.ndarray

    @property
    def count(self) -> int:
        return int(self.positions_m.shape[0])

    @staticmethod
    def empty(stamp_s: float = 0.0) -> "Obstacles":
        return Obstacles(stamp_s, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))


class Geofence:
    """Where the robot's disc must stay: `slack_m(points, radius_m)` is how far [m] a disc of
    that radius centred at each point (..., 2) is inside (negative: that far out)."""

    def __init__(self, path: Polyline | None = None, half_width_m: float = 0.0,
                 polygon_m: np.ndarray | None = None, margin_m: float = 0.0):
        self.path, self.half_width_m, self.margin_m = path, float(half_width_m), float(margin_m)
        self.polygon_m = None if polygon_m is None else np.asarray(polygon_m, float).reshape(-1, 2)

    @staticmethod
    def road(waypoints_m, road_width_m: float, margin_m: float = 0.0) -> "Geofence":
        return Geofence(Polyline(waypoints_m), 0.5 * float(road_width_m), margin_m=margin_m)

    @staticmethod
    def polygon(vertices_m, margin_m: float = 0.0) -> "Geofence":
        return Geofence(polygon_m=vertices_m, margin_m=margin_m)

    def slack_m(self, points_m: np.ndarray, radius_m: float, near_m: np.ndarray | None = None,
                reach_m: float = math.inf) -> np.ndarray:
        """`near_m`, `reach_m`: every point lies within reach_m [m] of near_m (the robot now),
        so only the path segments that can be nearest to one of them are measured."""
        inside = -radius_m - self.margin_m
        if self.polygon_m is not None:
            return _polygon_signed_distance_m(points_m, self.polygon_m) + inside
        segments = None
        if near_m is not None and math.isfinite(reach_m) and len(self.path.s_m) > 8:
            segments = self._segments_near(np.asarray(near_m, float), reach_m)
        return self.half_width_m - self.path.distance_m(points_m, segments) + inside

    def _segments_near(self, p_m: np.ndarray, reach_m: float) -> np.ndarray:
        """Segments that can be the nearest to some point within reach_m of p_m: within
        (the nearest one's distance + 2 reach_m) of p_m; the extended end segments always."""
        pts = self.path.points_m
        a, ab = pts[:-1], np.diff(pts, axis=0)
        t = np.clip(np.einsum("ij,ij->i", p_m - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        d = np.linalg.norm(p_m - (a + t[:, None] * ab), axis=1)
        last = len(d) - 1
        d[[0, last]] = self.path.distance_m(p_m[None, :], [0, last])[0]
        keep = d <= d.min() + 2.0 * reach_m
        keep[[0, last]] = True
        return np.flatnonzero(keep)


def _polygon_signed_distance_m(points_m: np.ndarray, vertices_m: np.ndarray) -> np.ndarray:
    """Distance [m] of each point (..., 2) to the polygon's boundary, positive inside (even-odd
    rule, any simple polygon)."""
    p = np.asarray(points_m, float)[..., None, :]
    a = vertices_m
    b = np.roll(vertices_m, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("...ej,ej->...e", p - a, ab) / np.einsum("ej,ej->e", ab, ab), 0.0, 1.0)
    d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=-1)
    # crossings of a ray towards +x
    y, x = p[..., 1], p[..., 0]
    straddles = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (y - a[:, 1]) * ab[:, 0] / ab[:, 1]
    inside = (np.sum(straddles & (x < x_cross), axis=-1) % 2) == 1
    return np.where(inside, d, -d)


@dataclass(frozen=True)
class Decision:
    """The input to apply: acceleration [m/s^2], yaw rate [rad/s], the speed it leads to [m/s]
    (velocity-controlled drives), whether the emergency deceleration is allowed; `reason` is ""
    when the command passed unchanged, else "safety:slow:<what>" / "safety:stop:<what>";
    `clearance_m` the smallest pedestrian clearance (centre distance minus both radii, the
    margin not counted) [m] over the applied input's rollout (inf with no pedestrian);
    `unclear`: no input was clear and this one kept clearest (module docstring, steps 5-6)."""

    accel_mps2: float
    omega_radps: float
    v_mps: float
    emergency: bool
    reason: str = ""
    clearance_m: float = math.inf
    unclear: bool = False     # nothing was clear: this was the input that kept clearest

    @property
    def intervened(self) -> bool:
        return bool(self.reason)


class SafetyLayer:
    """The check itself (pure): see the module docstring. `tick_s` [s] is the bridge's period."""

    def __init__(self, config: SafetyConfig, robot: RobotConfig, tick_s: float,
                 geofence: Geofence | None = None, obstacles: tuple[Obstacle, ...] = ()):
        self.config = config
        self.robot = robot
        self.tick_s = float(tick_s)
        self.commit_s = max(float(config.commit_s), self.tick_s)
        self.geofence = geofence
        n = max(1, int(math.ceil(config.horizon_s / config.rollout_dt_s - 1e-9)))
        self.times_s = np.linspace(0.0, n * config.rollout_dt_s, n + 1)
        w = robot.omega_max_radps
        # the ways out after commit_s: braking with the input's yaw rate or one of these, and
        # steering hard at the same speed
        self._brake_omegas = np.array([0.0, w, -w])
        self._swerve_omegas = np.array([w, -w])
        self.set_obstacles(obstacles)

    def set_obstacles(self, obstacles: tuple[Obstacle, ...]) -> None:
        """The world's static obstacles (common/world.py: discs, convex polygons), replacing the
        previous ones: like the geofence, a rollout must keep the robot's disc `stop_margin_m`
        off each (or, already nearer, get no nearer)."""
        self.obstacles = tuple(obstacles)

    # -- public --------------------------------------------------------------------------------
    def check(self, x_m: float, y_m: float, heading_rad: float, v_mps: float,
              accel_mps2: float, omega_radps: float, cmd_v_mps: float, *, emergency: bool,
              obstacles: Obstacles | None, now_s: float, late_s: float = 0.0) -> Decision:
        """The input to apply for a command (accel [m/s^2], omega [rad/s], cmd_v_mps [m/s],
        `emergency`: its status allows the emergency deceleration) given the robot's state
        (x, y [m], heading [rad], speed [m/s]) and the known obstacles, at now_s [s].
        `late_s` [s]: how late the bridge's ticks have come lately; the input may act that much
        longer than commit_s before the next check."""
        r, cfg = self.robot, self.config
        late = float(late_s) if math.isfinite(late_s) and late_s > 0.0 else 0.0
        commit = min(self.commit_s + late, float(self.times_s[-1]))
        state = np.array([x_m, y_m, heading_rad, v_mps, now_s], float)
        if not (np.all(np.isfinite(state)) and np.all(np.abs(state[:4]) < ABSURD_M)):
            return self._rest_or_brake(v_mps, 0.0, INVALID)
        a_lo = min(r.brake_accel_mps2, r.accel_min_mps2) if emergency else r.accel_min_mps2
        cmd = np.array([accel_mps2, omega_radps, cmd_v_mps], float)
        if not np.all(np.isfinite(cmd)):
            return self._rest_or_brake(v_mps, 0.0, INVALID)
        a = float(np.clip(accel_mps2, a_lo, r.accel_max_mps2))
        w = float(np.clip(omega_radps, -r.omega_max_radps, r.omega_max_radps))
        v_cmd = float(np.clip(cmd_v_mps, r.v_min_mps, r.v_max_mps))
        v0 = float(np.clip(v_mps, r.v_min_mps, r.v_max_mps))
        obs = self._obstacles(obstacles, now_s, float(x_m), float(y_m))
        one = lambda x: np.array([x], float)

        # the command held (the common case: clear, and nothing else to compute) ...
        held = self._evaluate(state, v0, one(a), one(w), one(v_cmd), obs, commit,
                              ways_out=False)
        if held["excess"][0] >= 0.0:
            return Decision(a, w, v_cmd, emergency, "", float(held["clearance"][0]))
        d = self._intervene(state, v0, a, w, v_cmd, emergency, obs, commit, held["what"][0])
        if not d.intervened or not obs.count:
            return d
        # a last line of safety must not make things worse: an intervention that leaves a
        # walking pedestrian within the margin (counted even where one walks up to a robot at
        # rest) gives way to the command when the command keeps clearer of them (step 6)
        mine, theirs = self._walking_clearance_m(
            state, v0, np.array([d.accel_mps2, a]), np.array([d.omega_radps, w]),
            np.array([d.v_mps, v_cmd]), obs)
        if mine < cfg.stop_margin_m and theirs > mine + cfg.tolerance_m:
            return Decision(a, w, v_cmd, emergency, "", float(held["clearance"][0]), True)
        return d

    def brake(self, x_m: float, y_m: float, heading_rad: float, v_mps: float, *,
              obstacles: Obstacles | None, now_s: float) -> Decision:
        """The watchdog's braking, no command to check (the planner has gone quiet): from the
        robot's state (x, y [m], heading [rad], speed [m/s]) at `brake_accel_mps2` to rest,
        straight when that rollout is clear (module docstring, step 2), else with the yaw rate
        +omega_max or -omega_max that is, else with the one of the three that keeps clearest
        (ties: straight). Braking is always allowed; only its yaw rate is chosen, so the robot is
        at rest as soon as braking straight would have it. Reason "" when straight, else
        "safety:stop:<what>" (what braking straight ran into). At rest: hold (a = 0, omega = 0)."""
        r = self.robot
        state = np.array([x_m, y_m, heading_rad, v_mps, now_s], float)
        if not (np.all(np.isfinite(state)) and np.all(np.abs(state[:4]) < ABSURD_M)):
            return self._rest_or_brake(v_mps, 0.0, INVALID)
        v0 = float(np.clip(v_mps, r.v_min_mps, r.v_max_mps))
        if v0 <= r.v_min_mps:
            return Decision(0.0, 0.0, float(r.v_min_mps), True)
        omegas = np.array([0.0, r.omega_max_radps, -r.omega_max_radps])
        n = omegas.size
        judged = self._evaluate(state, v0, np.full(n, r.brake_accel_mps2), omegas,
                                np.full(n, r.v_min_mps),
                                self._obstacles(obstacles, now_s, float(x_m), float(y_m)),
                                self.commit_s, ways_out=False)
        ok = np.flatnonzero(judged["excess"] >= 0.0)
        i = int(ok[0]) if ok.size else int(np.argmax(judged["excess"]))
        reason = "" if i == 0 else f"{STOP}:{judged['what'][0]}"
        return Decision(float(r.brake_accel_mps2), float(omegas[i]), float(r.v_min_mps), True,
                        reason, float(judged["clearance"][i]))

    def _walking_clearance_m(self, state, v0: float, accel, omega, v_target, obs: Obstacles
                             ) -> np.ndarray:
        """Per input (k,) held over the horizon: the smallest clearance [m] (centre distance
        minus both radii) to the pedestrians, moving, a robot at rest counted too; a pedestrian
        slower than `walking_speed_mps` is taken as standing (a standing one's estimated
        velocity is noise, and must not make holding still look worse than it is)."""
        k = accel.size
        xy, _ = self.rollout(state, v0, accel, omega, v_target, np.full(k, np.inf),
                             np.zeros(k), np.zeros(k))
        vel = obs.velocities_mps * (np.linalg.norm(obs.velocities_mps, axis=1)
                                    >= self.config.walking_speed_mps)[:, None]
        peds = obs.positions_m[:, None, :] + vel[:, None, :] * (
            (state[4] - obs.stamp_s) + self.times_s)[None, :, None]
        gap = self._gaps(xy, peds) - (self.robot.radius_m + obs.radii_m)[None, :, None]
        return gap.min(axis=(1, 2))

    def _intervene(self, state, v0: float, a: float, w: float, v_cmd: float, emergency: bool,
                   obs: Obstacles, commit: float, what: str) -> Decision:
        """Steps 3-5 of the module docstring for a command (a, w, v_cmd) whose held rollout is
        not clear (`what` it ran into)."""
        r, cfg = self.robot, self.config
        one = lambda x: np.array([x], float)
        # ... or for commit_s, with a way out after it
        nominal = self._evaluate(state, v0, one(a), one(w), one(v_cmd), obs, commit)
        if nominal["excess"][0] >= 0.0:
            return Decision(a, w, v_cmd, emergency, "", float(nominal["clearance"][0]))

        # slower, same yaw rate: reach f * v at the normal deceleration, never accelerate harder
        # than commanded (nor at all when the command decelerates)
        f = np.asarray(cfg.speed_factors, float)
        v_f = f * v_cmd
        a_f = np.minimum(np.clip((v_f - v0) / self.tick_s, r.accel_min_mps2, r.accel_max_mps2),
                         max(a, 0.0))
        slow = self._evaluate(state, v0, a_f, np.full(f.size, w), v_f, obs, commit)
        ok = np.flatnonzero(slow["excess"] >= 0.0)
        if ok.size:
            i = int(ok[0])
            return Decision(float(a_f[i]), w, float(v_f[i]), emergency, f"{SLOW}:{what}",
                            float(slow["clearance"][i]))

        # the emergency brake, straight if that is clear, else steering the way that keeps
        # clearest (at rest: holding) ...
        if v0 <= r.v_min_mps:
            omegas = np.zeros(1)
        else:
            omegas = np.array([0.0, w, r.omega_max_radps, -r.omega_max_radps])
        n = omegas.size
        brake = self._evaluate(state, v0, np.full(n, r.brake_accel_mps2), omegas,
                               np.full(n, r.v_min_mps), obs, commit)
        ok = np.flatnonzero(brake["excess"] >= 0.0)
        i = int(ok[0]) if ok.size else int(np.argmax(brake["excess"]))   # ties: omega = 0
        if ok.size:
            return self._rest_or_brake(v0, float(omegas[i]), what, float(brake["clearance"][i]))
        # ... or steering hard at the same speed, when that is the way out
        sw = np.array([r.omega_max_radps, -r.omega_max_radps]) if v0 > r.v_min_mps else np.zeros(0)
        if sw.size:
            swerve = self._evaluate(state, v0, np.zeros(sw.size), sw, np.full(sw.size, v0), obs,
                                    commit)
            k = int(np.argmax(swerve["excess"]))
            if swerve["excess"][k] >= 0.0:
                return Decision(0.0, float(sw[k]), v0, emergency, f"{SWERVE}:{what}",
                                float(swerve["clearance"][k]))
        # nothing is clear (a pedestrian walks up to the robot whatever it does): braking is not
        # forced when the command, or a slower one, keeps clearer by the margin
        best_b, e_nominal = float(brake["excess"][i]), float(nominal["excess"][0])
        j = int(np.argmax(slow["excess"]))
        if max(e_nominal, slow["excess"][j]) >= best_b + cfg.stop_margin_m:
            if e_nominal >= slow["excess"][j] - cfg.tolerance_m:   # ties: unchanged
                return Decision(a, w, v_cmd, emergency, "", float(nominal["clearance"][0]), True)
            return Decision(float(a_f[j]), w, float(v_f[j]), emergency, f"{SLOW}:{what}",
                            float(slow["clearance"][j]), True)
        return self._rest_or_brake(v0, float(omegas[i]), what, float(brake["clearance"][i]))

    # -- internals -----------------------------------------------------------------------------
    def _rest_or_brake(self, v_mps: float, omega_radps: float, what: str,
                       clearance_m: float = math.inf) -> Decision:
        r = self.robot
        if not (math.isfinite(v_mps) and v_mps > r.v_min_mps):
            return Decision(0.0, 0.0, float(r.v_min_mps), True, f"{STOP}:{what}", clearance_m)
        return Decision(float(r.brake_accel_mps2), omega_radps, float(r.v_min_mps), True,
                        f"{STOP}:{what}", clearance_m)

    def _obstacles(self, obstacles: Obstacles | None, now_s: float, x_m: float, y_m: float
                   ) -> Obstacles:
        """The known pedestrians at now_s [s] near the robot at (x_m, y_m)."""
        if obstacles is None or obstacles.count == 0:
            return Obstacles.empty(now_s)
        vel = np.asarray(obstacles.velocities_mps, float).reshape(-1, 2)
        rad = np.asarray(obstacles.radii_m, float).reshape(-1)
        with np.errstate(all="ignore"):
            pos = (np.asarray(obstacles.positions_m, float).reshape(-1, 2)
                   + vel * (now_s - float(obstacles.stamp_s)))        # brought to now
            keep = (np.all(np.abs(pos) < ABSURD_M, axis=1)
                    & np.all(np.abs(vel) < ABSURD_MPS, axis=1) & (np.abs(rad) < ABSURD_M))
        pos, vel, rad = pos[keep], vel[keep], np.maximum(rad[keep], 0.0)
        # slower than walking_speed_mps: also standing (module docstring, step 1); a slow one
        # may truly walk, so its estimate stays too
        slow = np.flatnonzero(np.linalg.norm(vel, axis=1) < self.config.walking_speed_mps)
        slow = slow[np.any(vel[slow] != 0.0, axis=1)]
        pos, vel, rad = (np.concatenate([pos, pos[slow]]),
                         np.concatenate([vel, np.zeros((slow.size, 2))]),
                         np.concatenate([rad, rad[slow]]))
        # only those the robot can meet within the horizon (the cost stays with the few near)
        horizon_s, r = self.times_s[-1], self.robot
        reach = (r.v_max_mps + np.linalg.norm(vel, axis=1)) * horizon_s + r.radius_m + rad \
            + self.config.stop_margin_m + 0.1
        near = np.linalg.norm(pos - np.array([x_m, y_m]), axis=1) <= reach
        return Obstacles(now_s, pos[near], vel[near], rad[near])

    def rollout(self, state: np.ndarray, v0_mps: float, accel_mps2: np.ndarray,
                omega_radps: np.ndarray, v_target_mps: np.ndarray, until_s: np.ndarray,
                then_accel_mps2: np.ndarray, then_omega_radps: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Centres (k, samples, 2) [m] and speeds (k, samples) [m/s] of k rollouts from state
        [x_m, y_m, heading_rad, ...] at speed v0_mps: each input (accel, omega, v_target) held
        until until_s [s] (inf: over the horizon) as in the module docstring, step 1, then
        (then_accel, then_omega) to the end, the speed kept within [v_min, v_max]. Every
        argument but state and v0 is (k,)."""
        r = self.robot
        t = self.times_s[None, :]
        a, t1 = accel_mps2[:, None], np.minimum(until_s, self.times_s[-1])[:, None]
        v1 = v0_mps + a * self.tick_s
        cap = np.where(a >= 0, np.maximum(v1, v_target_mps[:, None]),
                       np.minimum(v1, v_target_mps[:, None]))

        def first(tt):
            v_lin = v0_mps + a * tt
            return np.clip(np.where(a >= 0, np.minimum(v_lin, cap), np.maximum(v_lin, cap)),
                           r.v_min_mps, r.v_max_mps)

        after = np.maximum(t - t1, 0.0)
        v = np.where(t > t1, np.clip(first(t1) + then_accel_mps2[:, None] * after,
                                     r.v_min_mps, r.v_max_mps), first(np.minimum(t, t1)))
        psi = (state[2] + omega_radps[:, None] * np.minimum(t, t1)
               + then_omega_radps[:, None] * after)
        vx, vy = v * np.cos(psi), v * np.sin(psi)
        dt = np.diff(self.times_s)[None, :]
        out = np.empty(v.shape + (2,))
        out[:, 0, 0], out[:, 0, 1] = state[0], state[1]
        out[:, 1:, 0] = state[0] + np.cumsum(0.5 * (vx[:, 1:] + vx[:, :-1]) * dt, axis=1)
        out[:, 1:, 1] = state[1] + np.cumsum(0.5 * (vy[:, 1:] + vy[:, :-1]) * dt, axis=1)
        return out, v

    def _evaluate(self, state, v0, accel, omega, v_target, obs: Obstacles, commit_s: float,
                  ways_out: bool = True) -> dict:
        """Per candidate input (arrays (c,)): `excess` [m] (>= 0: clear; the worst violation
        otherwise), `what` it ran into first, `clearance` [m] (module docstring, step 2), of
        the best of: the input held over the horizon and, with `ways_out`, the input for
        commit_s followed by braking, steering each of a few ways."""
        r = self.robot
        c = accel.size
        inf = np.full(c, np.inf)
        runs = [(accel, omega, v_target, inf, np.zeros(c), np.zeros(c))]    # held
        if ways_out:
            commit = np.full(c, commit_s)
            brake = np.full(c, r.brake_accel_mps2)
            for w_out in (omega, *(np.full(c, w) for w in self._brake_omegas)):
                runs.append((accel, omega, v_target, commit, brake, w_out))
            for w_out in self._swerve_omegas:
                runs.append((accel, omega, v_target, commit, np.zeros(c), np.full(c, w_out)))
        m = len(runs)
        args = [np.concatenate(parts) for parts in zip(*runs)]             # (m * c,) each
        judged = self._judge(state, *self.rollout(state, v0, *args), obs)
        excess = judged["excess"].reshape(m, c)
        best = excess.argmax(axis=0)
        pick = lambda key: judged[key].reshape(m, c)[best, np.arange(c)]
        return {"excess": pick("excess"), "clearance": pick("clearance"),
                "ped_excess": pick("ped_excess"),
                "what": judged["what"].reshape(m, c)[0]}    # what the input held ran into

    def _judge(self, state, xy: np.ndarray, v: np.ndarray, obs: Obstacles) -> dict:
        """`_evaluate`'s figures for each rollout xy (k, s, 2) at speeds v (k, s) [m/s].

        An obstacle counts where the robot moves (passive safety: one that walks up to a robot
        at rest is not the robot coming near it) and comes within the margin nearer than if the
        robot had stood still: so the robot may always get out of a pedestrian's way."""
        cfg, r = self.config, self.robot
        c = xy.shape[0]
        excess = np.full(c, np.inf)
        what = np.full(c, "", dtype=object)
        clearance = np.full(c, np.inf)
        if obs.count:
            peds = obs.positions_m[:, None, :] + obs.velocities_mps[:, None, :] * (
                (state[4] - obs.stamp_s) + self.times_s)[None, :, None]   # (n, s, 2)
            radii = (r.radius_m + obs.radii_m)[None, :, None]
            gap = self._gaps(xy, peds) - radii                             # (c, n, s-1)
            standing = self._gaps(state[None, None, :2], peds) - radii     # (1, n, s-1)
            still = (v[:, :-1] <= r.v_min_mps + 1e-9) & (v[:, 1:] <= r.v_min_mps + 1e-9)
            slack = np.where(still[:, None, :], np.inf,
                             gap - cfg.stop_margin_m - self._allowed(standing - cfg.stop_margin_m))
            per = slack.min(axis=2)                                        # (c, n)
            worst = per.argmin(axis=1)
            excess = per[np.arange(c), worst]
            what = np.full(c, PEDESTRIAN, dtype=object)
            clearance = gap.min(axis=(1, 2))
        ped_excess = excess.copy()
        if self.obstacles:   # static: like the geofence, the disc kept stop_margin_m off each
            d = clearance_m(self.obstacles, xy.reshape(-1, 2), r.radius_m).reshape(xy.shape[:2])
            s_slack = d - cfg.stop_margin_m
            s_excess = s_slack.min(axis=1) - self._allowed(s_slack[:, 0])
            what = np.where(s_excess < excess, OBSTACLE, what)
            excess = np.minimum(excess, s_excess)
        if self.geofence is not None:
            reach = float(r.v_max_mps * self.times_s[-1])
            g = self.geofence.slack_m(xy, r.radius_m, state[:2], reach)  # (c, s)
            g_excess = g.min(axis=1) - self._allowed(g[:, 0])
            fence_first = g_excess < excess
            what = np.where(fence_first, GEOFENCE, what)
            excess = np.minimum(excess, g_excess)
        return {"excess": excess, "what": what, "clearance": clearance, "ped_excess": ped_excess}

    @staticmethod
    def _gaps(xy: np.ndarray, peds: np.ndarray) -> np.ndarray:
        """Closest centre distance [m] on each rollout step between robot centres xy (c, s, 2)
        and obstacle centres peds (n, s, 2), (c, n, s-1): the relative motion is taken as linear
        between samples, so a fast pass through an obstacle is not missed between two."""
        rel = np.broadcast_to(xy[:, None, :, :], (xy.shape[0],) + peds.shape) - peds[None]
        step = np.diff(rel, axis=2)
        along = np.einsum("cnsj,cnsj->cns", -rel[:, :, :-1], step)
        along = np.clip(along / np.maximum(np.einsum("cnsj,cnsj->cns", step, step), 1e-12),
                        0.0, 1.0)
        return np.linalg.norm(rel[:, :, :-1] + along[..., None] * step, axis=-1)

    def _allowed(self, slack_now_m: np.ndarray) -> np.ndarray:
        """The least slack [m] a rollout may reach: 0, or for something already nearer (or a
        robot already out) the slack it has now, less the tolerance (numerical noise)."""
        return np.where(slack_now_m < 0.0, slack_now_m - self.config.tolerance_m, 0.0)


class DetectionTracker:
    """Pedestrians from raw detections (when the predictions are stale), per track id from the
    detections of the last `window_s` [s]: a straight-line least-squares fit (position at the
    newest stamp, velocity) once the track spans half the window, else the mean position,
    standing. Detections without an id (-1) are taken as they are, standing. Fitting over the
    window instead of taking the newest detection keeps the detection noise from letting the
    robot creep closer whenever a noisy detection puts a pedestrian a little further away."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.stamp_s: float | None = None
        self._positions = np.zeros((0, 2))
        self._ids = np.zeros(0, np.int64)
        self._history: dict[int, deque] = {}

    def add(self, stamp_s: float, ids: np.ndarray, positions_m: np.ndarray) -> None:
        """One detections message: stamp [s], ids (n,), positions (n, 2) [m]."""
        if not math.isfinite(stamp_s) or (self.stamp_s is not None and stamp_s < self.stamp_s):
            return   # out of order: the newer one stands
        pos = np.asarray(positions_m, float).reshape(-1, 2)
        ids = np.asarray(ids, np.int64).reshape(-1)
        keep = np.all(np.isfinite(pos), axis=1)
        self.stamp_s, self._positions, self._ids = float(stamp_s), pos[keep], ids[keep]
        for i, p in zip(self._ids, self._positions):
            if i >= 0:
                self._history.setdefault(int(i), deque()).append((float(stamp_s), p.copy()))
        for i in list(self._history):
            h = self._history[i]
            while h and h[0][0] < stamp_s - self.window_s - 1e-9:
                h.popleft()
            if not h:
                del self._history[i]

    def obstacles(self, radius_m: float) -> Obstacles:
        """The detected pedestrians at the newest stamp, with velocities, discs of `radius_m`."""
        pos, vel = self._positions.copy(), np.zeros_like(self._positions)
        for k, i in enumerate(self._ids):
            h = self._history.get(int(i)) if i >= 0 else None
            if not h:
                continue
            t = np.array([e[0] for e in h]) - self.stamp_s
            xy = np.array([e[1] for e in h])
            if t[-1] - t[0] >= 0.5 * self.window_s:
                dt = t - t.mean()
                vel[k] = (dt[:, None] * (xy - xy.mean(axis=0))).sum(axis=0) / (dt ** 2).sum()
                pos[k] = xy.mean(axis=0) - vel[k] * t.mean()      # the fit at the newest stamp
            else:
                pos[k] = xy.mean(axis=0)
        return Obstacles(self.stamp_s if self.stamp_s is not None else 0.0, pos, vel,
                         np.full(len(pos), float(radius_m)))
