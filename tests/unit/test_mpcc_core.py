"""MPCC core on the real solver (the default: Gauss-Newton SQP with hpipm): closed loops with the
model's own exact integrator.

No timing asserts: the machine is shared, timings are noisy.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigError, WorldConfig
from common.messages import GuidanceTrajectories, PedestrianPredictions, ReferencePath, RobotState
from services.mpcc.config import load_config
from services.mpcc.core import Mpcc
from services.mpcc.model import rk4_step
from services.mpcc.solver import SolveOutcome

H = 0.05
ROAD = ReferencePath(stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0, waypoints_m=np.array([[0.0, 0.0], [25.0, 0.0]]))
D_NEED = 0.325 + 0.3


@pytest.fixture(scope="module")
def mpcc():
    return Mpcc(load_config(), WorldConfig())


def static_predictions(peds_m: np.ndarray, t_s: float, steps: int = 60) -> PedestrianPredictions:
    n = peds_m.shape[0]
    pos = np.repeat(peds_m[:, None, :], steps + 1, axis=1)
    return PedestrianPredictions(stamp_s=t_s, dt_s=H, radius_m=0.3, ids=np.arange(n), positions_m=pos,
                                 velocities_mps=np.zeros((n, 2)), covariances_m2=np.zeros((n, steps + 1, 2, 2)))


def empty_predictions(t_s: float) -> PedestrianPredictions:
    """A live predictor's "no pedestrians": count 0, stamped now (not the absence of predictions,
    which the MPCC treats as pedestrians unknown)."""
    return static_predictions(np.zeros((0, 2)), t_s)


def assert_command_sane(cmd, world=WorldConfig()):
    r = world.robot
    for v in (cmd.v_mps, cmd.omega_radps, cmd.accel_mps2):
        assert math.isfinite(v)
    assert r.v_min_mps - 1e-9 <= cmd.v_mps <= r.v_max_mps + 1e-9
    assert abs(cmd.omega_radps) <= r.omega_max_radps + 1e-9
    assert r.brake_accel_mps2 - 1e-9 <= cmd.accel_mps2 <= r.accel_max_mps2 + 1e-9


def closed_loop(mpcc, peds_m=None, guidance_fn=None, t_max_s=30.0, predictions=True, road=ROAD):
    """Drive the straight road; returns a log of positions, speeds, statuses. Without `peds_m`
    the road is empty (explicit empty predictions each step); `predictions=False` sends none."""
    mpcc.reset()
    x = np.zeros(5)
    log = {"p": [], "v": [], "status": [], "method": [], "plans": []}
    t = 0.0
    while t < t_max_s and x[0] <= 25.0:
        pred = None
        if predictions:
            pred = static_predictions(peds_m if peds_m is not None else np.zeros((0, 2)), t)
        guid = guidance_fn(t) if guidance_fn is not None else None
        res = mpcc.step(RobotState(t, *x[:4]), pred, road, guid, t)
        assert_command_sane(res.command)
        log["p"].append(x[:2].copy())
        log["v"].append(x[3])
        log["status"].append(res.status)
        log["method"].append(res.method)
        log["plans"].append(res.plan.states[:, :2].copy())
        u = np.array([res.command.accel_mps2, res.command.omega_radps])
        x = rk4_step(x, u, H, lib=np)
        x[3] = max(x[3], 0.0)
        t += H
    log["p"] = np.array(log["p"])
    log["v"] = np.array(log["v"])
    log["x_final"] = x
    log["t"] = t
    return log


def test_empty_road_reaches_speed_and_goal_on_the_path(mpcc):
    log = closed_loop(mpcc)
    assert log["x_final"][0] > 25.0
    assert np.max(log["v"]) == pytest.approx(2.0, abs=0.05)
    at_speed = log["v"] > 1.9
    assert at_speed.sum() > 100
    assert np.max(np.abs(log["p"][at_speed, 1])) < 0.05      # contouring error to y = 0
    assert all(s == "ok" for s in log["status"])
    assert set(log["method"]) == {"lmpcc"}


@pytest.mark.parametrize("seed", range(20))
def test_static_pedestrian_on_the_path_is_passed_with_clearance(mpcc, seed):
    y = np.random.default_rng(seed).uniform(-0.3, 0.3)
    ped = np.array([[10.0, y]])
    log = closed_loop(mpcc, peds_m=ped)
    clearance = np.min(np.linalg.norm(log["p"] - ped[0], axis=1)) - D_NEED
    assert clearance >= 0.0
    assert log["x_final"][0] > 25.0, "the pedestrian was not passed"


@pytest.mark.parametrize("y_m", [0.25, -0.35, 0.0])
def test_static_obstacles_are_kept_clear_of_by_their_half_spaces(y_m):
    """A pillar beside or on the centre line and a box reaching into the road: LMPCC drives
    around both with the robot's disc clear of them (margin 0.05 m), and a world without
    obstacles never builds the problem with their rows. On the centre line the path's warm
    start runs through the pillar: the sideways half-spaces lead round it (to the left)."""
    from common.world import clearance_m, parse_obstacles
    obstacles = [{"disc": [8.0, y_m], "radius_m": 0.4},
                 {"polygon": [[16.0, -3.0], [18.0, -3.0], [18.0, -0.3], [16.0, -0.3]]}]
    road = replace(ROAD, obstacles=obstacles)
    m = Mpcc(load_config(), WorldConfig())
    closed_loop(m, t_max_s=3.0)
    assert m._static_solver is None                       # no obstacles: the plain problem only
    log = closed_loop(m, road=road)
    gap = clearance_m(parse_obstacles(obstacles), log["p"], 0.325)
    assert gap.min() >= 0.0, f"overlap {gap.min():.3f} m"
    assert log["x_final"][0] > 25.0
    assert all(s in ("ok", "escape") for s in log["status"])
    y_at_pillar = log["p"][np.argmin(np.abs(log["p"][:, 0] - 8.0)), 1]
    assert np.sign(y_at_pillar) == (-np.sign(y_m) if y_m else 1.0)   # on the centre line: left
    assert log["p"][np.argmin(np.abs(log["p"][:, 0] - 17.0)), 1] > -0.3 + 0.325
    print(f"static obstacles: least gap {gap.min():.3f} m")


def test_pedestrian_overlapping_the_robot_gets_a_defined_answer(mpcc):
    mpcc.reset()
    state = RobotState(0.0, 5.0, 0.0, 0.0, 1.5)
    res = mpcc.step(state, static_predictions(np.array([[5.1, 0.05]]), 0.0), ROAD, None, 0.0)
    assert_command_sane(res.command)
    assert res.status in ("ok", "escape") or res.status.startswith("braking:")
    assert res.plan.status == res.status
    assert np.all(np.isfinite(res.plan.states))
    if res.status.startswith("braking"):
        assert res.command.accel_mps2 < 0


@pytest.mark.parametrize("garbage", [np.nan, 1e12, -np.inf])
def test_garbage_warm_start_gets_a_defined_answer(mpcc, garbage):
    mpcc.reset()
    N = mpcc.N
    mpcc.set_warm_start(np.full((N + 1, 5), garbage), np.full((N, 2), garbage), stamp_s=0.0)
    res = mpcc.step(RobotState(0.05, 0.0, 0.0, 0.0, 1.0), empty_predictions(0.05), ROAD, None, 0.05)
    assert_command_sane(res.command)
    assert np.all(np.isfinite(res.plan.states))
    assert res.status == "ok" or res.status.startswith("braking:")
    # and the next update plans normally again
    res = mpcc.step(RobotState(0.1, 0.05, 0.0, 0.0, 1.1), empty_predictions(0.1), ROAD, None, 0.1)
    assert res.status == "ok"


def test_non_finite_state_brakes_with_a_finite_command(mpcc):
    mpcc.reset()
    res = mpcc.step(RobotState(0.0, float("nan"), 0.0, 0.0, 1.0), empty_predictions(0.0), ROAD, None, 0.0)
    assert_command_sane(res.command)
    assert res.status.startswith("braking:")


def guidance_around(side: float):
    """A guidance trajectory along the road that swerves to y = side * 1.3 m around x = 10."""
    def make(t_s: float) -> GuidanceTrajectories:
        k = np.arange(121)
        x = 2.0 * (t_s + k * H)
        y = side * 1.3 * np.exp(-((x - 10.0) / 2.5) ** 2)
        pos = np.stack([x, y], axis=1)
        vel = np.gradient(pos, H, axis=0)
        return GuidanceTrajectories(stamp_s=t_s, dt_s=H, selected=0, ids=np.array([7]), costs=np.array([1.0]),
                                    positions_m=pos[None], velocities_mps=vel[None])
    return make


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_plan_follows_the_guidance_side(mpcc, side):
    ped = np.array([[10.0, 0.0]])          # dead ahead: LMPCC alone would have to pick a side
    log = closed_loop(mpcc, peds_m=ped, guidance_fn=guidance_around(side))
    assert set(log["method"]) == {"guidance"}
    near = np.abs(log["p"][:, 0] - 10.0) < 0.5
    assert near.any()
    assert np.all(side * log["p"][near, 1] > 0.3)
    clearance = np.min(np.linalg.norm(log["p"] - ped[0], axis=1)) - D_NEED
    assert clearance >= 0.0
    assert log["x_final"][0] > 25.0


def test_stale_guidance_falls_back_to_lmpcc(mpcc):
    mpcc.reset()
    g = guidance_around(1.0)(0.0)
    res = mpcc.step(RobotState(1.0, 0.0, 0.0, 0.0, 1.0), empty_predictions(1.0), ROAD, g, 1.0)  # 1 s old > 0.3 s
    assert res.method == "lmpcc"
    assert res.extra["guidance_age_s"] == pytest.approx(1.0)
    assert res.plan.guidance_stamp_s == 0.0   # the plan names the guidance it judged too old


def test_the_plan_names_the_guidance_it_followed(mpcc):
    mpcc.reset()
    res = mpcc.step(RobotState(1.0, 0.0, 0.0, 0.0, 1.0), empty_predictions(1.0), ROAD, None, 1.0)
    assert res.plan.guidance_stamp_s == -1.0   # none yet
    g = guidance_around(1.0)(1.05)
    res = mpcc.step(RobotState(1.1, 0.1, 0.0, 0.0, 1.0), empty_predictions(1.1), ROAD, g, 1.1)
    assert res.method == "guidance" and res.plan.guidance_stamp_s == 1.05


def test_empty_guidance_keeps_the_last_selection_until_it_is_stale(mpcc):
    """An iteration that found no trajectory (count 0) does not switch to LMPCC at once: the
    last selected trajectory is followed until it is older than guidance_max_age_s."""
    mpcc.reset()
    g = guidance_around(1.0)(0.0)
    empty = GuidanceTrajectories(stamp_s=0.0, dt_s=H, selected=-1, ids=np.zeros(0, np.int64),
                                 costs=np.zeros(0), positions_m=np.zeros((0, 121, 2)),
                                 velocities_mps=np.zeros((0, 121, 2)))
    res = mpcc.step(RobotState(0.0, 0.0, 0.0, 0.0, 1.0), empty_predictions(0.0), ROAD, g, 0.0)
    assert res.method == "guidance"
    max_age = mpcc.config.guidance_max_age_s
    for t in (0.1, max_age - 0.05):
        res = mpcc.step(RobotState(t, t, 0.0, 0.0, 1.0), empty_predictions(t), ROAD,
                        replace(empty, stamp_s=t), t)
        assert res.method == "guidance" and res.plan.guidance_id == 7
        assert res.extra["guidance_age_s"] == pytest.approx(t)
    t = max_age + 0.05
    res = mpcc.step(RobotState(t, t, 0.0, 0.0, 1.0), empty_predictions(t), ROAD, replace(empty, stamp_s=t), t)
    assert res.method == "lmpcc"


def test_lost_predictions_cap_the_speed(mpcc):
    mpcc.reset()
    x = np.array([0.0, 0.0, 0.0, 1.5, 0.0])
    ped = np.array([[20.0, 2.5]])
    t = 0.0
    for _ in range(5):
        res = mpcc.step(RobotState(t, *x[:4]), static_predictions(ped, t), ROAD, None, t)
        t += H
    assert not res.extra["peds_unknown"]
    for _ in range(60):   # predictions stop arriving: after their max age the speed is capped
        res = mpcc.step(RobotState(t, *x[:4]), None, ROAD, None, t)
        x = rk4_step(x, np.array([res.command.accel_mps2, res.command.omega_radps]), H, lib=np)
        t += H
    assert res.extra["peds_unknown"]
    assert x[3] <= mpcc.config.unknown_speed_mps + 1e-6
    assert res.plan.predictions_stamp_s == -1.0      # planned without predictions


def test_the_plan_names_the_predictions_it_used(mpcc):
    mpcc.reset()
    pred = static_predictions(np.array([[20.0, 2.5]]), 0.7)
    res = mpcc.step(RobotState(1.0, 0.0, 0.0, 0.0, 1.0), pred, ROAD, None, 1.0)
    assert res.plan.predictions_stamp_s == 0.7


def test_predictions_never_received_cap_the_speed(mpcc):
    """No predictor or detector up yet: pedestrians unknown, not an empty road."""
    assert mpcc.config.predictions_required
    log = closed_loop(mpcc, predictions=False, t_max_s=5.0)
    cap = mpcc.config.unknown_speed_mps
    assert np.max(log["v"]) <= cap + 1e-6
    assert np.max(log["v"]) == pytest.approx(cap, abs=0.02)   # capped, not stopped
    assert all(s == "ok" for s in log["status"])
    res = mpcc.step(RobotState(log["t"], *log["x_final"][:4]), None, ROAD, None, log["t"])
    assert res.extra["peds_unknown"] and res.extra["predictions_age_s"] == -1.0


def test_explicit_empty_predictions_are_an_empty_road(mpcc):
    """A live predictor's count-0 message: no pedestrians, full speed (2 m/s)."""
    log = closed_loop(mpcc, t_max_s=5.0)
    assert np.max(log["v"]) == pytest.approx(2.0, abs=0.05)
    res = mpcc.step(RobotState(log["t"], *log["x_final"][:4]), empty_predictions(log["t"]), ROAD,
                    None, log["t"])
    assert not res.extra["peds_unknown"]


def test_predictions_not_required_is_the_old_behaviour():
    """predictions_required=False: a planner without any predictor, no predictions = no
    pedestrians (full speed)."""
    m = Mpcc(load_config(predictions_required=False), WorldConfig())
    log = closed_loop(m, predictions=False, t_max_s=5.0)
    assert np.max(log["v"]) == pytest.approx(2.0, abs=0.05)


@pytest.mark.parametrize("override, field", [
    ({"horizon_steps": 1}, "horizon_steps"),
    ({"weights": {"contour": -1.0}}, "weights.contour"),
    ({"solver": "magic"}, "solver"),
    ({"dt_s": "fast"}, "dt_s"),
    ({"no_such_field": 1}, "no_such_field"),
])
def test_bad_config_is_refused_naming_the_field(override, field):
    with pytest.raises(ConfigError) as exc:
        load_config(**override)
    assert exc.value.path == field
    assert field in str(exc.value)


def test_bad_config_file_is_refused_naming_the_field(tmp_path):
    bad = tmp_path / "mpcc.yaml"
    bad.write_text("slack:\n  collision_linear: -5\n")
    with pytest.raises(ConfigError) as exc:
        load_config(bad)
    assert "slack.collision_linear" in str(exc.value)


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_other_solvers_are_selectable_and_agree_with_the_default(mpcc, solver):
    """ipopt (the converged reference) and RTI solve the same problem: same first command
    as the default solver on a simple case within a small tolerance."""
    other = Mpcc(load_config(solver=solver), WorldConfig())
    ped = static_predictions(np.array([[4.0, 0.2]]), 0.0)
    state = RobotState(0.0, 0.0, 0.0, 0.0, 1.5)
    for m in (mpcc, other):
        m.reset()
    # a few updates so that RTI has converged on the static problem too
    for k in range(6):
        t = k * H
        a = mpcc.step(state, ped, ROAD, None, t)
        b = other.step(state, ped, ROAD, None, t)
    assert a.status == "ok" and b.status == "ok"
    assert b.plan.states[-1, 0] == pytest.approx(a.plan.states[-1, 0], abs=0.05)
    assert b.command.accel_mps2 == pytest.approx(a.command.accel_mps2, abs=0.05)


def test_nonconvex_collision_option_builds_and_avoids(mpcc):
    m = Mpcc(load_config(collision="nonconvex", solver="sqp", sqp_max_iterations=2), WorldConfig())
    log = closed_loop(m, peds_m=np.array([[5.0, 0.15]]), t_max_s=5.0)
    clearance = np.min(np.linalg.norm(log["p"] - [5.0, 0.15], axis=1)) - D_NEED
    assert clearance >= 0.0
    assert log["p"][-1, 0] > 6.0


def test_degenerate_path_brakes_instead_of_raising(mpcc):
    mpcc.reset()
    bad = ReferencePath(stamp_s=0.0, road_width_m=6.0, v_ref_mps=2.0, waypoints_m=np.array([[3.0, 0.0], [3.0, 0.0]]))
    res = mpcc.step(RobotState(0.0, 0.0, 0.0, 0.0, 1.0), empty_predictions(0.0), bad, None, 0.0)
    assert_command_sane(res.command)
    assert res.status == "braking:bad-path"


def test_unexpected_error_brakes_instead_of_raising(mpcc, monkeypatch):
    mpcc.reset()

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(mpcc.solver, "solve", boom)
    res = mpcc.step(RobotState(0.0, 0.0, 0.0, 0.0, 1.0), empty_predictions(0.0), ROAD, None, 0.0)
    assert_command_sane(res.command)
    assert res.status == "braking:internal-error"
    assert "solver exploded" in res.extra["error"]


def walking_predictions(p0_m, v_mps, t_s: float, steps: int = 60) -> PedestrianPredictions:
    """One pedestrian at p0 + v t, predicted at constant velocity from t_s."""
    k = np.arange(steps + 1) * H
    p0, v = np.asarray(p0_m, float), np.asarray(v_mps, float)
    pos = (p0 + v * t_s)[None, None, :] + v[None, None, :] * k[None, :, None]
    return PedestrianPredictions(stamp_s=t_s, dt_s=H, radius_m=0.3, ids=np.arange(1), positions_m=pos,
                                 velocities_mps=v[None], covariances_m2=np.zeros((1, steps + 1, 2, 2)))


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_braking_at_rest_turns_away_from_an_approaching_pedestrian(mpcc, monkeypatch, side):
    """A failed solve at rest, a pedestrian walking at the robot 0.2 m to one side of it: the
    braking plan stays where the robot is and turns it in place to face away from the
    pedestrian's path (the other side), at the turn-rate limit."""
    mpcc.reset()
    monkeypatch.setattr(mpcc.solver, "solve", lambda w0, p, lbw, ubw: SolveOutcome(w0, False, "qp-status-2", 1, 0.0))
    pred = walking_predictions([2.0, side * 0.2], [-1.5, 0.0], 0.0)
    res = mpcc.step(RobotState(0.0, 0.0, 0.0, 0.0, 0.0), pred, ROAD, None, 0.0)
    assert res.status == "braking:qp-status-2"
    assert_command_sane(res.command)
    assert res.command.v_mps == 0.0
    assert res.command.omega_radps == pytest.approx(-side * mpcc.robot.omega_max_radps)
    states = res.plan.states
    assert np.allclose(states[:, :2], 0.0, atol=1e-9)              # no new ground covered
    # faces away from the pedestrian's path and holds (perpendicular to it up to the 0.075 m
    # spacing of the predicted points: the closest one is not exactly abreast)
    assert states[-1, 2] == pytest.approx(-side * math.pi / 2, abs=0.15)
    assert states[-1, 2] == pytest.approx(states[-5, 2])
    # nobody near: braking at rest does not turn
    far = walking_predictions([2.0, side * 3.0], [-1.5, 0.0], 0.0)
    res = mpcc.step(RobotState(0.05, 0.0, 0.0, 0.0, 0.0), far, ROAD, None, 0.05)
    assert res.command.omega_radps == 0.0 and np.allclose(res.plan.states[:, 2], 0.0)


def test_prediction_uncertainty_widens_the_berth(mpcc):
    """A static pedestrian whose prediction has a 0.1 m standard deviation is passed with about
    one more standard deviation of clearance than the same pedestrian predicted exactly."""
    ped = np.array([[10.0, 0.2]])

    def passed_clearance(std_m: float) -> float:
        mpcc.reset()
        x = np.zeros(5)
        t, clear = 0.0, np.inf
        while t < 20.0 and x[0] <= 25.0:
            pred = static_predictions(ped, t)
            pred = PedestrianPredictions(pred.stamp_s, pred.dt_s, pred.radius_m, pred.ids, pred.positions_m,
                                         pred.velocities_mps, pred.covariances_m2 + np.eye(2) * std_m ** 2)
            res = mpcc.step(RobotState(t, *x[:4]), pred, ROAD, None, t)
            x = rk4_step(x, np.array([res.command.accel_mps2, res.command.omega_radps]), H, lib=np)
            clear = min(clear, float(np.linalg.norm(x[:2] - ped[0])) - D_NEED)
            t += H
        assert x[0] > 25.0
        return clear

    exact, uncertain = passed_clearance(0.0), passed_clearance(0.1)
    print(f"clearance exact {exact:.3f} m, with 0.1 m std {uncertain:.3f} m")
    assert exact >= 0.0
    assert uncertain >= exact + 0.08   # 1 sigma (config uncertainty_sigmas) = 0.1 m, less slack


def test_growing_margin_at_stage_k_is_the_formula():
    """margin_growth_mps: the distance kept from a prediction at stage k is r + r_obs +
    safety_margin_m + the covariance margin + min(g k h, margin_growth_max_m); off by default."""
    growing = Mpcc(load_config(margin_growth_mps=0.2, margin_growth_max_m=0.3), WorldConfig())
    plain = Mpcc(load_config(), WorldConfig())
    pred = static_predictions(np.array([[5.0, 0.0]]), 0.0)
    k = np.arange(growing.N + 1)
    expected = np.minimum(0.2 * H * k, 0.3)
    assert np.allclose(growing.growth_margin_m(), expected)
    assert expected[10] == pytest.approx(0.1) and expected[40] == pytest.approx(0.3)
    _, margin, _, _, _ = growing._pedestrians(pred, 0.0)
    assert np.allclose(margin[0], expected)
    _, margin0, _, _, _ = plain._pedestrians(pred, 0.0)
    assert np.allclose(margin0, 0.0)
    # Eq. (4)'s b at stage k (k = 1..N) for a pedestrian ahead on the x axis, pbar_k at the origin:
    # A = (1, 0), b = o_x - (r + r_obs + 0.02 + margin_k)
    pbar = np.zeros((growing.N, 2))
    a, b, used = growing._collision_params(np.repeat(pred.positions_m[:, :growing.N + 1], 1, 0), margin,
                                           0.3, pbar, np.zeros(5))
    assert used == 1
    assert np.allclose(a[:, 0], [1.0, 0.0])
    assert np.allclose(b[:, 0], 5.0 - (D_NEED + 0.02 + expected[1:]))


@pytest.mark.parametrize("override, field", [
    ({"margin_growth_mps": -0.1}, "margin_growth_mps"),
    ({"margin_growth_max_m": 5.0}, "margin_growth_max_m"),
])
def test_bad_growing_margin_is_refused_naming_the_field(override, field):
    with pytest.raises(ConfigError) as exc:
        load_config(**override)
    assert exc.value.path == field


def _oncoming_pedestrian_who_steps_in(growth_mps: float) -> float:
    """Least clearance [m] (centre distance - r - r_obs) of a closed loop on the straight road: a
    pedestrian walks towards the robot at 1.3 m/s 0.75 m beside its line (0.125 m of clearance on
    the constant-velocity prediction); when it is 1.25 m ahead along the road it slows to 0.3 m/s
    and steps towards the robot's line at 1 m/s for 0.4 s (a reacting pedestrian). Predictions:
    constant velocity from its current velocity, exact, no covariance."""
    m = Mpcc(load_config(margin_growth_mps=growth_mps), WorldConfig())
    x, p, t, clear, stepping = np.zeros(5), np.array([14.0, 0.75]), 0.0, np.inf, None
    steps = 60
    while t < 20.0 and x[0] <= 25.0:
        v = np.array([-1.3, 0.0])
        if stepping is None and p[0] - x[0] < 1.25:
            stepping = t
        if stepping is not None:
            v = np.array([-0.3, -1.0 if t - stepping < 0.4 else 0.0])
        pos = p[None, None, :] + v[None, None, :] * (H * np.arange(steps + 1))[None, :, None]
        pred = PedestrianPredictions(stamp_s=t, dt_s=H, radius_m=0.3, ids=np.arange(1), positions_m=pos,
                                     velocities_mps=v[None].copy(), covariances_m2=np.zeros((1, steps + 1, 2, 2)))
        res = m.step(RobotState(t, *x[:4]), pred, ROAD, None, t)
        assert_command_sane(res.command)
        x = rk4_step(x, np.array([res.command.accel_mps2, res.command.omega_radps]), H, lib=np)
        x[3] = max(x[3], 0.0)
        p, t = p + v * H, t + H
        clear = min(clear, float(np.linalg.norm(x[:2] - p)) - D_NEED)
    assert x[0] > 25.0
    return clear


def test_growing_margin_keeps_clear_of_a_pedestrian_who_steps_in():
    """Without the growing margin the robot passes on its constant-velocity prediction and the
    pedestrian's step grazes it; with margin_growth_mps 0.2 it has kept a wider berth earlier
    and the step does not reach it."""
    plain, growing = _oncoming_pedestrian_who_steps_in(0.0), _oncoming_pedestrian_who_steps_in(0.2)
    print(f"least clearance without {plain:.3f} m, with margin growth 0.2 m/s {growing:.3f} m")
    assert plain < -0.03
    assert growing >= 0.0


CORRIDOR = ReferencePath(stamp_s=0.0, road_width_m=7.0, v_ref_mps=2.0,
                         waypoints_m=np.array([[0.0, 0.0], [38.0, 0.0]]))


def guidance_ahead_of(t_s: float, x_m: float, y_m: float) -> GuidanceTrajectories:
    """The guidance planner's kind of trajectory: from the robot ahead along the road at v_ref,
    back to the centre line within 3 s (its goal lies ahead on the path)."""
    k = np.arange(121) * H
    pos = np.stack([x_m + 2.0 * k, y_m - y_m * np.clip(k / 3.0, 0.0, 1.0)], axis=1)
    vel = np.gradient(pos, H, axis=0)
    return GuidanceTrajectories(stamp_s=t_s, dt_s=H, selected=0, ids=np.array([7]), costs=np.array([1.0]),
                                positions_m=pos[None], velocities_mps=vel[None])


@pytest.mark.parametrize("heading_rad,v_mps", [(math.pi, 0.0), (math.pi, 1.4), (-2.6, 1.1)])
def test_a_robot_turned_back_down_the_path_turns_round_instead_of_driving_back(mpcc, heading_rad, v_mps):
    """Corridor-12 seed 39 of tmpc, reduced (docs/faults.md): the robot, turned away from the
    path while swerving round pedestrians, stands or moves at the road's edge facing back down the
    corridor, and every guidance trajectory leads forward. The MPCC must not drive it back along
    the path (the unicycle cannot reverse, and its velocity term pays for speed in any direction,
    so each plan went on backwards along the edge): it brakes, turns to the path's direction at
    rest, then drives on forward."""
    mpcc.reset()
    x0_m = 10.0
    x = np.array([x0_m, -3.17, heading_rad, v_mps, 0.0])
    t, xs, statuses = 0.0, [], []
    while t < 8.0:
        res = mpcc.step(RobotState(t, *x[:4]), empty_predictions(t), CORRIDOR,
                        guidance_ahead_of(t, x[0], x[1]), t)
        assert_command_sane(res.command)
        statuses.append(res.status)
        x = rk4_step(x, np.array([res.command.accel_mps2, res.command.omega_radps]), H, lib=np)
        x[3] = max(x[3], 0.0)
        xs.append(x[0])
        t += H
    # no further back than the braking distance from 1.4 m/s and the plan check's limit
    assert min(xs) > x0_m - 1.5
    assert x[0] > x0_m + 5.0                        # then on towards the goal
    assert math.cos(x[2]) > 0.9                     # facing the path's direction
    assert "braking:turning" in statuses            # turned at rest, not in a reversing arc


def test_at_rest_facing_back_a_pedestrian_coming_onto_the_robot_lets_it_plan_instead_of_turning(mpcc):
    """Turning in place covers no new ground, so it is no way out of a pedestrian walking onto
    the robot: then the plan is solved and sent as usual, whichever way it goes."""
    mpcc.reset()
    state = RobotState(0.0, 10.0, 0.0, math.pi, 0.0)
    alone = mpcc.step(state, empty_predictions(0.0), CORRIDOR, None, 0.0)
    assert alone.status == "braking:turning" and alone.command.v_mps == 0.0
    mpcc.reset()
    pred = walking_predictions([12.5, 0.0], [-1.0, 0.0], 0.0)    # reaches the robot within 2 s
    res = mpcc.step(state, pred, CORRIDOR, None, 0.0)
    assert res.status in ("ok", "escape")
    assert np.linalg.norm(res.plan.states[-1, :2] - [10.0, 0.0]) > 0.2     # it leaves the spot
