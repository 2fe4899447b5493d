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
    ok, t, _, node, cmds, speeds = run(0, drop_predictions_after_s=2.0, t_max_s=5.0)
    assert node.diagnostics_extra()["peds_unknown"] is True
    assert max(speeds[-20:]) <= node.core.config.unknown_speed_mps + 1e-6
