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
