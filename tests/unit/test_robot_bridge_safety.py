"""The robot bridge's safety layer (services/robot_bridge/safety.py) on its own and in the bridge
node on the in-process bus: zero intervention when nothing is near, never a non-finite or
out-of-limits input, braking or slowing before a pedestrian and the road's edge, no deadlock for
a robot already too near or partly outside, pedestrians from predictions or raw detections."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import codec, keys
from common.config import ConfigError, RobotConfig, WorldConfig
from common.messages import (Mission, PedestrianDetections, PedestrianPredictions, RobotState,
                             VelocityCommand)
from common.runtime.node import Bus, BusContext
from services.robot_bridge.config import load_config
from services.robot_bridge.node import build_node
from services.robot_bridge.safety import (DetectionTracker, Geofence, Obstacles, SafetyConfig,
                                          SafetyLayer)
from services.robot_bridge.sim_robot import SimulatedRobot
from common.world import DiscObstacle

ROBOT = RobotConfig()
R_PED = WorldConfig().pedestrian_radius_m
ROAD = np.array([[0.0, 0.0], [25.0, 0.0]])
TICK_S = 0.02


def layer(**cfg) -> SafetyLayer:
    config = SafetyConfig(**cfg)
    return SafetyLayer(config, ROBOT, TICK_S, Geofence.road(ROAD, 6.0, config.geofence_margin_m))


def peds(*xy, v=None, stamp_s=0.0) -> Obstacles:
    p = np.asarray(xy, float).reshape(-1, 2)
    vel = np.zeros_like(p) if v is None else np.asarray(v, float).reshape(-1, 2)
    return Obstacles(stamp_s, p, vel, np.full(len(p), R_PED))


def check(sl, state, cmd, obstacles=None, now_s=0.0, emergency=False):
    x, y, psi, v = state
    a, w, vc = cmd
    return sl.check(x, y, psi, v, a, w, vc, emergency=emergency, obstacles=obstacles, now_s=now_s)


def clearance(robot: SimulatedRobot, ped_xy) -> float:
    return float(np.hypot(robot.x_m - ped_xy[0], robot.y_m - ped_xy[1])) - ROBOT.radius_m - R_PED


def drive(sl, robot, command, obstacles_at, seconds: float, t0_s: float = 0.0):
    """Closed loop at the bridge's tick from time t0_s: check, apply, integrate; returns the
    decisions."""
    out = []
    for k in range(int(round(seconds / TICK_S))):
        t = t0_s + k * TICK_S
        d = check(sl, (robot.x_m, robot.y_m, robot.heading_rad, robot.v_mps), command,
                  obstacles_at(t), now_s=t)
        robot.apply(d.accel_mps2, d.omega_radps, emergency=d.emergency)
        robot.step(TICK_S)
        out.append(d)
    return out


# -- zero intervention ---------------------------------------------------------------------------
def test_nothing_near_lets_every_command_through_unchanged():
    sl = layer()
    rng = np.random.default_rng(1)
    far = peds([40.0, 30.0], [-20.0, -40.0], v=[[0.5, 0.0], [0.0, 0.7]])
    for _ in range(500):
        state = (rng.uniform(0, 20), rng.uniform(-0.5, 0.5), rng.uniform(-0.1, 0.1),
                 rng.uniform(0, 3))
        cmd = (rng.uniform(-2, 2), rng.uniform(-0.1, 0.1), rng.uniform(0, 3))
        for obstacles in (None, far):
            d = check(sl, state, cmd, obstacles)
            assert d.reason == "" and not d.intervened
            assert (d.accel_mps2, d.omega_radps, d.v_mps) == cmd


def test_a_pedestrian_beside_the_road_passed_at_a_metre_is_no_intervention():
    sl = layer()
    robot = SimulatedRobot(ROBOT, 0.0, 0.0, 0.0, 2.0)
    ped = (10.0, 1.0 + ROBOT.radius_m + R_PED)
    decisions = drive(sl, robot, (0.0, 0.0, 2.0), lambda t: peds(ped), 8.0)
    assert not any(d.intervened for d in decisions)
    assert robot.x_m > 15.0


# -- limits --------------------------------------------------------------------------------------
ADVERSARIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 1e-300, 5.0, -5.0)


def _within_limits(d):
    values = (d.accel_mps2, d.omega_radps, d.v_mps)
    assert all(math.isfinite(v) for v in values), d
    lo = min(ROBOT.brake_accel_mps2, ROBOT.accel_min_mps2) if d.emergency else ROBOT.accel_min_mps2
    assert lo <= d.accel_mps2 <= ROBOT.accel_max_mps2, d
    assert abs(d.omega_radps) <= ROBOT.omega_max_radps, d
    assert ROBOT.v_min_mps <= d.v_mps <= ROBOT.v_max_mps, d


def test_never_a_non_finite_or_out_of_limits_input():
    sl = layer()
    rng = np.random.default_rng(7)
    pick = lambda scale: (float(rng.choice(ADVERSARIAL)) if rng.random() < 0.3
                          else float(rng.normal(0, scale)))
    for k in range(3000):
        state = (pick(10), pick(3), pick(3), pick(3))
        cmd = (pick(5), pick(3), pick(5))
        n = int(rng.integers(0, 6))
        xy = rng.normal([state[0] if math.isfinite(state[0]) else 0.0, 0.0], 2.0, (n, 2))
        vel = rng.normal(0, 1.5, (n, 2))
        if n and rng.random() < 0.3:
            xy[rng.integers(n), rng.integers(2)] = rng.choice(ADVERSARIAL)
            vel[rng.integers(n), rng.integers(2)] = rng.choice(ADVERSARIAL)
        obstacles = Obstacles(pick(1), xy, vel, np.abs(rng.normal(0.3, 0.2, n)))
        d = check(sl, state, cmd, obstacles, now_s=pick(1), emergency=bool(k % 2))
        _within_limits(d)
        if not all(math.isfinite(v) for v in state + cmd):
            assert d.reason == "safety:stop:invalid"


def test_limits_are_the_robots_even_for_a_clear_command():
    d = check(layer(), (0.0, 0.0, 0.0, 1.0), (5.0, 3.0, 7.0))
    assert (d.accel_mps2, d.omega_radps, d.v_mps) == (2.0, 1.0, 3.0) and d.reason == ""
    d = check(layer(), (0.0, 0.0, 0.0, 1.0), (-5.0, 0.0, 0.0), emergency=True)
    assert d.accel_mps2 == -3.0 and d.emergency
    assert check(layer(), (0.0, 0.0, 0.0, 1.0), (-5.0, 0.0, 0.0)).accel_mps2 == -2.0


# -- pedestrians -------------------------------------------------------------------------------
@pytest.mark.parametrize("v0_mps", [0.0, 3.0])
def test_full_speed_at_a_standing_pedestrian_stops_short_of_it(v0_mps):
    sl = layer()
    ped = (8.0, 0.0)
    robot = SimulatedRobot(ROBOT, 0.0, 0.0, 0.0, v0_mps)
    worst = math.inf
    decisions = []
    for _ in range(8 * 50):
        decisions += drive(sl, robot, (2.0, 0.0, 3.0), lambda t: peds(ped), TICK_S)
        worst = min(worst, clearance(robot, ped))
    assert worst > 0.0 and robot.v_mps == 0.0
    reasons = {d.reason for d in decisions}
    assert reasons & {"safety:slow:pedestrian", "safety:stop:pedestrian"}


def test_steering_at_a_pedestrian_walking_across_keeps_clear():
    sl = layer()
    start, vel = np.array([9.0, -3.0]), np.array([0.0, 0.7])
    robot = SimulatedRobot(ROBOT)
    worst = math.inf
    for k in range(6 * 50):
        t = k * TICK_S
        drive(sl, robot, (2.0, 0.0, 3.0), lambda _t: peds(start + vel * t, v=vel, stamp_s=t),
              TICK_S, t)
        worst = min(worst, clearance(robot, start + vel * (t + TICK_S)))
    assert worst > 0.0


def test_watchdog_braking_steers_only_where_braking_straight_meets_a_pedestrian():
    """`SafetyLayer.brake` (the watchdog's): straight when that is clear; steering where braking
    straight from 3 m/s would end in a pedestrian standing 1.9 m ahead; always the full
    deceleration; at rest, hold."""
    sl = layer()
    clear = sl.brake(0.0, 0.0, 0.0, 3.0, obstacles=peds((8.0, 0.0)), now_s=0.0)
    assert (clear.accel_mps2, clear.omega_radps, clear.reason) == (ROBOT.brake_accel_mps2, 0.0, "")
    ped = (1.9, 0.0)
    robot = SimulatedRobot(ROBOT, 0.0, 0.0, 0.0, 3.0)
    decisions, worst = [], math.inf
    while robot.v_mps > 0.0:
        d = sl.brake(robot.x_m, robot.y_m, robot.heading_rad, robot.v_mps, obstacles=peds(ped),
                     now_s=0.0)
        assert d.accel_mps2 == ROBOT.brake_accel_mps2 and d.emergency
        robot.apply(d.accel_mps2, d.omega_radps, emergency=True)
        robot.step(TICK_S)
        decisions.append(d)
        worst = min(worst, clearance(robot, ped))
    assert decisions[0].reason == "safety:stop:pedestrian" and abs(decisions[0].omega_radps) == 1.0
    assert worst > 0.0 and len(decisions) <= 3.0 / abs(ROBOT.brake_accel_mps2) / TICK_S + 1
    straight = SimulatedRobot(ROBOT, 0.0, 0.0, 0.0, 3.0)
    while straight.v_mps > 0.0:
        straight.apply(ROBOT.brake_accel_mps2, 0.0, emergency=True)
        straight.step(TICK_S)
    assert clearance(straight, ped) < 0.0     # what braking straight does
    rest = sl.brake(robot.x_m, robot.y_m, robot.heading_rad, 0.0, obstacles=peds(ped), now_s=0.0)
    assert (rest.accel_mps2, rest.omega_radps) == (0.0, 0.0)
    bad = sl.brake(math.nan, 0.0, 0.0, 3.0, obstacles=peds(ped), now_s=0.0)
    assert bad.reason == "safety:stop:invalid" and bad.omega_radps == 0.0
    assert math.isfinite(bad.accel_mps2) and bad.accel_mps2 < 0.0


def test_a_pedestrian_already_too_near_does_not_lock_the_robot():
    sl = layer()
    ped = peds([ROBOT.radius_m + R_PED + 0.01, 0.0])   # inside the stop margin, ahead
    away = check(sl, (0.0, 0.0, math.pi, 0.0), (1.0, 0.0, 1.0), ped)   # facing away: drives off
    assert away.reason == "" and away.accel_mps2 == 1.0
    towards = check(sl, (0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 1.0), ped)
    assert towards.intervened and towards.accel_mps2 <= 0.0
    turn = check(sl, (0.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0), ped)     # turning on the spot
    assert turn.reason == "" and turn.omega_radps == 1.0


def test_a_pedestrian_walking_into_the_robot_does_not_hold_it_in_the_way():
    # the pedestrian comes at 1.5 m/s, the robot at rest: driving off sideways is no nearer
    # than standing still, so it passes; driving at the pedestrian (already at 1 m/s, too fast
    # to stop before it arrives) does not
    sl = layer()
    ped = peds([1.2, 0.0], v=[[-1.5, 0.0]])
    d = check(sl, (0.0, 0.0, math.pi / 2, 0.0), (2.0, 0.0, 3.0), ped)
    assert not d.intervened and d.accel_mps2 == 2.0
    assert check(sl, (0.0, 0.0, 0.0, 1.0), (2.0, 0.0, 3.0), ped).reason.startswith("safety:")
    # standing still is always allowed (passive safety): nothing to brake
    assert check(sl, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ped).reason == ""


# -- geofence ------------------------------------------------------------------------------------
@pytest.mark.parametrize("omega_radps", [1.0, -1.0])
def test_full_speed_full_turn_keeps_the_disc_on_the_road(omega_radps):
    sl = layer()
    robot = SimulatedRobot(ROBOT)
    edge = -math.inf
    for _ in range(10 * 50):
        drive(sl, robot, (2.0, omega_radps, 3.0), lambda t: None, TICK_S)
        edge = max(edge, abs(robot.y_m) + ROBOT.radius_m - 3.0)
    assert edge < 0.0


def test_a_robot_partly_off_the_road_may_come_back_and_brake():
    sl = layer()
    off = (5.0, 2.9, math.pi / 2, 0.0)      # the disc 0.225 m beyond the left edge, facing out
    assert check(sl, off, (0.0, -1.0, 0.0)).reason == ""          # turning on the spot
    out = check(sl, off, (1.0, 0.0, 1.0))                         # further out: no
    assert out.reason.startswith("safety:") and "geofence" in out.reason
    back = (5.0, 2.9, -math.pi / 2, 1.0)
    assert check(sl, back, (0.0, 0.0, 1.0)).reason == ""          # back onto the road
    assert check(sl, back, (-3.0, 0.0, 0.0), emergency=True).reason == ""


# the layer's state, command and pedestrians (predictions, discs grown by their uncertainty) on a
# tick of random-16, seed 18, with Guidance-MPCC: the robot at speed near the road's left edge,
# heading out, the planner turning back; a pedestrian walks towards the edge ahead of it
CROWD_STATE = (8.091, 2.169, 0.447, 2.559)
CROWD_CMD = (0.943, -0.375, 2.726)
CROWD_PEDS = Obstacles(4.6, np.array([
    [7.613, -1.504], [8.562, 0.253], [12.102, 0.706], [7.336, -0.155], [10.079, 1.731],
    [7.12, -0.248], [5.717, -0.069], [11.601, 0.188], [3.973, 0.182], [10.578, 0.989]]),
    np.array([[-0.341, -0.624], [-0.418, 0.502], [-0.684, -0.052], [0.667, -0.101],
              [-0.61, 0.322], [-0.402, -0.548], [0.303, 0.575], [-0.664, -0.248],
              [0.265, 0.707], [-0.635, 0.145]]), np.full(10, 0.327))


def _pedestrian_clearance_m(sl, state, accel_mps2, omega_radps, v_mps, peds, now_s):
    """Smallest centre distance minus both radii [m] over the horizon of an input held from
    state, the pedestrians moving (a robot at rest counts too)."""
    x, y, psi, v0 = state
    one = lambda z: np.array([z], float)
    xy, _ = sl.rollout(np.array([x, y, psi, v0, now_s]), v0, one(accel_mps2), one(omega_radps),
                       one(v_mps), one(np.inf), one(0.0), one(0.0))
    at = peds.positions_m[:, None, :] + peds.velocities_mps[:, None, :] * (
        now_s - peds.stamp_s + sl.times_s)[None, :, None]
    gap = np.linalg.norm(xy[0][None] - at, axis=2) - ROBOT.radius_m - peds.radii_m[:, None]
    return float(gap.min())


def test_no_braking_into_a_pedestrians_path_when_the_command_keeps_clearer():
    sl = layer()
    now_s = CROWD_PEDS.stamp_s
    d = check(sl, CROWD_STATE, CROWD_CMD, CROWD_PEDS, now_s=now_s)
    # the command held leaves the road; slowing down (to 0.8 of its speed, the yaw rate kept)
    # would keep the robot on it, but nearer the pedestrian walking towards the edge, about
    # the margin away
    slower = _pedestrian_clearance_m(sl, CROWD_STATE, ROBOT.accel_min_mps2, CROWD_CMD[1],
                                     0.8 * CROWD_CMD[2], CROWD_PEDS, now_s)
    assert slower < 0.06
    held = _pedestrian_clearance_m(sl, CROWD_STATE, *CROWD_CMD, CROWD_PEDS, now_s)
    assert held > slower + 0.05
    # so the layer lets the planner's command through, as it is
    assert d.reason == "" and d.unclear
    assert (d.accel_mps2, d.omega_radps, d.v_mps) == pytest.approx(CROWD_CMD)
    assert d.clearance_m == pytest.approx(held, abs=0.005)   # (between samples too)
    # ... but not towards a pedestrian: the same command with the pedestrian standing in the
    # robot's way is braked
    ahead = Obstacles(now_s, np.array([[9.6, 2.4]]), np.zeros((1, 2)), np.array([0.327]))
    assert check(sl, CROWD_STATE, CROWD_CMD, ahead, now_s=now_s).reason.startswith("safety:stop")


def test_polygon_geofence_and_static_obstacles():
    square = [[-1.0, -1.0], [10.0, -1.0], [10.0, 1.0], [-1.0, 1.0]]
    sl = SafetyLayer(SafetyConfig(geofence="polygon", geofence_polygon_m=square),
                     ROBOT, TICK_S, Geofence.polygon(square),
                     obstacles=(DiscObstacle(np.array([4.0, 0.0]), 0.5),))
    assert check(sl, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)).reason == ""
    d = check(sl, (0.0, 0.0, math.pi / 2, 2.0), (0.0, 0.0, 2.0))   # 0.675 m from the side
    assert "geofence" in d.reason
    d = check(sl, (2.5, 0.0, 0.0, 2.0), (0.0, 0.0, 2.0))             # the disc at x = 4
    assert d.reason.endswith(":obstacle")
    with pytest.raises(ConfigError, match="geofence_polygon_m"):
        load_config(safety={"geofence": "polygon"})


# -- raw detections ------------------------------------------------------------------------------
def test_detection_tracker_fits_position_and_velocity_over_its_window():
    tr = DetectionTracker(window_s=1.0)
    rng = np.random.default_rng(0)
    for k in range(31):                       # 1.5 s at 20 Hz, walking at (0.7, 0) m/s, noise 5 cm
        t = 0.05 * k
        xy = np.array([[2.0 + 0.7 * t, 1.0], [5.0, 5.0]]) + rng.normal(0, 0.05, (2, 2))
        tr.add(t, np.array([3, -1]), xy)
        if k == 5:                            # a quarter of a second seen: standing, averaged
            early = tr.obstacles(0.4)
            assert early.velocities_mps[0].tolist() == [0.0, 0.0]
            assert early.positions_m[0] == pytest.approx([2.0 + 0.7 * 0.125, 1.0], abs=0.05)
    obs = tr.obstacles(0.4)
    assert obs.stamp_s == pytest.approx(1.5) and obs.count == 2
    assert obs.velocities_mps[0] == pytest.approx([0.7, 0.0], abs=0.1)
    assert obs.positions_m[0] == pytest.approx([2.0 + 0.7 * 1.5, 1.0], abs=0.05)
    assert obs.velocities_mps[1].tolist() == [0.0, 0.0]        # no id: standing, as detected
    assert obs.positions_m[1].tolist() == tr._positions[1].tolist()
    tr.add(0.5, np.array([3]), np.array([[0.0, 0.0]]))         # out of order: ignored
    assert tr.stamp_s == pytest.approx(1.5)


# -- in the bridge node --------------------------------------------------------------------------
# the benchmark's road as a mission, ended 'pass' (no speed cap towards its end)
ROAD_MISSION = Mission(stamp_s=0.0, id="road", kind="path", waypoints_m=ROAD, road_width_m=6.0,
                       end="pass")


class Rig:
    """A bridge node on a Bus given `mission` at its first tick (t = 0)."""

    def __init__(self, mission: Mission | None = ROAD_MISSION, **overrides):
        self.bus = Bus(through_codec=True)
        self.node = build_node(**overrides)
        self.ctx = BusContext(self.node, self.bus)
        self.states: list[RobotState] = []
        self.bus.subscribe(keys.ROBOT_STATE, self.states.append)
        if mission is not None:
            self.bus.publish(keys.MISSION_GOAL, mission)
        self.k = 0

    def step(self, cmd: dict, ped_xy=None, predictions=True, detections=True) -> RobotState:
        t = self.k * TICK_S
        self.bus.publish(keys.ROBOT_CMD, VelocityCommand(stamp_s=t, **cmd))
        if ped_xy is not None and self.k % 2 == 0:
            p = np.asarray(ped_xy, float).reshape(-1, 2)
            if detections:
                self.bus.publish(keys.PEDS_DETECTIONS, PedestrianDetections(
                    stamp_s=t, ids=np.arange(len(p)), positions_m=p))
            if predictions:
                self.bus.publish(keys.PEDS_PREDICTIONS, PedestrianPredictions(
                    stamp_s=t, dt_s=0.05, radius_m=R_PED, ids=np.arange(len(p)),
                    positions_m=np.repeat(p[:, None, :], 41, axis=1),
                    velocities_mps=np.zeros_like(p), covariances_m2=np.zeros((len(p), 41, 2, 2))))
        self.ctx.tick(t)
        self.k += 1
        return self.states[-1]


FULL_SPEED = dict(v_mps=3.0, omega_radps=0.0, accel_mps2=2.0)


@pytest.mark.parametrize("predictions", [True, False])
def test_bridge_stops_short_of_a_pedestrian_from_predictions_or_detections(predictions):
    rig = Rig()
    ped = np.array([7.0, 0.0])
    for _ in range(8 * 50):
        s = rig.step(FULL_SPEED, ped, predictions=predictions)
        assert math.hypot(s.x_m - ped[0], s.y_m - ped[1]) - ROBOT.radius_m - R_PED > 0.0
    assert s.v_mps == 0.0 and s.safety_interventions > 0
    extra = rig.node.diagnostics_extra()
    assert extra["safety_source"] == ("predictions" if predictions else "detections")
    assert extra["safety_interventions"] == s.safety_interventions
    assert any(st.safety_reason.endswith(":pedestrian") for st in rig.states)


NOISY_SEEDS = range(12)


def at_a_standing_pedestrian(seed: int, rest_s: float = 2.0, total_s: float = 6.0,
                             ped_xy=(6.0, 0.0), omega_radps: float = 0.0) -> tuple[float, Rig]:
    """The bridge node with the real predictor (filterpy) on detections of a pedestrian standing
    at ped_xy [m] with the scenarios' 0.05 m noise (noise from `seed`): at rest for rest_s [s]
    while the track settles, then full speed (yaw rate omega_radps) until total_s [s]. The
    smallest true clearance [m] and the rig (docs/results/safety_2026-12-23/standing_noisy.py
    runs it over more seeds)."""
    from services.predictor.config import load_config as predictor_config
    from services.predictor.core import Predictor
    ped = np.asarray(ped_xy, float)
    rng = np.random.default_rng(seed)
    rig, predictor = Rig(), Predictor(predictor_config())
    near = math.inf
    for k in range(int(round(total_s / TICK_S))):
        t = k * TICK_S
        if k % 2 == 0:   # the detector's 20 Hz ... near enough: every other 50 Hz tick
            det = PedestrianDetections(stamp_s=t, ids=np.array([7]),
                                       positions_m=ped[None] + rng.normal(0.0, 0.05, (1, 2)))
            rig.bus.publish(keys.PEDS_DETECTIONS, det)
            rig.bus.publish(keys.PEDS_PREDICTIONS, predictor.step(det, t))
        s = rig.step(dict(FULL_SPEED, omega_radps=omega_radps) if t >= rest_s
                     else dict(v_mps=0.0, omega_radps=0.0, accel_mps2=0.0))
        near = min(near, math.hypot(s.x_m - ped[0], s.y_m - ped[1]) - ROBOT.radius_m - R_PED)
    return near, rig


def test_bridge_stops_short_of_a_standing_pedestrian_through_the_predictors_noisy_estimates():
    """The predictor (filterpy) tracking a standing pedestrian from detections with the scenarios'
    0.05 m noise estimates it walking at a few cm/s; carried over the horizon, that velocity let
    the robot brake to rest short of where the pedestrian was thought to be going, not of where
    it stood: the robot at full speed straight at it touched it on 5 of 20 seeds. The layer now
    counts a pedestrian estimated slower than walking_speed_mps also as standing."""
    worst = []
    for seed in NOISY_SEEDS:
        near, rig = at_a_standing_pedestrian(seed)
        assert rig.node.safety_source == "predictions"
        # held in front of it, or turned aside as it braked and driven on past it
        assert any(st.safety_reason.endswith(":pedestrian") for st in rig.states)
        worst.append(near)
    assert min(worst) > 0.0, [round(w, 3) for w in worst]


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_watchdog_braking_heading_for_the_edge_keeps_the_disc_on_the_road(side):
    """No command (the planner gone quiet) while the robot heads for the road's edge at full
    speed: braking straight would take its disc 0.2 m over the edge; the watchdog still brakes
    at once and to rest as soon, only steering away from the edge as it does."""
    rig = Rig(start_y_m=side * 1.9, start_heading_rad=side * 0.7, start_v_mps=3.0)
    straight = SimulatedRobot(ROBOT, 0.0, side * 1.9, side * 0.7, 3.0)
    while straight.v_mps > 0.0:
        straight.apply(ROBOT.brake_accel_mps2, 0.0, emergency=True)
        straight.step(TICK_S)
    assert abs(straight.y_m) + ROBOT.radius_m - 3.0 > 0.15    # what braking straight does
    steps = []
    for _ in range(100):
        rig.ctx.tick(rig.k * TICK_S)
        rig.k += 1
        steps.append(rig.states[-1])
    s = steps[-1]
    assert all(st.watchdog_braking and st.applied_accel_mps2 == ROBOT.brake_accel_mps2
               for st in steps if st.v_mps > 0.0) and s.v_mps == 0.0
    assert max(abs(st.y_m) for st in steps) + ROBOT.radius_m < 3.0
    assert any(st.safety_reason == "safety:stop:geofence" for st in steps)
    # as soon at rest as braking straight (one tick of the integration's rounding)
    assert sum(st.v_mps > 0.0 for st in steps) <= 3.0 / abs(ROBOT.brake_accel_mps2) / TICK_S + 1


def test_bridge_without_pedestrian_news_keeps_the_geofence():
    rig = Rig()
    for _ in range(6 * 50):
        s = rig.step(dict(FULL_SPEED, omega_radps=1.0))
        assert abs(s.y_m) + ROBOT.radius_m < 3.0
    assert rig.node.safety_source == "none" and s.safety_interventions > 0


def test_bridge_geofence_is_the_active_missions_road():
    # a 2 m wide road: the disc stays within 1 m of the mission's path, not the world's 3 m
    narrow = Mission(stamp_s=0.0, id="narrow", kind="path", waypoints_m=ROAD, road_width_m=2.0,
                     end="pass")
    rig = Rig(mission=narrow)
    ys = [rig.step(dict(FULL_SPEED, omega_radps=1.0)).y_m for _ in range(4 * 50)]
    assert max(abs(y) for y in ys) + ROBOT.radius_m < 1.0
    assert max(ys) + ROBOT.radius_m > 0.9              # it did drive up to that edge
    assert rig.states[-1].safety_interventions > 0


@pytest.mark.parametrize("wire", [False, True])
def test_bridge_keeps_off_the_static_obstacles_it_is_given(wire):
    rig = Rig()
    disc = DiscObstacle(np.array([6.0, 0.0]), 0.5)
    rig.node.set_obstacles([disc.to_wire()] if wire else (disc,))
    for _ in range(5 * 50):
        s = rig.step(FULL_SPEED)
        assert math.hypot(s.x_m - 6.0, s.y_m) - 0.5 - ROBOT.radius_m > 0.0
    assert s.v_mps == 0.0
    assert any(st.safety_reason.endswith(":obstacle") for st in rig.states)
    rig.node.set_obstacles([{"disc": [1.0, 2.0]}])     # malformed: left out, counted
    assert rig.node.obstacles_invalid == 1 and rig.node.safety.obstacles == ()


def test_bridge_keeps_off_the_static_obstacles_of_its_mission():
    """The obstacles come with the mission (Mission.obstacles, as a scenario gives them)."""
    pillar = DiscObstacle(np.array([6.0, 0.0]), 0.5)
    rig = Rig(mission=Mission(stamp_s=0.0, id="pillar", kind="path", waypoints_m=ROAD,
                              road_width_m=6.0, end="pass", obstacles=[pillar.to_wire()]))
    for _ in range(5 * 50):
        s = rig.step(FULL_SPEED)
        assert math.hypot(s.x_m - 6.0, s.y_m) - 0.5 - ROBOT.radius_m > 0.0
    assert len(rig.node.safety.obstacles) == 1 and s.v_mps == 0.0


def test_bridge_zero_interventions_on_an_empty_road_and_unchanged_inputs():
    rig = Rig()
    for k in range(5 * 50):
        cmd = dict(v_mps=2.0, omega_radps=0.0, accel_mps2=2.0 if k < 50 else 0.0)
        s = rig.step(cmd, ped_xy=[[12.0, 2.9]] if k % 2 else None)
        assert s.safety_reason == "" and s.applied_accel_mps2 == cmd["accel_mps2"]
    assert s.safety_interventions == 0 and rig.node.ticks == 250


def test_safety_off_applies_the_command_as_before():
    rig = Rig(safety={"enabled": False})
    assert {i.key for i in rig.node.inputs} == {keys.ROBOT_CMD, keys.MISSION_GOAL}
    for _ in range(3 * 50):
        s = rig.step(dict(FULL_SPEED, omega_radps=1.0))
    assert s.safety_interventions == 0 and s.applied_omega_radps == 1.0
    assert rig.node.diagnostics_extra()["safety_enabled"] is False


def test_robot_state_carries_the_safety_fields_on_the_wire():
    s = RobotState(1.0, 0.0, 0.0, 0.0, 0.0, safety_reason="safety:stop:pedestrian",
                   safety_interventions=4)
    back = codec.decode(codec.encode(s), expected=RobotState)
    assert (back.safety_reason, back.safety_interventions) == ("safety:stop:pedestrian", 4)
    assert RobotState.SCHEMA_VERSION == 2


def test_safety_section_loads_with_units_and_is_checked():
    cfg = load_config()
    assert cfg.safety.enabled and cfg.safety.horizon_s == 1.0 and cfg.safety.stop_margin_m == 0.05
    with pytest.raises(ConfigError, match="safety.horizon_s"):
        load_config(safety={"horizon_s": 0.0})
    with pytest.raises(ConfigError, match="safety.speed_factors"):
        load_config(safety={"speed_factors": [0.2, 0.5]})


# -- in the lockstep simulation and the monitor ----------------------------------------------
def _standing_scenario(x_m, y_m):
    from sim.scenarios import scenario_from_dict
    return scenario_from_dict({"name": "standing", "detection_noise_std_m": 0.0,
                               "pedestrians": [{"start": [x_m, y_m], "goal": [x_m, y_m],
                                                "speed_mps": 0.0}]})


def test_lockstep_counts_interventions_and_the_layer_keeps_a_blind_controller_clear():
    from sim.lockstep import SimOptions, run_once

    # `straight` (pure pursuit, blind to pedestrians) drives into a pedestrian 0.6 m off the
    # line: the bridge's layer stops it short; one 0.7 m off is passed with no intervention
    into, _ = run_once(_standing_scenario(10.0, 0.6), "straight", 0,
                       options=SimOptions(oracle_predictions=True))
    assert not into.record.collided and into.record.min_clearance_m > 0.0
    assert 0 < into.record.safety_ticks <= into.record.bridge_ticks
    past, _ = run_once(_standing_scenario(10.0, 0.7), "straight", 0,
                       options=SimOptions(oracle_predictions=True))
    assert past.record.safety_ticks == 0 and past.record.bridge_ticks > 0
    assert past.record.to_dict()["safety_ticks"] == 0


def test_monitor_shows_the_bridges_safety_figures():
    from cli.monitor import MonitorState, render_table
    from common.messages import ServiceDiagnostics

    extra = build_node().diagnostics_extra() | {"safety_reason": "safety:stop:pedestrian",
                                                "safety_interventions": 12, "safety_stops": 3,
                                                "safety_yields": 5}
    diag = ServiceDiagnostics(1.0, "robot_bridge", "h", 1, 50.0, 50.0, 50, 0, 0.4, 0.4, 0.5,
                              0.9, 0, {}, extra)
    state = MonitorState("gmpcc")
    state.update([("gmpcc/alive/robot_bridge", True, 0.0)],
                 [("gmpcc/diag/robot_bridge", codec.encode(diag), 0.0)])
    snap = state.snapshot()["services"]["robot_bridge"]["safety"]
    assert snap["reason"] == "safety:stop:pedestrian" and snap["interventions"] == 12
    assert snap["yields"] == 5
    text = render_table(state.snapshot())
    assert "safety on" in text and "12 ticks intervened (3 braking)" in text
    assert "5 yielded to the planner" in text
