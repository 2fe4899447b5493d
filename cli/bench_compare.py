"""`gmpcc bench compare NEW.json BASE.json`: two lockstep bench JSONs, seed by seed.

Everything a lockstep run records but its compute times is a function of (scenario, method, seed,
configuration) (sim/lockstep.py), so a change meant to leave the planners' behaviour as it was (a
speed-up, a refactor) must give the same run records. This command says which seeds differ, in
which fields, for every (scenario, method) the two files share (or those `--scenarios` /
`--methods` name), comparing every field of a run record but `compute_ms_mean` (the stored
records are already rounded, to 4 decimals). Fields that only one of the files has (an older
format) are left out and named.

Exit code: 0 when no compared seed differs, 1 when one does, 2 when the files share no run to
compare (or cannot be read).
"""
from __future__ import annotations

import json
from pathlib import Path

NOT_COMPARED = ("compute_ms_mean",)   # wall times: never the same twice


def add_arguments(parser, kind: str) -> None:
    parser.add_argument("new", help="bench JSON (gmpcc bench --json) to check")
    parser.add_argument("base", help="bench JSON to check it against")
    parser.add_argument("--scenarios", default="", help="only these (comma separated; default: all shared)")
    parser.add_argument("--methods", default="", help="only these (comma separated; default: all shared)")
    parser.add_argument("--quiet", action="store_true", help="only the per-(scenario, method) counts")


def records(path: str | Path, method: str | None = None) -> dict:
    """{scenario: {method: {seed: run record}}} of a bench JSON (one method's when `method` given:
    {scenario: {seed: run record}})."""
    doc = json.loads(Path(path).read_text())
    out = {sc: {m: {r["seed"]: r for r in res["run_records"]} for m, res in per.items()}
           for sc, per in doc["results"].items()}
    if method is None:
        return out
    return {sc: per[method] for sc, per in out.items() if method in per}


def differences(new: dict, base: dict, seeds: list) -> dict:
    """{seed: {field: (base, new)}} of `seeds` (in both run records), over the fields both have."""
    fields = sorted({f for k in seeds for f in new[k]} & {f for k in seeds for f in base[k]}
                    - set(NOT_COMPARED))
    differ = {}
    for k in seeds:
        d = {f: (base[k].get(f), new[k].get(f)) for f in fields if base[k].get(f) != new[k].get(f)}
        if d:
            differ[k] = d
    return differ


def _names(text: str) -> set[str]:
    return {s.strip() for s in text.split(",") if s.strip()}


def run(args, kind: str) -> int:
    try:
        new, base = records(args.new), records(args.base)
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"gmpcc bench compare: cannot read the bench JSONs: {e!r}")
        return 2
    want_sc, want_m = _names(args.scenarios), _names(args.methods)
    compared = differing = 0
    for sc in sorted(set(new) & set(base)):
        if want_sc and sc not in want_sc:
            continue
        for m in sorted(set(new[sc]) & set(base[sc])):
            if want_m and m not in want_m:
                continue
            seeds = sorted(set(new[sc][m]) & set(base[sc][m]))
            if not seeds:
                continue
            differ = differences(new[sc][m], base[sc][m], seeds)
            compared += len(seeds)
            differing += len(differ)
            print(f"{sc} {m}: {len(differ)} of {len(seeds)} seeds differ")
            left_out = ({f for r in new[sc][m].values() for f in r}
                        ^ {f for r in base[sc][m].values() for f in r}) - set(NOT_COMPARED)
            if left_out and not args.quiet:
                print(f"  not compared (in one file only): {', '.join(sorted(left_out))}")
            if not args.quiet:
                for k, d in differ.items():
                    print(f"  seed {k}: " + ", ".join(f"{f} {b!r} -> {n!r}" for f, (b, n) in d.items()))
    if compared == 0:
        print("gmpcc bench compare: the two files share no run (scenario, method, seed) to compare")
        return 2
    print(f"{differing} of {compared} runs differ")
    return 1 if differing else 0
