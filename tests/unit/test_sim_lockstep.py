"""The lockstep simulation: collisions by a hand-made case, determinism, clock, recording."""
import numpy as np
import pytest

from sim.lockstep import LockstepSim, SimOptions, run_once
from sim.methods import Planners
from sim.metrics import SUCCESS
from sim.scenarios import load_scenario, scenario_from_dict


def _standing(x_m, y_m):
    """A pedestrian standing still at (x, y), no sensor noise: the robot of `straight` drives
    along y = 0 exactly (pure pursuit of the straight road from heading 0)."""
    return scenario_from_dict({"name": "standing", "detection_noise_std_m": 0.0,
                               "pedestrians": [{"start": [x_m, y_m], "goal": [x_m, y_m],
                                                "speed_mps": 0.0}]})


def test_no_collision_at_clearance_0_075():
    # centre distance at closest approach 0.7 m: clearance 0.7 - 0.625 = 0.075 m
    result, _ = run_once(_standing(10.0, 0.7), "straight", 0, options=SimOptions(oracle_predictions=True))
    rec = result.record
    assert rec.outcome == SUCCESS
    assert not rec.collided and rec.collision_steps == 0
    assert rec.min_clearance_m == pytest.approx(0.075, abs=1e-3)
    assert np.allclose(result.robot_states[:, 1], 0.0)


def test_collision_when_centres_closer_than_radii():
    # 0.6 m lateral offset < 0.625: overlap from x = 10 - sqrt(0.625^2 - 0.6^2) = 9.825 m
    # (the robot bridge's safety layer, which would stop the robot short of it, is off: this
    # is about how the simulation judges a collision)
    result, _ = run_once(_standing(10.0, 0.6), "straight", 0, options=SimOptions(oracle_predictions=True),
                         overrides={"robot_bridge": {"safety": {"enabled": False}}})
    rec = result.record
    assert rec.collided and rec.collision_steps > 0
    assert rec.min_clearance_m == pytest.approx(-0.025, abs=1e-3)
    k = int(np.searchsorted(result.times_s, rec.first_collision_s))
    assert result.robot_states[k, 0] == pytest.approx(9.825, abs=0.03)   # one step at <= 3 m/s
    assert result.robot_states[k - 1, 0] < 9.825
    assert rec.outcome == SUCCESS          # the run goes on after a collision


def test_same_seed_same_metrics_whatever_ran_before():
    scenario = load_scenario("random-8")
    sim = LockstepSim(scenario, "straight")   # Kalman predictor, detection noise
    a = sim.run(3).record
    sim.run(4)
    b = sim.run(3).record
    fresh = LockstepSim(scenario, "straight").run(3).record
    for r in (b, fresh):
        assert (r.outcome, r.duration_s, r.min_clearance_m, r.collision_steps) == \
               (a.outcome, a.duration_s, a.min_clearance_m, a.collision_steps)
    other = sim.run(5).record
    assert other.min_clearance_m != a.min_clearance_m


def test_clock_rates_and_time_limit():
    scenario = scenario_from_dict({"name": "short", "time_limit_s": 2.0})
    sim = LockstepSim(scenario, "straight", options=SimOptions(oracle_predictions=True))
    result = sim.run(0)
    # the bridge runs at 50 Hz, detections/planner at 20 Hz: base step 0.01 s
    assert result.step_s == pytest.approx(0.01)
    assert result.record.outcome == "timeout"
    assert result.times_s[-1] == pytest.approx(2.0)
    assert result.compute_ms["straight"].size == 40    # 20 Hz over [0, 2)
    assert result.ped_positions_m.shape == (result.times_s.size, 0, 2)


def test_through_codec_gives_the_same_run():
    scenario = load_scenario("random-4")
    plain = run_once(scenario, "straight", 1)[0].record
    coded = run_once(scenario, "straight", 1, options=SimOptions(through_codec=True))[0].record
    assert (coded.duration_s, coded.min_clearance_m) == (plain.duration_s, plain.min_clearance_m)


def test_scenario_path_and_road_reach_the_planners():
    scenario = scenario_from_dict({"name": "bent", "reference_path": [[0, 0], [10, 0], [20, 5]],
                                   "road_width_m": 4.0})
    result, sim = run_once(scenario, "straight", 0, options=SimOptions(oracle_predictions=True))
    assert result.record.outcome == SUCCESS
    assert result.road_width_m == 4.0
    assert result.robot_states[-1, 1] > 3.0      # followed the bend
    assert sim.nodes["robot_bridge"].path.road_width_m == 4.0


def test_planners_reused_with_reset():
    from common.config import WorldConfig
    planners = Planners("straight", WorldConfig())
    node = planners.nodes[0]
    sim = LockstepSim(load_scenario("random-4"), "straight", planners=planners)
    sim.run(0)
    sim.run(1)
    assert planners.nodes[0] is node     # it has reset(): built once


@pytest.mark.parametrize("obstacle, gap_m", [
    ({"disc": [10.0, 0.6], "radius_m": 0.3}, -0.025),                       # overlaps by 2.5 cm
    ({"polygon": [[9.0, 0.4], [11.0, 0.4], [11.0, 1.0], [9.0, 1.0]]}, 0.075),  # 7.5 cm beside it
])
def test_a_static_obstacle_collision_is_the_robots_disc_overlapping_it(obstacle, gap_m):
    # the judge's test: the bridge's safety layer, which would stop `straight` short of the
    # disc, is off
    sc = scenario_from_dict({"name": "one-obstacle", "obstacles": [obstacle]})
    result, _ = run_once(sc, "straight", 0, options=SimOptions(oracle_predictions=True),
                         overrides={"robot_bridge": {"safety": {"enabled": False}}})
    rec = result.record
    assert np.allclose(result.robot_states[:, 1], 0.0)
    assert rec.min_obstacle_clearance_m == pytest.approx(gap_m, abs=1e-4)   # states 0.05 s apart
    assert rec.obstacle_collision == (gap_m < 0) and not rec.collided
    assert rec.outcome == SUCCESS         # the run goes on, as for a pedestrian collision


def test_guidance_mpcc_drives_through_the_pillar_scenario_without_touching_an_obstacle():
    """tests/system/pillars.yaml (a pillar on the centre line, a box at the edge, 8 random
    pedestrians) through the codec: the obstacles travel in the mission and the path."""
    sc = load_scenario("tests/system/pillars.yaml")
    result, sim = run_once(sc, "guidance", 0, options=SimOptions(through_codec=True))
    sim.close()
    rec = result.record
    assert rec.outcome == SUCCESS and not rec.obstacle_collision
    assert rec.min_obstacle_clearance_m > 0.0
    # it went round the pillar, not through: beside x = 8 it was off the centre line
    xs = result.robot_states[:, 0]
    assert abs(result.robot_states[np.argmin(np.abs(xs - 8.0)), 1]) > 0.4 + 0.325
    print(f"pillars-8 seed 0: {rec.duration_s} s, least obstacle gap {rec.min_obstacle_clearance_m:.3f} m")
def _pedestrian_in_the_way(robot_seen: bool):
    """One social-force pedestrian walking down the robot's line towards it, no noise."""
    return scenario_from_dict({
        "name": "meet", "detection_noise_std_m": 0.0, "pedestrian_model": "social_force",
        "social_force": {"robot_seen": robot_seen}, "walls": True,
        "pedestrians": [{"start": [12.0, 0.1], "goal": [-18.0, 0.1], "speed_mps": 1.3}]})


def test_social_force_pedestrians_react_to_the_simulated_robot():
    # `straight` drives down y = 0 at 2 m/s blind to pedestrians: a pedestrian who sees the
    # robot steps aside (at most grazing it), one who does not walks into it (the robot's state
    # reaches the model each step); the bridge's safety layer, which would stop the robot, is off
    off = {"robot_bridge": {"safety": {"enabled": False}}}
    seen, _ = run_once(_pedestrian_in_the_way(True), "straight", 0,
                       options=SimOptions(oracle_predictions=True), stop_at_s=8.0, overrides=off)
    blind, _ = run_once(_pedestrian_in_the_way(False), "straight", 0,
                        options=SimOptions(oracle_predictions=True), stop_at_s=8.0, overrides=off)
    assert blind.record.collided and np.allclose(blind.ped_positions_m[:, 0, 1], 0.1, atol=1e-3)
    assert blind.record.min_clearance_m < -0.4
    assert seen.record.min_clearance_m > -0.1
    assert np.abs(seen.ped_positions_m[:, 0, 1]).max() > 0.5


def test_corridor_runs_with_the_kalman_predictor():
    result, _ = run_once(load_scenario("corridor-4"), "lmpcc", 0, stop_at_s=3.0)
    assert result.ped_positions_m.shape[1] == 4
    assert result.robot_states[-1, 0] > 2.0     # the robot got going along the corridor
