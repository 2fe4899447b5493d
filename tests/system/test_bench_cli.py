"""`gmpcc bench` and `gmpcc plot` end to end, as a user runs them (fresh interpreters)."""
import json
import subprocess
import sys


from sim.lockstep import LockstepSim
from sim.scenarios import load_scenario

EXPERIMENT_METRICS = ("runs", "collision_runs", "timeouts", "task_duration_s", "min_clearance_m",
                      "compute_ms")


def _gmpcc(*args, cwd=None, timeout=240):
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def _check_doc(doc, scenarios, methods, runs):
    assert doc["config"]["runs"] == runs
    assert doc["config"]["methods"] == methods
    for sc in scenarios:
        for m in methods:
            res = doc["results"][sc][m]
            for name in EXPERIMENT_METRICS:
                assert name in res, name
            assert res["runs"] == runs
            assert set(res["task_duration_s"]) == {"mean", "std"}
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
    # and the results plot
    png = tmp_path / "r.png"
    out2 = _gmpcc("plot", str(tmp_path / "r.json"), "--out", str(png))
    assert out2.returncode == 0, out2.stderr
    assert png.stat().st_size > 10_000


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
    png = tmp_path / "run.png"
    out = _gmpcc("plot", "--run", "headon-2", "--seed", "1", "--method", "straight",
                 "--out", str(png))
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 10_000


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
    png = tmp_path / "g.png"
    out = _gmpcc("plot", "--guidance", "--scenario", "headon-2", "--seed", "0", "--time", "0.5",
                 "--out", str(png))
    assert out.returncode == 0, out.stderr
    assert png.stat().st_size > 20_000
