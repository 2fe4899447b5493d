"""Independent service rates: each service ticks at its own configured rate (from its
diagnostics) while the robot still completes the run; the MPCC at 20 Hz uses the 10 Hz
guidance re-sampled to its own time by the guidance's stamps (services/mpcc/core.py)."""
from __future__ import annotations



from tests.system.demo_helpers import read_json, run_gmpcc


RATES_HZ = {"robot_bridge": 50.0, "predictor": 20.0, "guidance": 10.0, "mpcc": 20.0}


def test_services_tick_at_their_own_rates(tmp_path):
    rates = ",".join(f"{n}={r:g}" for n, r in RATES_HZ.items())
    code, out, err = run_gmpcc(tmp_path, "demo", "--rates", rates,
                               "--json", str(tmp_path / "rates.json"))
    doc = read_json(tmp_path / "rates.json")
    assert code == 0, f"exit {code}\n{out}\n{err[-3000:]}"
    assert doc["outcome"] == "success" and doc["collision_runs"] == 0
    for name, target in RATES_HZ.items():
        s = doc["services"][name]
        assert s["target_hz"] == target, name
        assert abs(s["rate_hz"] - target) <= 0.15 * target, (name, s["rate_hz"], target)
    # the guidance ran at half the MPCC's rate: about half as many ticks in the mission
    ratio = doc["services"]["guidance"]["compute_ms"]["count"] / \
        doc["services"]["mpcc"]["compute_ms"]["count"]
    assert 0.4 < ratio < 0.6, ratio
    # ... and the MPCC followed it (not its LMPCC fallback for missing or stale guidance), with
    # guidance no older than about one guidance period in its last diagnostics
    mpcc = doc["services"]["mpcc"]["extra"]
    assert mpcc["method"] == "guidance", mpcc
    assert 0.0 <= mpcc["guidance_age_s"] < 0.25, mpcc
