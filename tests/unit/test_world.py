"""Static obstacles (common/world.py): parsing with the field named, and signed distances."""
import numpy as np
import pytest

from common.config import ConfigError
from common.world import (DiscObstacle, PolygonObstacle, clearance_m, nearest, parse_obstacles,
                          to_wire)

BOX = {"polygon": [[18, 1.2], [18, 3.0], [20, 3.0], [20, 1.2]]}   # clockwise on purpose


def test_signed_distances_and_nearest_points_of_a_disc_and_a_box():
    obs = parse_obstacles([{"disc": [8, 0.4], "radius_m": 0.4}, BOX])
    assert isinstance(obs[0], DiscObstacle) and isinstance(obs[1], PolygonObstacle)
    near, dist = nearest(obs, np.array([[8.0, 2.0], [19.0, 2.0], [19.0, 0.2], [21.0, 4.0]]))
    np.testing.assert_allclose(dist[:, 0][:1], [1.2])
    np.testing.assert_allclose(dist[:, 1], [10.0, -0.8, 1.0, np.sqrt(2.0)])   # inside: negative
    np.testing.assert_allclose(near[0, 0], [8.0, 0.8])
    np.testing.assert_allclose(near[1, 1], [19.0, 1.2])
    np.testing.assert_allclose(near[3, 1], [20.0, 3.0])
    np.testing.assert_allclose(clearance_m(obs, [[8.0, 1.5]], 0.325), [0.375])
    assert np.isinf(clearance_m((), [[0.0, 0.0]], 0.3)).all()


def test_the_wire_form_round_trips_and_a_polygon_is_stored_counter_clockwise():
    obs = parse_obstacles([{"disc": [1, 2], "radius_m": 0.5}, BOX])
    again = parse_obstacles(to_wire(obs))
    v = again[1].vertices_m
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert area2 > 0
    np.testing.assert_allclose(again[0].center_m, [1, 2])


@pytest.mark.parametrize("bad, field", [
    ([{"disc": [1], "radius_m": 1}], "obstacles[0].disc"),
    ([{"disc": [0, 0]}], "obstacles[0].radius_m"),
    ([{"disc": [0, 0], "radius_m": -1}], "obstacles[0].radius_m"),
    ([{"disc": [0, float("nan")], "radius_m": 1}], "obstacles[0].disc"),
    ([BOX, {"polygon": [[0, 0], [1, 1], [0, 1], [1, 0]]}], "obstacles[1].polygon"),
    ([{"box": 1}], "obstacles[0]"),
    ([{"disc": [0, 0], "radius_m": 1, "color": "red"}], "obstacles[0].color"),
    ({"disc": [0, 0]}, "obstacles"),
])
def test_a_bad_obstacle_is_refused_with_its_field_named(bad, field):
    with pytest.raises(ConfigError) as e:
        parse_obstacles(bad)
    assert f"'{field}'" in str(e.value)


def test_segment_distances_are_the_least_signed_distance_along_the_segment():
    from common.world import segment_distances
    obs = parse_obstacles([{"disc": [8, 0.0], "radius_m": 0.4}, BOX])
    a = np.array([[0.0, 0.0], [0.0, 1.0], [17.0, 2.0], [19.0, 0.0], [19.0, 2.0], [21.0, 0.0]])
    b = np.array([[16.0, 0.0], [16.0, 1.0], [21.0, 2.0], [19.0, 0.2], [19.0, 2.0], [21.0, 5.0]])
    d = segment_distances(obs, a, b)
    np.testing.assert_allclose(d[:, 0], [-0.4, 0.6, np.hypot(9, 2) - 0.4, 11 - 0.4,
                                         np.hypot(11, 2) - 0.4, 13 - 0.4], atol=1e-9)
    # beside it, short of it, through it (0.8 deep at y = 2), below, a point inside, outside
    np.testing.assert_allclose(d[:, 1], [np.hypot(2, 1.2), np.hypot(2, 0.2), -0.8, 1.0, -0.8, 1.0], atol=1e-9)
    # the same as the brute-force minimum over points along each segment
    u = np.linspace(0, 1, 20001)
    pts = a[:, None] + u[None, :, None] * (b - a)[:, None]
    brute = nearest(obs, pts.reshape(-1, 2))[1].reshape(a.shape[0], -1, 2).min(axis=1)
    np.testing.assert_allclose(d, brute, atol=1e-3)


def test_segment_distances_with_a_cutoff_are_exact_below_it_and_bounds_above():
    from common.world import segment_distances
    obs = parse_obstacles([BOX, {"disc": [8, 0.0], "radius_m": 0.4}])
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0, 25, (500, 2)), rng.uniform(0, 25, (500, 2))
    exact = segment_distances(obs, a, b)
    cut = segment_distances(obs, a, b, cutoff_m=0.5)
    below = exact < 0.5
    np.testing.assert_allclose(cut[below], exact[below])
    assert np.all(cut[~below] >= 0.5) and np.all(cut <= exact + 1e-12)
    assert below[:, 0].any() and (~below[:, 0]).any()
