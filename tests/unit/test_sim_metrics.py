"""Metrics of EXPERIMENTS.md against hand-computed numbers."""
import math

import numpy as np
import pytest

from sim.lockstep import base_step_s
from sim.metrics import (ERROR, SUCCESS, TIMEOUT, RunRecord, aggregate, clearances_m,
                                is_collision, timing_stats)


def test_clearance_and_collision_by_hand():
    # robot at the origin (r 0.325), pedestrians (r 0.3) at distance 0.7, 0.6 and 5 (3-4-5)
    c = clearances_m(np.zeros(2), np.array([[0.7, 0.0], [0.0, -0.6], [3.0, 4.0]]), 0.325, 0.3)
    assert c == pytest.approx([0.075, -0.025, 4.375])
    assert is_collision(c)
    assert not is_collision(c[[0, 2]])
    # touching exactly is not an overlap: "centre distance < 0.325 + 0.3"
    assert not is_collision(clearances_m(np.zeros(2), np.array([[0.625, 0.0]]), 0.325, 0.3))
    assert not is_collision(np.zeros(0))


def test_timing_stats_by_hand():
    s = timing_stats([1.0, 2.0, 3.0, 4.0, 10.0])
    assert s["mean"] == pytest.approx(4.0)
    assert s["std"] == pytest.approx(math.sqrt((9 + 4 + 1 + 0 + 36) / 5))
    assert s["p50"] == pytest.approx(3.0)
    assert s["p95"] == pytest.approx(4.0 + 0.8 * 6.0)   # linear between the 4th and 5th
    assert s["max"] == 10.0 and s["count"] == 5
    assert timing_stats([])["count"] == 0


def test_aggregate_by_hand():
    records = [
        RunRecord(0, SUCCESS, 12.0, 0.50, False),
        RunRecord(1, SUCCESS, 14.0, -0.10, True, 3.0, 4),
        RunRecord(2, TIMEOUT, None, 0.20, False),
        RunRecord(3, TIMEOUT, None, -0.05, True, 7.0, 1),
        RunRecord(4, ERROR, None, float("nan"), False, error="boom"),
    ]
    m = aggregate(records, {"mpcc": [np.array([1.0, 3.0]), np.array([2.0])], "guidance": []})
    assert m["runs"] == 5
    assert m["collision_runs"] == 2
    assert m["timeouts"] == 2
    assert m["errors"] == 1
    assert m["finished"] == 2
    assert m["task_duration_s"]["mean"] == pytest.approx(13.0)
    assert m["task_duration_s"]["std"] == pytest.approx(1.0)      # population std of 12, 14
    assert m["min_clearance_m"] == pytest.approx(-0.10)
    assert m["min_clearance_m_mean"] == pytest.approx((0.5 - 0.1 + 0.2 - 0.05) / 4)
    assert m["compute_ms"]["mpcc"]["mean"] == pytest.approx(2.0)
    assert m["compute_ms"]["mpcc"]["max"] == 3.0
    assert m["compute_ms"]["guidance"]["count"] == 0
    assert len(m["compute_ms_quantiles"]["mpcc"]) == 51
    assert records[4].to_dict()["min_clearance_m"] is None   # JSON has no NaN


def test_aggregate_without_finished_runs():
    m = aggregate([RunRecord(0, TIMEOUT, None, 1.0, False)], {})
    assert m["task_duration_s"] == {"mean": None, "std": None, "median": None}


def test_base_step_is_gcd_of_periods_capped():
    assert base_step_s([20.0, 50.0], 0.05) == pytest.approx(0.01)
    assert base_step_s([20.0], 0.05) == pytest.approx(0.05)
    assert base_step_s([10.0], 0.05) == pytest.approx(0.05)
    assert base_step_s([5.0], 0.05) == pytest.approx(0.05)     # 0.2 / 4
    assert base_step_s([3.0], 0.05) == pytest.approx(1 / 21)   # 1/3 split in 7 steps of 0.0476
    assert base_step_s([20.0, 15.0], 0.05) == pytest.approx(1 / 60)


def test_aggregate_counts_obstacle_collision_runs_and_the_record_says_so():
    recs = [RunRecord(0, SUCCESS, 12.0, 0.2, False, obstacle_collision=True,
                      min_obstacle_clearance_m=-0.01),
            RunRecord(1, SUCCESS, 12.5, 0.3, False, min_obstacle_clearance_m=0.2),
            RunRecord(2, SUCCESS, 13.0, 0.3, False)]
    agg = aggregate(recs, {})
    assert agg["obstacle_collision_runs"] == 1 and agg["collision_runs"] == 0
    d = [r.to_dict() for r in recs]
    assert d[0]["obstacle_collision"] is True and d[0]["min_obstacle_clearance_m"] == -0.01
    assert d[2]["min_obstacle_clearance_m"] is None          # no obstacles: JSON null
def test_corridor_metrics_by_hand():
    # clearances 0.5, -0.03 (a graze), -0.06 (severe), 0.2; durations 12, 14, 13 and a timeout
    records = [
        RunRecord(0, SUCCESS, 12.0, 0.50, False, intimate_s=0.0, personal_s=1.0,
                  path_length_m=25.0, heading_change_rad=0.5),
        RunRecord(1, SUCCESS, 14.0, -0.03, True, 3.0, 2, intimate_s=1.0, personal_s=3.0,
                  path_length_m=26.0, heading_change_rad=2.6),
        RunRecord(2, SUCCESS, 13.0, -0.06, True, 4.0, 3, intimate_s=2.0, personal_s=4.0,
                  path_length_m=25.0, heading_change_rad=0.0),
        RunRecord(3, TIMEOUT, None, 0.20, False, intimate_s=3.0, personal_s=8.0,
                  path_length_m=0.0, heading_change_rad=0.0),
    ]
    m = aggregate(records, {})
    assert m["severe_collision_runs"] == 1          # only the run 0.06 m into a pedestrian
    assert m["safe_runs"] == 2                       # finished and not severe: runs 0 and 1
    assert m["task_duration_s"]["median"] == pytest.approx(13.0)
    assert m["task_duration_s"]["mean"] == pytest.approx(13.0)
    assert m["personal_space_s"]["intimate"] == pytest.approx(6.0 / 4)
    assert m["personal_space_s"]["personal"] == pytest.approx(16.0 / 4)
    # per run 0.5 / 25 = 0.02, 2.6 / 26 = 0.1, 0; the run that did not move has none
    assert m["path_irregularity_rad"] == pytest.approx((0.02 + 0.1 + 0.0) / 3)
    assert records[1].to_dict()["personal_s"] == 3.0


def test_safe_runs_exclude_a_touched_static_obstacle():
    record = RunRecord(0, SUCCESS, 12.0, 0.50, False, obstacle_collision=True)
    assert aggregate([record], {})["safe_runs"] == 0


def test_judge_zones_irregularity_and_finish_line():
    from common.config import WorldConfig
    from sim.judge import RunJudge
    from sim.pedestrians import PedestrianSet

    # one pedestrian standing at (10, 1.0): clearance to a robot at (x, 0) is
    # hypot(x - 10, 1) - 0.625; the robot drives along x at 1 m/s, turning 0.1 rad at x = 10
    peds = PedestrianSet(np.array([[10.0, 1.0]]), np.zeros((1, 2)), 0.0,
                         np.random.default_rng(0))
    judge = RunJudge(peds, np.array([[0.0, 0.0], [38.0, 0.0]]), 30.0, WorldConfig(),
                     success_x_m=25.0)
    t = 0.0
    while not judge.done:
        heading = 0.1 if t >= 10.0 else 0.0
        judge.observe(t, (t, 0.0, heading, 1.0, 0.0))
        t = round(t + 0.1, 9)
    assert judge.outcome == SUCCESS and judge.duration_s == pytest.approx(25.1)
    rec = judge.record(0)
    # personal zone: hypot(dx, 1) < 1.825, |dx| < 1.5264 -> 3.05 s on a 0.1 s grid (+-1 step)
    assert rec.personal_s == pytest.approx(2 * math.sqrt(1.825 ** 2 - 1), abs=0.11)
    assert rec.intimate_s == pytest.approx(2 * math.sqrt(1.075 ** 2 - 1), abs=0.11)
    assert rec.path_irregularity_rad == pytest.approx(0.1 / 25.1, rel=1e-6)
