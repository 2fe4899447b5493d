"""Guidance inner loop and topology: segment distance vs brute force, UVD classes."""
import numpy as np
import pytest

from services.guidance.obstacles import StateTimeObstacles
from services.guidance.topology import UvdComparator, sample_path, sample_paths

R = 0.325 + 0.3


def _brute_min_distance(obs: StateTimeObstacles, a, b, samples=20001):
    u = np.linspace(0.0, 1.0, samples)
    pts = a[None] + (b - a)[None] * u[:, None]
    return obs.point_min_distance(pts).min(axis=0)


def _random_obstacles(rng, n=6, steps=40, dt=0.1, curved=False):
    p0 = rng.uniform(-3, 3, (n, 2))
    v = rng.uniform(-1.5, 1.5, (n, 2))
    t = np.arange(steps + 1) * dt
    pos = p0[:, None] + v[:, None] * t[None, :, None]
    if curved:  # piecewise-linear but not constant velocity: the 'cv' form is then approximate
        pos = pos + 0.8 * np.stack([np.sin(2 * t), np.cos(3 * t)], axis=-1)[None]
    return StateTimeObstacles(pos, dt, R)


@pytest.mark.parametrize("mode", ["cv", "piecewise"])
def test_segment_distance_matches_dense_sampling_for_cv_predictions(mode):
    rng = np.random.default_rng(3)
    obs = _random_obstacles(rng)
    a = np.column_stack([rng.uniform(-3, 3, (30, 2)), rng.uniform(0, 4, 30)])
    b = np.column_stack([rng.uniform(-3, 3, (30, 2)), rng.uniform(0, 4, 30)])
    b[0, 2] = a[0, 2]                                   # an instantaneous segment
    b[1, 2] = 4.5                                       # one ending beyond the grid (extrapolated)
    got = obs.segment_min_distance(a, b, mode)
    for i in range(a.shape[0]):
        ref = _brute_min_distance(obs, a[i], b[i])
        # the closed form is the exact minimum: never above the sampled one, and within the
        # sampling resolution below it
        assert np.all(got[i] <= ref + 1e-9)
        assert np.allclose(got[i], ref, atol=2e-3)


def test_piecewise_segment_distance_exact_for_curved_predictions():
    rng = np.random.default_rng(5)
    obs = _random_obstacles(rng, curved=True)
    a = np.column_stack([rng.uniform(-3, 3, (20, 2)), rng.uniform(0, 1.5, 20)])
    b = np.column_stack([rng.uniform(-3, 3, (20, 2)), rng.uniform(2.5, 4, 20)])
    got = obs.segment_min_distance(a, b, "piecewise")
    ref = np.stack([_brute_min_distance(obs, a[i], b[i]) for i in range(20)])
    assert np.allclose(got, ref, atol=2e-3)
    assert np.all(got <= ref + 1e-9)


def test_segments_free_uses_combined_radius():
    pos = np.zeros((1, 11, 2))
    pos[0, :, 0] = 5.0                                  # a pedestrian standing at (5, 0)
    obs = StateTimeObstacles(pos, 0.1, R)
    a = np.array([[0.0, R + 0.01, 0.0], [0.0, R - 0.01, 0.0]])
    b = np.array([[10.0, R + 0.01, 1.0], [10.0, R - 0.01, 1.0]])
    assert obs.segments_free(a, b).tolist() == [True, False]
    assert obs.segment_min_distance(a, b)[:, 0] == pytest.approx([R + 0.01, R - 0.01])


def test_sample_paths_matches_single_interpolation():
    rng = np.random.default_rng(1)
    paths = rng.normal(size=(4, 5, 3))
    paths[:, :, 2] = np.sort(rng.uniform(0, 6, (4, 5)), axis=1)
    s = np.linspace(0, 1, 17)
    assert np.allclose(sample_paths(paths, s), np.stack([sample_path(p, s) for p in paths]))


def _moving_pedestrian():
    """A pedestrian walking from (10, 0) towards the robot's start at 1 m/s, 6 s."""
    t = np.arange(121) * 0.05
    pos = np.stack([10.0 - 1.0 * t, np.zeros_like(t)], axis=-1)[None]
    return StateTimeObstacles(pos, 0.05, R)


def test_uvd_opposite_sides_of_moving_pedestrian_are_distinct_same_side_equivalent():
    obs = _moving_pedestrian()
    start, goal = [0.0, 0.0, 0.0], [12.0, 0.0, 6.0]
    # they meet around t = 3.3 s at x ~ 6.7: pass at y = +-1.5
    left = np.array([start, [6.7, 1.5, 3.3], goal])
    left2 = np.array([start, [7.5, 2.0, 3.6], goal])
    right = np.array([start, [6.7, -1.5, 3.3], goal])
    uvd = UvdComparator(0.1)
    assert obs.segments_free(left[:-1], left[1:]).all() and obs.segments_free(right[:-1], right[1:]).all()
    assert obs.segments_free(left2[:-1], left2[1:]).all()
    assert not uvd.equivalent(left, right, obs)
    assert uvd.equivalent(left, left2, obs)
    assert uvd.equivalent_many(left, [right, left2], obs).tolist() == [False, True]
    # symmetric
    assert not uvd.equivalent(right, left, obs)


def test_uvd_coarse_checks_miss_a_fast_pedestrian():
    """Why the check spacing is in time: with 12 checks over 6 s the fast relative motion lets the
    pedestrian slip between two check lines (the reason for topology_check_dt_s)."""
    t = np.arange(121) * 0.05
    pos = np.stack([15.0 - 1.5 * t, np.zeros_like(t)], axis=-1)[None]
    obs = StateTimeObstacles(pos, 0.05, R)
    left = np.array([[0, 0, 0], [8.6, 1.5, 4.0], [12, 0, 6.0]])
    right = np.array([[0, 0, 0], [7.2, -1.9, 4.0], [12, 0, 6.0]])
    assert not UvdComparator(0.1).equivalent(left, right, obs)
