"""`gmpcc demo` end to end: four service processes on loopback Zenoh, the scenario's
pedestrians injected in real time, the run judged from outside (slow: real time)."""
from __future__ import annotations

import numpy as np

from common.config import WorldConfig
from common.geometry import Polyline
from sim.lockstep import run_once
from sim.scenarios import load_scenario
from tests.conftest import pid_alive
from tests.system.demo_helpers import installed_gmpcc, read_json, run_gmpcc, service_pids
from tests.system.figure_probe import load_figure, polyline


EXPERIMENT_METRICS = ("runs", "collision_runs", "timeouts", "task_duration_s", "min_clearance_m",
                      "compute_ms")
FOUR = ("robot_bridge", "predictor", "guidance", "mpcc")


def _check_common(code, out, err, doc, services=FOUR):
    assert code == 0, f"exit {code}\n{out}\n{err[-3000:]}"
    for name in EXPERIMENT_METRICS:
        assert name in doc, name
    assert doc["runs"] == 1 and doc["timeouts"] == 0 and doc["collision_runs"] == 0
    assert doc["outcome"] == "success" and doc["run_records"][0]["outcome"] == "success"
    assert set(doc["services"]) == set(services)
    pids = [s["pid"] for s in doc["services"].values()]
    assert len(set(pids)) == len(services), pids
    assert pids == [service_pids(err)[n] for n in doc["services"]]
    assert all(not pid_alive(p) for p in pids), "a service outlived the demo"
    for name, s in doc["services"].items():
        assert s["rate_hz"] > 0 and set(s["compute_ms"]) >= {"p50", "p95", "max"}, name
    for line in ("SERVICE", *services):
        assert line in out   # the printed timing table


def _check_run_figure(fig, doc, scenario_name: str, seed: int) -> None:
    """The demo's --plot draws its run: the robot's trajectory from the start pose to the first
    state past the path's end, coloured by mission time up to the task duration; each
    pedestrian's true positions at those times; a clearance, computed from the drawn points,
    equal to the judged one (which also checks between states further apart than 0.05 s)."""
    scenario, world = load_scenario(scenario_name), WorldConfig()
    peds = scenario.instantiate(seed)
    ax = fig.axes[0]
    lines = [c for c in ax.collections if hasattr(c, "get_segments")]
    robot = [c for c in lines if c.get_linewidth()[0] == 3.0]
    walkers = [c for c in lines if c.get_linewidth()[0] != 3.0]
    assert len(robot) == 1 and len(walkers) == peds.count, (len(robot), len(walkers))
    xy = polyline(robot[0])
    t = np.append(robot[0].get_array(), robot[0].norm.vmax)
    assert xy.shape == (t.size, 2) and t.size > 100 and np.all(np.diff(t) > 0)
    assert t[-1] == doc["duration_s"]
    assert np.linalg.norm(xy[0] - scenario.start_pose()[:2]) < 0.1, xy[0]
    path = Polyline(scenario.waypoints_m)
    assert path.past_end(xy[-1]) and not path.past_end(xy[-2])
    truth = np.stack([peds.positions(ti) for ti in t])                    # (T, n, 2)
    for i, c in enumerate(walkers):
        assert np.allclose(polyline(c), truth[:, i], atol=1e-9), f"pedestrian {i}"
    gaps = np.linalg.norm(xy[:, None] - truth, axis=2) - world.robot.radius_m - world.pedestrian_radius_m
    judged = doc["min_clearance_m"]
    assert judged - 1e-9 <= gaps.min() <= judged + 0.05, (gaps.min(), judged)
    assert f"success in {doc['duration_s']:.2f} s, min clearance {judged:.2f} m" in ax.get_title()


def test_demo_headon2_default(tmp_path):
    """The Quick start command, through the installed `gmpcc` script when there is one: the
    default headon-2 with guidance passes without collision."""
    code, out, err = run_gmpcc(tmp_path, "demo", "--json", str(tmp_path / "d.json"),
                               script=installed_gmpcc())
    doc = read_json(tmp_path / "d.json")
    _check_common(code, out, err, doc)
    assert doc["scenario"] == "headon-2" and doc["method"] == "guidance"
    assert 8.0 < doc["task_duration_s"]["mean"] < 20.0
    assert doc["min_clearance_m"] >= 0.0


def test_demo_random8_matches_lockstep(tmp_path):
    """README's `gmpcc demo --scenario random-8 --seed 1 --json run.json --plot run.png`: in real
    time with four processes it takes within 10 % of the lockstep simulation's task duration for
    the same scenario, seed and method, and its plot draws that run (figure read back through
    tests/system/figure_probe.py)."""
    code, out, err = run_gmpcc(tmp_path, "demo", "--scenario", "random-8", "--seed", "1",
                               "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.png"),
                               probe=True)
    doc = read_json(tmp_path / "r.json")
    _check_common(code, out, err, doc)
    _check_run_figure(load_figure(tmp_path / "r.png"), doc, "random-8", 1)
    # after the demo, so the lockstep's CPU does not disturb the real-time run
    result, sim = run_once(load_scenario("random-8"), "guidance", 1)
    sim.close()
    assert result.record.outcome == "success"
    demo_s, lock_s = doc["task_duration_s"]["mean"], result.record.duration_s
    assert abs(demo_s - lock_s) <= 0.10 * lock_s, (demo_s, lock_s)
