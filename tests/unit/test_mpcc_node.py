"""The MPCC node on the in-process bus: inputs, outputs, diagnostics, no transport."""
from __future__ import annotations

import numpy as np

from common import keys
from common.messages import PedestrianPredictions, ReferencePath, RobotState
from common.runtime.node import Bus, BusContext
from services.mpcc.node import build_node


def empty_predictions(t_s: float) -> PedestrianPredictions:
    """A live predictor's "no pedestrians" (count 0, stamped now)."""
    return PedestrianPredictions(stamp_s=t_s, dt_s=0.05, radius_m=0.3, ids=np.zeros(0, np.int64),
                                 positions_m=np.zeros((0, 121, 2)), velocities_mps=np.zeros((0, 2)),
                                 covariances_m2=np.zeros((0, 121, 2, 2)))


ROAD = ReferencePath(stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0,
                     waypoints_m=np.array([[0.0, 0.0], [25.0, 0.0]]))


def test_node_publishes_nothing_without_state_then_plans():
    node = build_node()
    bus = Bus(through_codec=True)
    got = {"cmd": [], "plan": []}
    bus.subscribe(keys.ROBOT_CMD, got["cmd"].append)
    bus.subscribe(keys.MPCC_PLAN, got["plan"].append)
    ctx = BusContext(node, bus)
    ctx.tick(0.0)
    assert got["cmd"] == [] and got["plan"] == []
    assert node.diagnostics_extra()["status"] == "no-state"
    bus.publish(keys.ROBOT_STATE, RobotState(0.0, 0.0, 0.0, 0.0, 0.5))
    bus.publish(keys.PEDS_PREDICTIONS, empty_predictions(0.05))     # an empty road
    ctx.tick(0.05)
    assert got["cmd"] == [] and got["plan"] == []                   # no mission: no path
    assert node.diagnostics_extra()["status"] == "no-path"
    bus.publish(keys.PATH_REFERENCE, ROAD)
    ctx.tick(0.05)
    assert len(got["cmd"]) == 1 and len(got["plan"]) == 1
    cmd, plan = got["cmd"][0], got["plan"][0]
    assert cmd.status == "ok" and cmd.accel_mps2 > 0 and np.isfinite(cmd.v_mps)
    assert plan.states.shape == (41, 5) and plan.inputs.shape == (40, 2)
    extra = node.diagnostics_extra()
    assert extra["method"] == "lmpcc" and extra["status"] == "ok"
    assert extra["solve_ms"] > 0 and extra["guidance_age_s"] == -1.0
    assert extra["peds_unknown"] is False
    assert node.rate_hz == 20.0


def test_node_without_predictions_caps_the_speed():
    """No predictions received yet (predictor or detector not up): pedestrians unknown."""
    node = build_node()
    bus = Bus(through_codec=True)
    cmds = []
    bus.subscribe(keys.ROBOT_CMD, cmds.append)
    ctx = BusContext(node, bus)
    bus.publish(keys.ROBOT_STATE, RobotState(0.0, 0.0, 0.0, 0.0, 0.5))
    bus.publish(keys.PATH_REFERENCE, ROAD)
    ctx.tick(0.05)
    assert len(cmds) == 1 and cmds[0].status == "ok"
    assert cmds[0].accel_mps2 < 0          # 0.5 m/s is above the 0.25 m/s cap: slowing down
    assert node.diagnostics_extra()["peds_unknown"] is True


def test_node_overrides_and_bad_override():
    import pytest
    from common.config import ConfigError
    node = build_node(solver="sqp", rate_hz=10.0)
    assert node.rate_hz == 10.0 and node.config.solver == "sqp"
    with pytest.raises(ConfigError, match="max_pedestrians"):
        build_node(max_pedestrians=-1)


def test_node_builds_the_obstacle_problem_at_start_and_plans_around_a_box():
    """The service builds the problem with static half-spaces when it starts (not mid-mission),
    and a path with a box across its centre line gets a plan that bends round it."""
    from dataclasses import replace

    from common.world import clearance_m, parse_obstacles
    node = build_node()
    assert node.core._static_solver is not None
    assert build_node(static_obstacle_slots=0).core._static_solver is None
    box = [{"polygon": [[3.0, -0.5], [4.0, -0.5], [4.0, 0.5], [3.0, 0.5]]}]
    bus = Bus(through_codec=True)
    plans = []
    bus.subscribe(keys.MPCC_PLAN, plans.append)
    ctx = BusContext(node, bus)
    bus.publish(keys.PATH_REFERENCE, replace(ROAD, obstacles=box))
    for k in range(3):
        bus.publish(keys.ROBOT_STATE, RobotState(0.05 * k, 0.0, 0.0, 0.0, 2.0))
        bus.publish(keys.PEDS_PREDICTIONS, empty_predictions(0.05 * k))
        ctx.tick(0.05 * k)
    states = plans[-1].states
    assert plans[-1].status == "ok"
    assert states[-1, 0] > 3.0 and states[-1, 1] > 0.5 + 0.325   # beside the box, on its left
    assert clearance_m(parse_obstacles(box), states[:, :2], 0.325).min() > 0.0
