"""`gmpcc bench`: lockstep runs of scenarios x methods, metrics of EXPERIMENTS.md, Table II beside.

    gmpcc bench --scenarios headon-2,random-4,random-8,random-16 --methods lmpcc,guidance,orca \\
                --runs 200 --seed 0 --jobs 2 --json results.json --table results.md

Run i of every scenario uses seed S + i for every method. Runs are spread over `--jobs` worker
processes started with the 'spawn' context (never fork: CasADi and Zenoh state must not be
copied); each worker builds a method's planners once and resets them between runs.
Scenario files and service config files are validated before any run starts; a bad one is
refused with the field named.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

from common.config import ConfigError, WorldConfig, parse_pairs
from common.registry import METHOD_SERVICES, SERVICES, MethodUnavailable
from orchestration.processes import single_threaded_math
from sim.methods import BENCH_METHODS, METHODS
from sim.metrics import ERROR, RunRecord
from sim.scenarios import load_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenarios", default="headon-2,random-4,random-8,random-16",
                        help="comma-separated built-in scenarios or scenario files")
    parser.add_argument("--scenario-file", action="append", default=[], metavar="FILE",
                        help="a YAML scenario file (repeatable); added to --scenarios")
    parser.add_argument("--methods", default="lmpcc,guidance",
                        help=f"comma-separated methods: {', '.join(BENCH_METHODS)} "
                             "(orca needs the optional pyrvo package)")
    parser.add_argument("--runs", type=int, default=200, help="runs per scenario and method")
    parser.add_argument("--seed", type=int, default=0, help="base seed S: run i uses S + i")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (spawned)")
    parser.add_argument("--json", metavar="PATH", help="write every metric and run record here")
    parser.add_argument("--table", metavar="PATH", help="write a markdown table beside Table II")
    parser.add_argument("--oracle-predictions", action="store_true",
                        help="give the planners the true constant-velocity futures")
    parser.add_argument("--through-codec", action="store_true",
                        help="encode and decode every message on the in-process bus")
    parser.add_argument("--config", action="append", default=[], metavar="SERVICE=FILE",
                        help=f"a service's config file ({', '.join(SERVICES)}), repeatable")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


# --- set-up, validated before any run --------------------------------------------------------

@dataclasses.dataclass
class BenchPlan:
    """Everything a bench needs, validated: scenarios, methods, seeds, options, configs."""

    scenarios: list          # [Scenario]
    labels: list             # the name each scenario is reported under
    methods: list
    runs: int
    seed: int
    jobs: int
    options: object          # SimOptions
    config_paths: dict
    service_configs: dict
    skipped: dict
    config_sources: dict = dataclasses.field(default_factory=dict)   # service -> file read


def _parse_config_args(items: list[str]) -> dict:
    form = f"SERVICE=FILE with SERVICE one of {', '.join(SERVICES)}"
    paths = parse_pairs(items, "--config", form)
    for service, path in paths.items():
        if service not in SERVICES:
            raise ConfigError("--config", f"{service}={path}: expected {form}")
        if not Path(path).is_file():
            raise ConfigError("--config", f"{path!r}: no such file", service)
    return paths


def _service_config(service: str, path: str | None) -> tuple[dict, str] | None:
    """Load (and so validate) a service's config: (its fields, the file it came from);
    None if that service has no config module."""
    import importlib
    try:
        module = importlib.import_module(f"services.{service}.config")
    except ModuleNotFoundError:
        return None
    load = getattr(module, "load_config", None)
    if load is None:
        return None
    source = path if path is not None else getattr(module, "DEFAULT_CONFIG_PATH", None)
    return dataclasses.asdict(load(path)), (None if source is None else str(source))


def snapshot_configs(plan: "BenchPlan", folder: str) -> dict:
    """Copy every service's config file into `folder` and return service -> copy: a bench of
    hours reads the files as they were at its start, whatever is edited meanwhile."""
    import shutil
    paths = {}
    for service, source in plan.config_sources.items():
        if source is not None and Path(source).is_file():
            paths[service] = shutil.copy(source, Path(folder) / f"{service}.yaml")
    return paths


def make_plan(args) -> BenchPlan:
    """Validate the command line, scenario files and configs (ConfigError names the field)."""
    from sim.lockstep import SimOptions

    names = [s for s in (args.scenarios or "").split(",") if s.strip()] + list(args.scenario_file)
    if not names:
        raise ConfigError("--scenarios", "no scenario given")
    scenarios = [load_scenario(n.strip()) for n in names]
    labels = []
    for sc, n in zip(scenarios, names):
        label = sc.name
        while label in labels:      # two files may carry the same name
            label += "'"
        labels.append(label)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            raise ConfigError("--methods", f"{m!r} is not one of {', '.join(BENCH_METHODS)}")
    if args.runs < 1:
        raise ConfigError("--runs", "must be at least 1")
    if args.jobs < 1:
        raise ConfigError("--jobs", "must be at least 1")
    config_paths = _parse_config_args(args.config)
    options = SimOptions(oracle_predictions=args.oracle_predictions,
                         through_codec=args.through_codec)
    needed = {s for m in methods for s in METHOD_SERVICES[m]}
    if args.oracle_predictions:
        needed.discard("predictor")
    service_configs, config_sources = {}, {}
    for service in sorted(needed):
        loaded = _service_config(service, config_paths.get(service))
        if loaded is not None:
            service_configs[service], config_sources[service] = loaded
    skipped = {}
    if "orca" in methods:
        from services.baselines.orca import OrcaConfig, load_pyrvo
        try:
            load_pyrvo()
            service_configs["orca"] = dataclasses.asdict(OrcaConfig())
        except MethodUnavailable as exc:
            skipped["orca"] = str(exc)
            methods = [m for m in methods if m != "orca"]
    if not methods:
        raise ConfigError("--methods", "no method left to run: " + "; ".join(skipped.values()))
    return BenchPlan(scenarios, labels, methods, args.runs, args.seed, args.jobs, options,
                     config_paths, service_configs, skipped, config_sources)


# --- workers ------------------------------------------------------------------------------------

class _Worker:
    """A worker's state: the scenarios and, per method and world, the simulations built so far."""

    def __init__(self, scenarios, options, config_paths):
        self.scenarios = scenarios
        self.options = options
        self.config_paths = config_paths
        self.planners = {}

    def run(self, task):
        from sim.lockstep import LockstepSim
        from sim.methods import Planners

        index, method, seed = task
        scenario = self.scenarios[index]
        world = dataclasses.replace(WorldConfig(), road_width_m=scenario.road_width_m)
        key = (method, world)
        if key not in self.planners:
            self.planners[key] = Planners(method, world, self.config_paths)
        sim = LockstepSim(scenario, method, world, self.options, self.config_paths,
                          planners=self.planners[key])
        t0 = time.perf_counter()
        try:
            result = sim.run(seed)
        except MethodUnavailable:
            raise
        except Exception as exc:  # noqa: BLE001 - one broken run must not lose the others
            # a bug in a node: record it (the bench reports it and exits non-zero) and start the
            # method afresh, since its nodes may be left in any state
            del self.planners[key]
            import traceback
            where = traceback.extract_tb(exc.__traceback__)[-1]
            record = RunRecord(seed=seed, outcome=ERROR, duration_s=None,
                               min_clearance_m=float("nan"), collided=False,
                               error=f"{type(exc).__name__}: {exc} ({where.filename}:{where.lineno})")
            return index, method, seed, record, {}, time.perf_counter() - t0
        wall_s = time.perf_counter() - t0
        compute = {k: v.astype(np.float32) for k, v in result.compute_ms.items()}
        return index, method, seed, result.record, compute, wall_s


_STATE: dict = {}   # the worker process's _Worker (set by _init_worker in each spawned process)


def _init_worker(scenarios, options, config_paths) -> None:
    _STATE["worker"] = _Worker(scenarios, options, config_paths)


def _run_task(task):
    return _STATE["worker"].run(task)


# --- progress -----------------------------------------------------------------------------------

class Progress:
    """A plain-text progress bar on a stream: redrawn in place on a terminal, otherwise one line
    every ~5 % (or 30 s), so a log file stays short."""

    def __init__(self, total: int, stream=None, enabled: bool = True, width: int = 30):
        self.total, self.width = total, width
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self._last_line_pct = -100.0
        self._last_line_t = self.t0

    def update(self, done: int, note: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        frac = done / self.total if self.total else 1.0
        elapsed = now - self.t0
        eta = elapsed / done * (self.total - done) if done else float("nan")
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        line = (f"bench [{bar}] {done}/{self.total} runs {100 * frac:5.1f}% "
                f"elapsed {_fmt_s(elapsed)} eta {_fmt_s(eta)} {note}")
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
            if done >= self.total:
                self.stream.write("\n")
        elif done >= self.total or 100 * frac - self._last_line_pct >= 5 or now - self._last_line_t >= 30:
            self.stream.write(line + "\n")
            self._last_line_pct, self._last_line_t = 100 * frac, now
        self.stream.flush()


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


# --- run, collect, report -----------------------------------------------------------------------

def run_bench(plan: BenchPlan, progress: Progress | None = None) -> dict:
    """Every run of the plan; returns the JSON document (see `--json`)."""
    from sim.metrics import aggregate

    tasks = [(i, m, plan.seed + r) for m in plan.methods for i in range(len(plan.scenarios))
             for r in range(plan.runs)]
    progress = progress or Progress(len(tasks), enabled=False)
    collected: dict = {}
    collisions = 0
    t0 = time.perf_counter()

    def take(out):
        nonlocal collisions
        index, method, seed, record, compute, wall_s = out
        collected.setdefault((index, method), []).append((seed, record, compute, wall_s))
        collisions += int(record.collided)

    if plan.jobs == 1:
        worker = _Worker(plan.scenarios, plan.options, plan.config_paths)
        progress.update(0)
        for n, task in enumerate(tasks, 1):
            take(worker.run(task))
            progress.update(n, f"collision runs {collisions}")
    else:
        ctx = multiprocessing.get_context("spawn")
        with single_threaded_math(), ctx.Pool(
                plan.jobs, initializer=_init_worker,
                initargs=(plan.scenarios, plan.options, plan.config_paths)) as pool:
            progress.update(0)
            for n, out in enumerate(pool.imap_unordered(_run_task, tasks, chunksize=1), 1):
                take(out)
                progress.update(n, f"collision runs {collisions}")
    elapsed = time.perf_counter() - t0

    results: dict = {}
    for i, label in enumerate(plan.labels):
        for method in plan.methods:
            rows = sorted(collected.get((i, method), []), key=lambda r: r[0])
            records = [r[1] for r in rows]
            compute: dict = {}
            for _, _, c, _ in rows:
                for comp, x in c.items():
                    compute.setdefault(comp, []).append(x)
            metrics = aggregate(records, compute)
            metrics["wall_s_per_run"] = float(np.mean([r[3] for r in rows])) if rows else None
            metrics["run_records"] = [r.to_dict() for r in records]
            results.setdefault(label, {})[method] = metrics
    return {
        "format": "gmpcc-bench-1",
        "config": {
            "scenarios": {label: dataclasses.asdict(sc) for label, sc in zip(plan.labels, plan.scenarios)},
            "methods": plan.methods,
            "skipped_methods": plan.skipped,
            "runs": plan.runs,
            "seed": plan.seed,
            "seeds": [plan.seed, plan.seed + plan.runs - 1],
            "jobs": plan.jobs,
            "oracle_predictions": plan.options.oracle_predictions,
            "through_codec": plan.options.through_codec,
            "sim": dataclasses.asdict(plan.options),
            "world": dataclasses.asdict(WorldConfig()),
            "config_files": plan.config_sources,
            "services": plan.service_configs,
        },
        "elapsed_s": elapsed,
        "results": results,
    }


def _mean_std(d: dict | None, digits: int = 1) -> str:
    if not d or d.get("mean") is None:
        return "-"
    return f"{d['mean']:.{digits}f} ({d['std']:.{digits}f})"


def markdown_table(doc: dict) -> str:
    """Our rows beside the paper's Table II: per scenario, the paper's row then ours per method."""
    from sim.paper import METHOD_TITLES, PAPER_RUNS, SCENARIO_TITLES, TABLE_II

    cfg = doc["config"]
    lines = [
        f"Lockstep bench: {cfg['runs']} runs per scenario and method, seeds {cfg['seeds'][0]}.."
        f"{cfg['seeds'][1]}, predictions: {'oracle' if cfg['oracle_predictions'] else 'Kalman predictor'}. "
        f"Paper: {PAPER_RUNS} runs, C++ on an Intel i5 at 2.6 GHz (durations not comparable: road length unknown).",
        "",
        "| scenario | method | source | task duration [s] | collisions | timeouts | computation [ms] "
        "| high-level planning [ms] | min clearance [m] | safety [% of ticks] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, per_method in doc["results"].items():
        title = SCENARIO_TITLES.get(label, label)
        for method, m in per_method.items():
            mtitle = METHOD_TITLES.get(method, method)
            paper = TABLE_II.get((label, method))
            if paper is not None:
                (d, ds), col, (c, cs), hl = paper
                hl_s = f"{hl[0]:.1f} ({hl[1]:.1f})" if hl else "-"
                lines.append(f"| {title} | {mtitle} | paper | {d:.1f} ({ds:.1f}) | {col} | - "
                             f"| {c:.1f} ({cs:.1f}) | {hl_s} | - | - |")
            comp = m["compute_ms"]
            local = comp.get("mpcc") or comp.get("orca") or comp.get("straight")
            clear = m["min_clearance_m"]
            lines.append(
                f"| {title} | {mtitle} | ours | {_mean_std(m['task_duration_s'])} "
                f"| {m['collision_runs']} / {m['runs']} | {m['timeouts']}"
                f"{' (' + str(m['errors']) + ' failed)' if m['errors'] else ''} "
                f"| {_mean_std(local)} | {_mean_std(comp.get('guidance'))} "
                f"| {'-' if clear is None else f'{clear:.2f}'} | {_safety_share(m)} |")
    lines += [""] + social_table(doc)
    if cfg.get("skipped_methods"):
        lines += ["", "Skipped: " + "; ".join(f"{k}: {v}" for k, v in cfg["skipped_methods"].items())]
    return "\n".join(lines) + "\n"


def _num(x, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


def social_table(doc: dict) -> list[str]:
    """The corridor metrics of EXPERIMENTS.md ("Harder worlds") per scenario and method, with
    T-MPC++'s reported figures beside the corridor scenarios."""
    from sim.paper import METHOD_TITLES, SCENARIO_TITLES, TMPC_PP

    lines = ["| scenario | method | source | safe runs | severe collisions | median duration [s] "
             "| intimate zone [s] | personal zone [s] | path irregularity [rad/m] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, per_method in doc["results"].items():
        title = SCENARIO_TITLES.get(label, label)
        if label in TMPC_PP:
            safe_pct, median_s = TMPC_PP[label]
            lines.append(f"| {title} | T-MPC++ | reported | {safe_pct} % | - | {median_s:.1f} "
                         f"| - | - | - |")
        for method, m in per_method.items():
            runs = m["runs"]
            pct = 100.0 * m["safe_runs"] / runs if runs else 0.0
            zones = m["personal_space_s"]
            lines.append(
                f"| {title} | {METHOD_TITLES.get(method, method)} | ours "
                f"| {m['safe_runs']} / {runs} ({pct:.0f} %) | {m['severe_collision_runs']} "
                f"| {_num(m['task_duration_s']['median'], '.1f')} | {_num(zones['intimate'])} "
                f"| {_num(zones['personal'])} | {_num(m['path_irregularity_rad'], '.3f')} |")
    return lines


def _safety_share(m: dict) -> str:
    """Ticks on which the robot bridge's safety layer changed the command, in % of its ticks,
    and in how many runs."""
    ticks = m.get("bridge_ticks") or 0
    if not ticks:
        return "-"
    return f"{100.0 * m['safety_ticks'] / ticks:.2f} ({m['safety_runs']} runs)"


def run(args) -> int:
    try:
        plan = make_plan(args)
    except ConfigError as exc:
        print(f"gmpcc bench: error: {exc}", file=sys.stderr)
        return 2
    except MethodUnavailable as exc:
        print(f"gmpcc bench: error: {exc}", file=sys.stderr)
        return 2
    for name, reason in plan.skipped.items():
        print(f"gmpcc bench: skipping method {name}: {reason}", file=sys.stderr)
    total = plan.runs * len(plan.scenarios) * len(plan.methods)
    progress = Progress(total, enabled=not args.no_progress)
    import tempfile
    try:
        with tempfile.TemporaryDirectory(prefix="gmpcc-bench-") as folder:
            plan.config_paths = snapshot_configs(plan, folder)
            doc = run_bench(plan, progress)
    except MethodUnavailable as exc:
        print(f"gmpcc bench: error: {exc}", file=sys.stderr)
        return 2
    table = markdown_table(doc)
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1, default=_json_default) + "\n")
    if args.table:
        Path(args.table).write_text(table)
    print(table, end="")
    errors = [(label, method, r) for label, per in doc["results"].items()
              for method, m in per.items() for r in m["run_records"] if r["outcome"] == ERROR]
    for label, method, r in errors[:20]:
        print(f"gmpcc bench: run failed: {label} {method} seed {r['seed']}: {r['error']}",
              file=sys.stderr)
    return 1 if errors else 0


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
