"""`gmpcc bench latency` end to end (a short run): markers are followed from detection to the
first command of an MPCC tick that had them."""
from __future__ import annotations



from tests.system.demo_helpers import read_json, run_gmpcc



def test_latency_bench_short(tmp_path):
    code, out, err = run_gmpcc(tmp_path, "bench", "latency", "--launches", "1", "--trials", "15",
                               "--interval", "0.2", "--warmup", "1",
                               "--json", str(tmp_path / "lat.json"))
    assert code == 0, f"exit {code}\n{out}\n{err[-3000:]}"
    doc = read_json(tmp_path / "lat.json")
    assert doc["format"] == "gmpcc-bench-latency-1" and doc["trials"] == 15
    assert doc["completed"] >= 12
    e2e = doc["latency_ms"]["e2e"]
    # one predictor period + one MPCC period + compute bound it on an idle machine; generous
    assert 0.0 < e2e["p50"] <= e2e["p95"] < 500.0
    parts = doc["latency_ms"]
    assert parts["detection_to_predictions"]["p50"] < e2e["p50"]
    assert parts["e2e_via_guidance"]["p50"] >= e2e["p50"]
    assert set(doc["services"]) == {"robot_bridge", "predictor", "guidance", "mpcc"}
    assert "e2e" in out
