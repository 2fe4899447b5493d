"""`gmpcc demo` end to end: four service processes on loopback Zenoh, the scenario's
pedestrians injected in real time, the run judged from outside (slow: real time)."""
from __future__ import annotations



from sim.lockstep import run_once
from sim.scenarios import load_scenario
from tests.conftest import pid_alive
from tests.system.demo_helpers import installed_gmpcc, read_json, run_gmpcc, service_pids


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


def test_demo_headon2_default(tmp_path):
    """The Quick start command, through the installed `gmpcc` script when there is one: the
    default headon-2 with guidance passes without collision."""
    code, out, err = run_gmpcc(tmp_path, "demo", "--json", str(tmp_path / "d.json"),
                               "--plot", str(tmp_path / "d.png"), script=installed_gmpcc())
    doc = read_json(tmp_path / "d.json")
    _check_common(code, out, err, doc)
    assert doc["scenario"] == "headon-2" and doc["method"] == "guidance"
    assert 8.0 < doc["task_duration_s"]["mean"] < 20.0
    assert doc["min_clearance_m"] >= 0.0
    assert (tmp_path / "d.png").stat().st_size > 10_000


def test_demo_random8_matches_lockstep(tmp_path):
    """random-8 seed 1 in real time with four processes takes within 10 % of the lockstep
    simulation's task duration for the same scenario, seed and method."""
    code, out, err = run_gmpcc(tmp_path, "demo", "--scenario", "random-8", "--seed", "1",
                               "--json", str(tmp_path / "r.json"))
    doc = read_json(tmp_path / "r.json")
    _check_common(code, out, err, doc)
    # after the demo, so the lockstep's CPU does not disturb the real-time run
    result, sim = run_once(load_scenario("random-8"), "guidance", 1)
    sim.close()
    assert result.record.outcome == "success"
    demo_s, lock_s = doc["task_duration_s"]["mean"], result.record.duration_s
    assert abs(demo_s - lock_s) <= 0.10 * lock_s, (demo_s, lock_s)
