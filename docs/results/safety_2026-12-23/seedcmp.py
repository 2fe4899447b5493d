"""Two bench JSONs of one method, seed by seed: the seeds whose outcome, collision, duration or
clearance differ (docs/faults.md: the safety layer's fix left the benchmark's runs as they were).

    python3 docs/results/safety_2026-12-23/seedcmp.py NEW.json BASELINE.json METHOD
"""
import json
import sys

KEYS = ("outcome", "collided", "duration_s", "min_clearance_m")


def records(path: str, method: str) -> dict:
    return {sc: {r["seed"]: r for r in ms[method]["run_records"]}
            for sc, ms in json.load(open(path))["results"].items() if method in ms}


def same(a, b) -> bool:
    return round(a, 4) == round(b, 4) if isinstance(a, float) else a == b


if __name__ == "__main__":
    new, base = records(sys.argv[1], sys.argv[3]), records(sys.argv[2], sys.argv[3])
    for sc, runs in new.items():
        seeds = [k for k in sorted(runs) if k in base.get(sc, {})]
        differ = [k for k in seeds if not all(same(runs[k][f], base[sc][k][f]) for f in KEYS)]
        for k in differ:
            print(sc, k, {f: (base[sc][k][f], runs[k][f]) for f in KEYS})
        print(f"{sc}: {len(differ)} of {len(seeds)} seeds differ")
