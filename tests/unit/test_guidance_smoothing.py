"""Spline optimisation step 1 (closed-form QP) and step 2 (cubic splines), and J_select."""
import numpy as np
import pytest
from scipy.optimize import minimize

from services.guidance.config import SelectionConfig, SmoothingConfig
from services.guidance.selection import selection_costs
from services.guidance.smoothing import (PointsProblem, SplineSampler, fit_spline, geometric_points,
                                         solve_points_batch, velocity_points)

R = 0.625


def _problem(seed=0, weights=SmoothingConfig()):
    rng = np.random.default_rng(seed)
    knots = np.linspace(0.0, 6.0, weights.control_points)
    path = np.array([[0.0, 0.0, 0.0], [6.5, 1.8, 3.3], [12.0, 0.0, 6.0]])
    qbar = geometric_points(path, knots)
    qv = velocity_points(qbar, knots[1], 2.0)
    # three pedestrians walking near the path, some within range of the points
    p0 = np.array([[8.0, 0.2], [4.0, 2.5], [10.0, -1.0]]) + rng.normal(0, 0.2, (3, 2))
    vel = np.array([[-1.2, 0.0], [0.3, -0.4], [-0.5, 0.5]])
    obst = p0[:, None] + vel[:, None] * knots[None, :, None]
    return PointsProblem(qbar, qv, obst, R, weights), knots


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_form_points_equal_numerical_minimiser(seed):
    pr, _ = _problem(seed)
    q_closed = solve_points_batch([pr])[0]
    x0 = pr.qbar[1:].ravel()
    h, f = pr.obstacle_terms()
    assert np.count_nonzero(h) > 0                       # the obstacle term is active
    res = minimize(pr.cost, x0, method="BFGS", options={"gtol": 1e-12, "maxiter": 10000})
    q_num = np.vstack([pr.qbar[:1], res.x.reshape(-1, 2)])
    assert np.max(np.abs(q_closed - q_num)) < 1e-6
    assert pr.cost(q_closed[1:].ravel()) <= res.fun + 1e-9
    assert np.array_equal(q_closed[0], pr.qbar[0])       # Q_0 stays at the robot


def test_batch_solve_equals_single_solves():
    probs = [_problem(s)[0] for s in range(3)]
    batch = solve_points_batch(probs)
    for i, pr in enumerate(probs):
        assert np.allclose(batch[i], solve_points_batch([pr])[0], atol=1e-12)


def test_obstacle_cost_pushes_points_away():
    """The documented deviation: with one pedestrian near the path, the obstacle term moves the
    points away from it (the paper's literal f would pull points farther than ~1.27 m in)."""
    pr, _ = _problem(0)
    one = pr.obstacles_m[:1]
    with_obst = solve_points_batch([PointsProblem(pr.qbar, pr.qv, one, R, pr.weights)])[0]
    without = solve_points_batch([PointsProblem(pr.qbar, pr.qv, one, R,
                                                SmoothingConfig(obstacle_weight=0.0))])[0]
    d_with = np.linalg.norm(with_obst - one[0], axis=1)
    d_without = np.linalg.norm(without - one[0], axis=1)
    near = d_without < 2.0
    assert near.sum() >= 2
    assert np.all(d_with[near] > d_without[near])
    assert d_with.min() > d_without.min() + 1e-3


def test_spline_passes_through_points_and_starts_at_robot_velocity():
    pr, knots = _problem(0)
    q = solve_points_batch([pr])[0]
    v0 = np.array([1.3, -0.4])
    sampler = SplineSampler(knots, knots)
    pos, vel, acc = sampler.sample(q[None], v0)
    assert np.allclose(pos[0], q, atol=1e-9)
    assert np.allclose(vel[0, 0], v0, atol=1e-9)
    assert np.allclose(acc[0, -1], 0.0, atol=1e-9)        # natural end
    # the fast linear map is scipy's CubicSpline with bc_type=((1, v0), (2, 0))
    t = np.arange(121) * 0.05
    ref = fit_spline(knots, q, v0)
    pos2, vel2, acc2 = SplineSampler(knots, t).sample(q[None], v0)
    assert np.allclose(pos2[0], ref(t), atol=1e-9)
    assert np.allclose(vel2[0], ref(t, 1), atol=1e-9)
    assert np.allclose(acc2[0], ref(t, 2), atol=1e-9)


def test_spline_continues_straight_beyond_last_knot():
    knots = np.linspace(0.0, 3.0, 10)
    q = np.column_stack([2.0 * knots, 0.1 * knots ** 2])
    t = np.arange(121) * 0.05
    pos, vel, acc = SplineSampler(knots, t).sample(q[None], np.array([2.0, 0.0]))
    beyond = t > 3.0
    assert np.allclose(vel[0, beyond], vel[0, beyond][0])
    assert np.allclose(acc[0, beyond], 0.0)
    assert np.allclose(np.diff(pos[0, beyond], axis=0), vel[0, beyond][1:] * 0.05)


def test_selection_cost_terms_and_consistency():
    cfg = SelectionConfig()
    t = np.linspace(0, 6, 20)
    straight = np.stack([2.0 * t, 0 * t], axis=-1)[None]
    vel = np.tile([2.0, 0.0], (1, 20, 1))
    acc = np.zeros((1, 20, 2))
    c = selection_costs(straight, vel, acc, 2.0, np.array([7]), 7, cfg)
    assert c[0] == pytest.approx(12.0)                    # w_L * length only
    c = selection_costs(straight, vel, acc, 2.0, np.array([7]), 3, cfg)
    assert c[0] == pytest.approx(12.0 + 25.0)             # + w_c when not the previous ID
    # relative part: another trajectory must be cheaper than the previous one by f * its cost
    base = selection_costs(np.repeat(straight, 2, 0), np.repeat(vel, 2, 0), np.repeat(acc, 2, 0), 2.0,
                           np.array([7, 8]), -1, SelectionConfig(consistency_weight=0.0,
                                                                 consistency_fraction=0.0))
    assert base.tolist() == pytest.approx([12.0, 12.0])
    c = selection_costs(np.repeat(straight, 2, 0), np.repeat(vel, 2, 0), np.repeat(acc, 2, 0), 2.0,
                        np.array([7, 8]), 7, cfg)
    assert c.tolist() == pytest.approx([12.0, 12.0 + 25.0 + cfg.consistency_fraction * 12.0])
    acc1 = np.zeros((1, 20, 2)); acc1[0, 2] = [1.0, 0.0]
    c = selection_costs(straight, vel * 0.5, acc1, 2.0, np.array([7]), 7, cfg)
    assert c[0] == pytest.approx(12.0 + 100 * 20 * 1.0 + 100 * 0.95 ** 2)


def test_beyond_a_shortened_horizon_the_trajectory_goes_on_along_the_path():
    """A lane change planned over 2 s of a 6 s horizon: the spline's own continuation (its end
    velocity, straight) would cross the road's edge; continued along the path it keeps its
    clamped lateral offset and its speed."""
    from common.geometry import Polyline
    from services.guidance.core import along_path_beyond

    times = np.arange(121) * 0.05
    horizon = 2.0
    inside = times <= horizon
    pos = np.zeros((1, 121, 2))
    vel = np.zeros((1, 121, 2))
    pos[0, :, 0] = 2.0 * times
    pos[0, :, 1] = -1.5 * times          # heading for the edge at 45 deg, 2.5 m/s
    vel[0, :] = [2.0, -1.5]
    path = Polyline(np.array([[0.0, 0.0], [50.0, 0.0]]))
    out_pos, out_vel = along_path_beyond(pos, vel, times, horizon, path, lateral_max_m=3.0)
    np.testing.assert_allclose(out_pos[0, inside], pos[0, inside])
    assert pos[0, -1, 1] < -8.0                              # straight on: far beyond the edge
    assert np.all(np.abs(out_pos[0, :, 1]) <= 3.0 + 1e-9)   # along the path: on the road
    np.testing.assert_allclose(out_pos[0, ~inside, 1], -3.0)
    np.testing.assert_allclose(out_vel[0, ~inside], [[2.5, 0.0]] * int((~inside).sum()))
    assert np.all(np.diff(out_pos[0, :, 0]) > 0)
