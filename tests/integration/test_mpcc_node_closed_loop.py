"""The MPCC node in a closed loop on the in-process bus, every message through the codec:
random-4 with oracle constant-velocity predictions, the simulated robot integrating the commands.
Also: predictions that stop arriving cap the speed (the fault-test safety behaviour)."""
from __future__ import annotations

import numpy as np

from common import keys
from common.config import WorldConfig
from common.geometry import Polyline
from common.messages import PedestrianPredictions, ReferencePath
from common.runtime.node import Bus, BusContext
from sim.scenarios import load_scenario
from services.mpcc.node import build_node
from services.robot_bridge.config import RobotBridgeConfig
from services.robot_bridge.sim_robot import SimulatedRobot

H = 0.05


def run(seed: int, drop_predictions_after_s: float | None = None, t_max_s: float = 30.0):
    world = WorldConfig()
    scenario = load_scenario("random-4")
    peds = scenario.instantiate(seed)
    node = build_node(world=world)
    bus = Bus(through_codec=True)
    cmds, plans = [], []
    bus.subscribe(keys.ROBOT_CMD, cmds.append)
    bus.subscribe(keys.MPCC_PLAN, plans.append)
    ctx = BusContext(node, bus)
    robot = SimulatedRobot(world.robot)
    bridge = RobotBridgeConfig()   # the bridge's rule for the emergency deceleration
    path = ReferencePath(0.0, scenario.road_width_m, world.v_ref_mps, scenario.waypoints_m)
    poly = Polyline(scenario.waypoints_m)
    bus.publish(keys.PATH_REFERENCE, path)
    t, min_clear, speeds = 0.0, np.inf, []
    d_need = world.robot.radius_m + world.pedestrian_radius_m
    while t < t_max_s:
        bus.publish(keys.ROBOT_STATE, robot.state(t))
        pos = peds.futures(t, H, 120)
        min_clear = min(min_clear, float(np.min(np.linalg.norm(pos[:, 0] - [robot.x_m, robot.y_m], axis=1)) - d_need))
        if drop_predictions_after_s is None or t < drop_predictions_after_s:
            bus.publish(keys.PEDS_PREDICTIONS, PedestrianPredictions(
                t, H, world.pedestrian_radius_m, np.arange(peds.count), pos, peds.velocities_mps.copy(),
                np.zeros((peds.count, pos.shape[1], 2, 2))))
        ctx.tick(t)
        c = cmds[-1]
        robot.apply(c.accel_mps2, c.omega_radps, emergency=bridge.allows_emergency(c.status))
        robot.step(H)
        speeds.append(robot.v_mps)
        t += H
        if poly.past_end(np.array([robot.x_m, robot.y_m])):
            return True, t, min_clear, node, cmds, speeds
    return False, t, min_clear, node, cmds, speeds


def test_random4_closed_loop_through_the_codec_reaches_the_goal_without_collision():
    for seed in (0,):
        ok, t, min_clear, node, cmds, _ = run(seed)
        assert ok, f"seed {seed}: timeout"
        assert min_clear >= 0.0, f"seed {seed}: clearance {min_clear}"
        assert all(np.isfinite([c.v_mps, c.omega_radps, c.accel_mps2]).all() for c in cmds)
        assert [c.seq for c in cmds] == sorted(c.seq for c in cmds)
        extra = node.diagnostics_extra()
        assert extra["method"] == "lmpcc" and extra["planned_count"] == len(cmds)


def test_lost_predictions_slow_the_robot_down():
    """Predictions stop at t = 2 s: the robot, at its preferred speed by then, keeps it until they
    are older than predictions_max_age_s, then decelerates at most at accel_min down to
    unknown_speed_mps and drives on at that speed (not stopped)."""
    drop_s = 2.0
    ok, t, _, node, cmds, speeds = run(0, drop_predictions_after_s=drop_s, t_max_s=5.0)
    cfg, world = node.core.config, WorldConfig()
    cap, decel = cfg.unknown_speed_mps, abs(world.robot.accel_min_mps2)
    v = np.array(speeds)
    times = H * np.arange(1, v.size + 1)               # speeds[i]: after the step ending at t
    assert node.diagnostics_extra()["peds_unknown"] is True
    # moving first: close to the preferred speed when the predictions stop
    v_drop = float(v[np.searchsorted(times, drop_s - 1e-9)])
    assert v_drop >= 0.8 * world.v_ref_mps, v_drop
    # no braking until the predictions are too old (one control step of slack)
    unknown_s = drop_s + cfg.predictions_max_age_s
    assert v[(times > drop_s) & (times <= unknown_s)].min() >= v_drop - decel * H - 1e-6
    # at the cap within the braking time the design gives, plus two control steps
    capped_by_s = unknown_s + (v_drop - cap) / decel + 2 * H
    after = v[times >= capped_by_s]
    assert after.size >= 20
    assert after.max() <= cap + 1e-6, np.round(after, 3)
    # and still driving at it: the last second within 2 cm/s of the cap
    assert np.all(np.abs(v[times >= times[-1] - 1.0] - cap) <= 0.02), np.round(v[-20:], 3)
