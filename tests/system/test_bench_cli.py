"""`gmpcc bench` and `gmpcc plot` end to end, as a user runs them (fresh interpreters). The
plots run through tests/system/figure_probe.py, which keeps each saved figure, so that the tests
compare what was drawn with the data it was drawn from."""
import json
import subprocess
import sys

import numpy as np

from sim.lockstep import LockstepSim, SimOptions, run_once
from sim.metrics import QUANTILE_LEVELS_PCT
from sim.paper import METHOD_TITLES, SCENARIO_TITLES
from sim.scenarios import load_scenario
from tests.system.figure_probe import box_medians, load_figure, polyline

EXPERIMENT_METRICS = ("runs", "collision_runs", "timeouts", "task_duration_s", "min_clearance_m",
                      "compute_ms", "severe_collision_runs", "safe_runs", "personal_space_s",
                      "path_irregularity_rad")


def _gmpcc(*args, cwd=None, timeout=240, probe=False):
    """`gmpcc ARGS` in a fresh interpreter; with `probe`, the figures it saves are kept too."""
    module = "tests.system.figure_probe" if probe else "cli"
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def _check_bench_figure(fig, doc):
    """Per scenario (a column): its title, each method's task durations as a box whose median
    is the runs' median, and a compute box per (method, component) from the stored quantiles."""
    results = doc["results"]
    axes = np.array(fig.axes).reshape(2, -1)
    assert axes.shape[1] == len(results)
    for j, (sc, per) in enumerate(results.items()):
        top, bottom = axes[:, j]
        assert top.get_title() == SCENARIO_TITLES.get(sc, sc)
        durations = [np.median([r["duration_s"] for r in met["run_records"]
                                if r["duration_s"] is not None]) for met in per.values()]
        assert np.allclose(box_medians(top), durations), (sc, box_medians(top), durations)
        labels = [t.get_text() for t in top.get_xticklabels()]
        assert labels == [f"{METHOD_TITLES.get(m, m)}\n{met['collision_runs']}/{met['runs']} coll."
                          for m, met in per.items()]
        p50 = [float(np.interp(50, QUANTILE_LEVELS_PCT, qs)) for met in per.values()
               for qs in met["compute_ms_quantiles"].values()]
        assert len(p50) >= 2 and np.allclose(box_medians(bottom), p50), (sc, box_medians(bottom), p50)


def _check_doc(doc, scenarios, methods, runs):
    assert doc["config"]["runs"] == runs
    assert doc["config"]["methods"] == methods
    for sc in scenarios:
        for m in methods:
            res = doc["results"][sc][m]
            for name in EXPERIMENT_METRICS:
                assert name in res, name
            assert res["runs"] == runs
            assert set(res["task_duration_s"]) == {"mean", "std", "median"}
            for comp in res["compute_ms"].values():
                assert {"mean", "std", "p50", "p95", "max"} <= set(comp)
            seeds = [r["seed"] for r in res["run_records"]]
            assert seeds == list(range(runs))
            for r in res["run_records"]:
                assert {"seed", "outcome", "duration_s", "min_clearance_m", "collided"} <= set(r)


def test_bench_two_runs_two_jobs_json_and_table(tmp_path):
    out = _gmpcc("bench", "--scenarios", "random-4,headon-2", "--methods", "straight",
                 "--runs", "2", "--seed", "0", "--jobs", "2",
                 "--json", str(tmp_path / "r.json"), "--table", str(tmp_path / "r.md"))
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    _check_doc(doc, ["random-4", "headon-2"], ["straight"], 2)
    assert "predictor" in doc["results"]["random-4"]["straight"]["compute_ms"]
    assert doc["results"]["headon-2"]["straight"]["collision_runs"] == 2   # blind to pedestrians
    table = (tmp_path / "r.md").read_text()
    assert "| Head-on 2 | pure pursuit (test) | ours |" in table
    assert "4/4 runs" in out.stderr          # the progress bar (2 scenarios x 2 runs)
    # the same runs in one process give the same metrics (spawned workers, any order)
    out1 = _gmpcc("bench", "--scenarios", "random-4,headon-2", "--methods", "straight",
                  "--runs", "2", "--jobs", "1", "--no-progress", "--json", str(tmp_path / "s.json"))
    assert out1.returncode == 0, out1.stderr
    doc1 = json.loads((tmp_path / "s.json").read_text())
    for sc in ("random-4", "headon-2"):
        strip = [{k: v for k, v in r.items() if k != "compute_ms_mean"}
                 for r in doc["results"][sc]["straight"]["run_records"]]
        strip1 = [{k: v for k, v in r.items() if k != "compute_ms_mean"}
                  for r in doc1["results"][sc]["straight"]["run_records"]]
        assert strip == strip1
    # which `gmpcc bench compare` finds too; a run altered in one field is named, seed and field
    same = _gmpcc("bench", "compare", str(tmp_path / "s.json"), str(tmp_path / "r.json"))
    assert same.returncode == 0, same.stdout + same.stderr
    assert "random-4 straight: 0 of 2 seeds differ" in same.stdout
    assert "0 of 4 runs differ" in same.stdout
    altered = json.loads((tmp_path / "s.json").read_text())
    altered["results"]["headon-2"]["straight"]["run_records"][1]["duration_s"] = 99.0
    (tmp_path / "t.json").write_text(json.dumps(altered))
    differ = _gmpcc("bench", "compare", str(tmp_path / "t.json"), str(tmp_path / "r.json"))
    assert differ.returncode == 1, differ.stdout + differ.stderr
    assert "headon-2 straight: 1 of 2 seeds differ" in differ.stdout
    was = doc["results"]["headon-2"]["straight"]["run_records"][1]["duration_s"]
    assert f"seed 1: duration_s {was!r} -> 99.0" in differ.stdout
    only = _gmpcc("bench", "compare", str(tmp_path / "t.json"), str(tmp_path / "r.json"),
                  "--scenarios", "random-4")
    assert only.returncode == 0 and "headon-2" not in only.stdout, only.stdout
    none = _gmpcc("bench", "compare", str(tmp_path / "t.json"), str(tmp_path / "r.json"),
                  "--methods", "lmpcc")
    assert none.returncode == 2 and "share no run" in none.stdout, none.stdout
    # and the results plot: what it draws is the document's runs
    png = tmp_path / "r.png"
    out2 = _gmpcc("plot", str(tmp_path / "r.json"), "--out", str(png), probe=True)
    assert out2.returncode == 0, out2.stderr
    assert png.stat().st_size > 10_000
    _check_bench_figure(load_figure(png), doc)


def test_bad_scenario_file_refused_at_start_naming_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\npedestrians:\n  - {start: [1, 2], goal: [3, 4], speed_mps: fast}\n")
    out = _gmpcc("bench", "--scenario-file", str(bad), "--methods", "straight", "--runs", "1",
                 "--scenarios", "random-4")
    assert out.returncode == 2
    assert "pedestrians[0].speed_mps" in out.stderr
    assert "runs" not in out.stderr           # refused before any run


def test_bad_service_config_refused_naming_the_field(tmp_path):
    cfg = tmp_path / "bridge.yaml"
    cfg.write_text("rate_hz: -5\n")
    out = _gmpcc("bench", "--scenarios", "random-4", "--methods", "straight", "--runs", "1",
                 "--config", f"robot_bridge={cfg}")
    assert out.returncode == 2
    assert "rate_hz" in out.stderr


def test_plot_run_draws_a_png(tmp_path):
    """The top view draws the run: the robot's and each pedestrian's trajectory, coloured by
    time, are those of the same lockstep run made here (deterministic), and the title its
    outcome."""
    png = tmp_path / "run.png"
    out = _gmpcc("plot", "--run", "headon-2", "--seed", "1", "--method", "straight",
                 "--out", str(png), probe=True)
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 10_000
    result, sim = run_once(load_scenario("headon-2"), "straight", 1, options=SimOptions())
    sim.close()
    ax = load_figure(png).axes[0]
    lines = [c for c in ax.collections if hasattr(c, "get_segments")]
    robot = [c for c in lines if c.get_linewidth()[0] == 3.0]
    peds = [c for c in lines if c.get_linewidth()[0] != 3.0]
    assert len(robot) == 1 and len(peds) == result.ped_positions_m.shape[1]
    drawn = polyline(robot[0])
    assert drawn.shape == result.robot_states[:, :2].shape, drawn.shape
    assert np.allclose(drawn, result.robot_states[:, :2])
    assert np.allclose(robot[0].get_array(), result.times_s[:-1])
    for i, c in enumerate(peds):
        assert np.allclose(polyline(c), result.ped_positions_m[:, i]), f"pedestrian {i}"
    ref = [ln for ln in ax.lines if ln.get_label() == "reference path"]
    assert len(ref) == 1 and np.allclose(np.column_stack(ref[0].get_data()), result.waypoints_m)
    rec = result.record
    assert f"{rec.outcome} in {rec.duration_s:.2f} s" in ax.get_title()
    assert f"min clearance {rec.min_clearance_m:.2f} m" in ax.get_title()


def test_lmpcc_finishes_random4_seed0_without_collision_deterministically():
    sim = LockstepSim(load_scenario("random-4"), "lmpcc")
    result = sim.run(0)
    rec = result.record
    assert rec.outcome == "success", rec
    assert not rec.collided, rec
    assert result.compute_ms["mpcc"].size > 100
    mpcc = sim.nodes["mpcc"]
    sim.run(1)
    again = sim.run(0).record      # the same MPCC, reset between runs
    assert sim.nodes["mpcc"] is mpcc
    assert (again.duration_s, again.min_clearance_m) == (rec.duration_s, rec.min_clearance_m)
    sim.close()


def test_bench_lmpcc_two_runs(tmp_path):
    out = _gmpcc("bench", "--scenarios", "random-4", "--methods", "lmpcc", "--runs", "2",
                 "--no-progress", "--json", str(tmp_path / "l.json"))
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "l.json").read_text())
    _check_doc(doc, ["random-4"], ["lmpcc"], 2)
    assert "mpcc" in doc["results"]["random-4"]["lmpcc"]["compute_ms"]


def test_plot_guidance_state_time_view(tmp_path):
    """The guidance view draws the planner's iteration at t = 0.5 s: its trajectories are those
    of the same lockstep run made here (deterministic), in both views, at their times."""
    from cli.plot import guidance_debug

    png = tmp_path / "g.png"
    out = _gmpcc("plot", "--guidance", "--scenario", "headon-2", "--seed", "0", "--time", "0.5",
                 "--out", str(png), probe=True)
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 20_000
    _, sim = run_once(load_scenario("headon-2"), "guidance", 0, options=SimOptions(),
                      overrides={"guidance": {"debug": True}}, stop_at_s=0.5)
    debug = guidance_debug(sim.nodes["guidance"])
    sim.close()
    splines = np.asarray(debug["spline_positions"])
    assert splines.shape[0] >= 1
    fig = load_figure(png)
    assert "t = 0.50 s" in fig._suptitle.get_text()
    ax3, ax2 = fig.axes[:2]
    for i, trajectory_id in enumerate(debug["ids"]):
        label = f"id {int(trajectory_id)}" + (" (selected)" if i == debug["selected"] else "")
        top = [ln for ln in ax2.lines if ln.get_label() == label]
        assert len(top) == 1, (label, [ln.get_label() for ln in ax2.lines])
        assert np.allclose(np.column_stack(top[0].get_data()), splines[i])
        st = [ln for ln in ax3.lines if ln.get_label() == label]
        assert len(st) == 1
        x, y, t = st[0].get_data_3d()
        assert np.allclose(np.column_stack([x, y]), splines[i]) and np.allclose(t, debug["times_s"])
