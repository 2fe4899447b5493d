"""`gmpcc bench`: lockstep benchmark runs by default; `gmpcc bench transport`, `gmpcc bench solver`,
`gmpcc bench codec` and `gmpcc bench safety` are micro-benchmarks; `gmpcc bench compare` checks two
lockstep bench JSONs seed by seed. Each kind lives in its own module."""
from __future__ import annotations

import importlib
import sys

KINDS = {
    "transport": "cli.bench_transport",   # Zenoh one-hop latency between processes
    "codec": "cli.bench_transport",       # encode+decode of messages (same module)
    "solver": "cli.bench_solver",         # MPCC solver vs Opti + ipopt on recorded inputs
    "guidance": "cli.bench_guidance",     # guidance planner stage timings
    "latency": "cli.bench_latency",       # detection -> command, four processes
    "safety": "cli.bench_safety",         # the robot bridge's safety layer per tick
    "compare": "cli.bench_compare",       # two lockstep bench JSONs, seed by seed
}
LOCKSTEP = "cli.bench_lockstep"           # --scenarios/--methods/--runs ...


def _kind() -> str | None:
    # `gmpcc bench KIND ...`: the word after `bench`, if it names a kind
    try:
        i = sys.argv.index("bench")
    except ValueError:
        return None
    if len(sys.argv) > i + 1 and sys.argv[i + 1] in KINDS:
        return sys.argv[i + 1]
    return None


def add_arguments(parser) -> None:
    kind = _kind()
    if kind is None:
        importlib.import_module(LOCKSTEP).add_arguments(parser)
    else:
        parser.add_argument("kind", choices=sorted(KINDS))
        importlib.import_module(KINDS[kind]).add_arguments(parser, kind)


def run(args) -> int:
    kind = getattr(args, "kind", None)
    if kind is None:
        return importlib.import_module(LOCKSTEP).run(args)
    return importlib.import_module(KINDS[kind]).run(args, kind)
