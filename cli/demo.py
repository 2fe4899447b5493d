"""`gmpcc demo`: the whole planner as separate processes on one scenario, in real time.

    gmpcc demo [--scenario NAME|FILE] [--method guidance|lmpcc|tmpc] [--seed N] [--json PATH]
               [--plot PATH] [--rates SERVICE=HZ,...] [--placement FILE] [--set SERVICE.KEY=VALUE]

Starts the services the method needs (guidance: robot_bridge, predictor, guidance, mpcc;
lmpcc: no guidance planner, as in the lockstep simulation; tmpc: those of guidance with the MPCC
as T-MPC's selecting controller, plus the placement's planner workers, by default
deploy/tmpc-local.yaml's two) as separate OS processes
(`python -m cli service NAME ...`, fresh interpreters), Zenoh peers on loopback with no
router: every process listens on its own free port and connects to the others', under a fresh
namespace, so a running `gmpcc launch` is never disturbed. Rates, service configs and build_node
options come from the placement (default deploy/local.yaml; its endpoints and namespace are not
used), then `--rates` and `--set` on top.

The mission starts once every service is alive and linked (t0): this process then publishes the
scenario's pedestrian detections at 20 Hz (true positions at t - t0 plus the scenario's noise,
seed `--seed`) and the reference path at t0 and every second. The robot bridge publishes no path
itself, so the robot stands until t0, like the lockstep simulation's robot at t = 0. The run ends
when the robot passes the end of the path or at the scenario's time limit; every process is
stopped by PID and the summary printed: outcome, task duration, collisions (robot states against
the true pedestrian positions, checked at least every 0.05 s), minimum clearance, and each
service's timing from its diagnostics (achieved rate, compute ms p50/p95/max, overruns, pid).

`--json` writes the summary with the metric names of EXPERIMENTS.md (runs, collision_runs,
timeouts, task_duration_s, min_clearance_m, compute_ms per component, run_records) plus
`services: {name: {pid, host, target_hz, rate_hz, compute_ms: {mean, std, p50, p95, max, count},
overruns, rejected, ticks, windows, pids, extra}}` (extra: the service's last diagnostics extra)
and `mission` (t0, readiness wait, messages sent and received, this process's CPU). compute_ms
comes from the ~1 s diagnostics windows: mean tick-weighted, p50/p95 the tick-weighted median of
the windows' p50/p95, max the largest, std null (not carried by the windows). See docs/demo.md.

Exit code: 0 the robot passed the goal without collision; 1 the run finished with a collision or
timed out (or was interrupted); 2 bad arguments, scenario or config; 3 a service failed to start, died, or never
became ready (its log's tail is printed; logs are kept, see --log-dir).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from cli.signals import stop_on_signals
from common.config import ConfigError, WorldConfig, load_yaml, parse_pairs
from common.placement import LOCAL_PLACEMENT, load_placement
from common.registry import METHOD_OVERRIDES, METHOD_SERVICES
from common.security import HARNESS_IDENTITIES

EXIT_OK, EXIT_FAILED_RUN, EXIT_USAGE, EXIT_SERVICES = 0, 1, 2, 3
METHODS = ("guidance", "lmpcc", "tmpc")
# T-MPC's demo: its planners on Zenoh worker processes (docs/tmpc.md), unless --placement
TMPC_LOCAL_PLACEMENT = LOCAL_PLACEMENT.with_name("tmpc-local.yaml")
WORKER_FACTORY = "services.mpcc_worker.node:build_node"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="headon-2", metavar="NAME|FILE",
                   help="built-in scenario (headon-2, random-N) or a scenario YAML "
                        "(default %(default)s)")
    p.add_argument("--method", choices=METHODS, default="guidance",
                   help="guidance: Guidance-MPCC; lmpcc: the MPCC alone; tmpc: T-MPC++ with its "
                        "planners on Zenoh workers (deploy/tmpc-local.yaml; default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (default %(default)s)")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--plot", metavar="PATH", help="draw the run (top view) into a PNG")
    add_mission_arguments(p)
    p.add_argument("--detection-rate", type=float, default=20.0, metavar="HZ",
                   help="rate of the injected detections (default %(default)s)")
    p.add_argument("--no-ids", action="store_true",
                   help="detections without ids (the predictor associates)")
    p.add_argument("--plans-every", type=int, default=10, metavar="N",
                   help="--plot: draw every N-th MPCC plan (0: none; default %(default)s)")
    p.add_argument("--quiet", action="store_true", help="only the summary")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="record every message of the run into an MCAP file (as gmpcc record)")
    p.add_argument("--view", nargs="?", const=8765, type=int, default=None, metavar="PORT",
                   help="serve the live scene and timing to Foxglove (as gmpcc view; default "
                        "port 8765)")
    p.add_argument("--secure", action="store_true",
                   help="TLS only, each service proving its identity under the access rules "
                        "(docs/security.md), with certificates made in a temporary folder")


def add_mission_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a mission's service processes (`gmpcc demo`, `gmpcc bench latency`)."""
    p.add_argument("--rates", default="", metavar="SERVICE=HZ,...",
                   help="tick rates over the placement's, e.g. guidance=10,mpcc=20")
    p.add_argument("--placement", default=None, metavar="FILE",
                   help="rates, configs and options of the services (endpoints and namespace "
                        "are the mission's own; default deploy/local.yaml, for --method tmpc "
                        "deploy/tmpc-local.yaml)")
    p.add_argument("--config", action="append", default=[], metavar="SERVICE=FILE",
                   help="a service's config YAML (repeatable)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SERVICE.KEY=VALUE", help="a build_node override (VALUE read as YAML; "
                                                     "repeatable), e.g. guidance.propagation=false")
    p.add_argument("--factory", action="append", default=[], metavar="SERVICE=MODULE:FUNCTION",
                   help="build SERVICE with another factory (test stand-ins; repeatable)")
    p.add_argument("--world", default=None, metavar="FILE", help="WorldConfig YAML")
    p.add_argument("--ready-timeout", type=float, default=120.0, metavar="S",
                   help="longest wait for every service to be alive and linked "
                        "(default %(default)s)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="keep the services' logs here (default: a temporary folder, removed "
                        "after a successful run)")


def mission_setup(args: argparse.Namespace, scenario) -> tuple[WorldConfig, dict]:
    """The world of a mission (`--world` or the default, with the scenario's road width) and
    its services' plan from the options of `add_mission_arguments` (`plan_services`); raises
    ConfigError naming a bad item."""
    world = load_yaml(WorldConfig, args.world) if args.world else WorldConfig()
    world = dataclasses.replace(world, road_width_m=scenario.road_width_m)
    placement = args.placement or str(TMPC_LOCAL_PLACEMENT if args.method == "tmpc"
                                      else LOCAL_PLACEMENT)
    plan = plan_services(args.method, scenario, world, placement=placement,
                         rates=args.rates, configs=args.config, factories=args.factory,
                         overrides=args.overrides)
    return world, plan


def parse_rates(text: str) -> dict[str, float]:
    """'guidance=10,mpcc=20' -> {'guidance': 10.0, 'mpcc': 20.0} (rates must be positive)."""
    rates = {}
    items = [t for t in text.split(",") if t.strip()]
    for name, value in parse_pairs(items, "--rates", "SERVICE=HZ").items():
        try:
            hz = float(value)
        except ValueError:
            raise ConfigError("--rates", f"{name}={value!r} is not a number") from None
        if not hz > 0:
            raise ConfigError("--rates", f"{name}: rate must be positive, got {hz}")
        rates[name] = hz
    return rates


def _overrides(items: list[str]) -> dict[str, dict]:
    """SERVICE.KEY=VALUE items -> {SERVICE: {KEY: VALUE}} (VALUE read as YAML)."""
    out: dict[str, dict] = {}
    for lhs, value in parse_pairs(items, "--set", "SERVICE.KEY=VALUE", yaml_values=True).items():
        if "." not in lhs:
            raise ConfigError("--set", f"expected SERVICE.KEY=VALUE, got {lhs!r} as the key")
        service, key = lhs.split(".", 1)
        out.setdefault(service.strip(), {})[key.strip()] = value
    return out


def plan_services(method: str, scenario, world, *, placement: str = str(LOCAL_PLACEMENT),
                  rates: str | dict = "", configs: list[str] | dict = (),
                  factories: list[str] | dict = (), overrides: list[str] | dict = ()) -> dict:
    """Names, rates, configs, options and factories of a mission's services (no processes):
    the placement's, then `rates` ('guidance=10,mpcc=20'), `configs` (SERVICE=FILE),
    `factories` (SERVICE=MODULE:FUNCTION) and `overrides` (SERVICE.KEY=VALUE) on top, and the
    robot bridge options of a mission (`orchestration.mission.bridge_options`). The method is the set of
    services, as in the lockstep simulation: LMPCC is the MPCC with no guidance service (it then
    follows the reference path). Shared by `gmpcc demo` and
    `gmpcc bench latency`; raises ConfigError naming a bad item."""
    from orchestration.mission import bridge_options

    place = load_placement(placement)
    names = list(METHOD_SERVICES[method])
    if method == "tmpc":   # and the placement's T-MPC planner workers
        names += [n for n, s in place.services.items()
                  if n not in names and (s.module == WORKER_FACTORY or n == "mpcc_worker")]
    placed = {n: place.services[n] for n in names if n in place.services}
    out_rates = {n: s.rate_hz for n, s in placed.items() if s.rate_hz}
    out_configs = {n: place.resolve(s.config) for n, s in placed.items() if s.config}
    out_factories = {n: s.module for n, s in placed.items() if s.module}
    # the method's overrides (the lockstep simulation's, common.registry) under the placement's
    options = {n: {**METHOD_OVERRIDES.get(method, {}).get(n, {}),
                   **(dict(placed[n].options) if n in placed else {})} for n in names}
    out_rates.update(rates if isinstance(rates, dict) else parse_rates(rates))
    out_configs.update(configs if isinstance(configs, dict)
                       else parse_pairs(configs, "--config", "SERVICE=FILE"))
    out_factories.update(factories if isinstance(factories, dict)
                         else parse_pairs(factories, "--factory", "SERVICE=MODULE:FUNCTION"))
    options["robot_bridge"] = {**options.get("robot_bridge", {}), **bridge_options(scenario)}
    extra = overrides if isinstance(overrides, dict) else _overrides(list(overrides))
    for service, kv in extra.items():
        options.setdefault(service, {}).update(kv)
    for what, d in (("--rates", out_rates), ("--config", out_configs), ("--set", options),
                    ("--factory", out_factories)):
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ConfigError(what, f"{', '.join(unknown)} not among this method's services "
                                    f"({', '.join(names)})")
    for n, path in out_configs.items():
        if not Path(path).is_file():
            raise ConfigError("--config", f"{n}: no such file {path!r}")
    return {"names": names, "rates_hz": out_rates, "configs": out_configs, "options": options,
            "factories": out_factories}


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def timing_table(services: dict) -> str:
    """The per-service timing table of a summary's `services`."""
    rows = [f"{'SERVICE':<14}{'PID':>8}{'TARGET Hz':>11}{'RATE Hz':>9}{'P50 ms':>9}{'P95 ms':>9}"
            f"{'MAX ms':>9}{'OVERRUNS':>10}{'REJECTED':>10}"]
    for name, s in services.items():
        c = s["compute_ms"]
        rows.append(f"{name:<14}{_fmt(s['pid'], 'd'):>8}{_fmt(s['target_hz'], '.1f'):>11}"
                    f"{_fmt(s['rate_hz'], '.1f'):>9}{_fmt(c['p50'], '.2f'):>9}"
                    f"{_fmt(c['p95'], '.2f'):>9}{_fmt(c['max'], '.2f'):>9}"
                    f"{_fmt(s['overruns'], 'd'):>10}{_fmt(s['rejected'], 'd'):>10}")
    return "\n".join(rows)


def _own_cpu_s() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def summary_doc(args, scenario, plan, namespace, mission, wall_s: float) -> dict:
    """The JSON document of a finished demo run."""
    from orchestration.mission import TIMED_COMPONENTS
    from sim.metrics import aggregate

    rec = mission.record
    metrics = aggregate([rec], {})
    metrics.pop("compute_ms_quantiles", None)
    order = [n for n in plan["names"] if n in mission.services]
    services = {n: {k: mission.services[n][k] for k in
                    ("pid", "host", "target_hz", "rate_hz", "compute_ms", "ticks", "overruns",
                     "rejected", "tick_errors", "windows", "extra")} for n in order}
    metrics["compute_ms"] = {n: s["compute_ms"] for n, s in services.items()
                             if n in TIMED_COMPONENTS}
    obs = mission.observer
    return {
        "format": "gmpcc-demo-1",
        "scenario": scenario.name, "method": args.method, "seed": args.seed,
        "outcome": rec.outcome, "duration_s": rec.duration_s, "collided": rec.collided,
        "first_collision_s": rec.first_collision_s,
        **metrics,
        "run_records": [rec.to_dict()],
        "services": services,
        "rates_hz": {n: s["target_hz"] for n, s in services.items()},
        "mission": {
            "namespace": namespace, "t0_s": mission.t0_s, "ready_s": round(mission.ready_s, 3),
            "mission_wall_s": round(mission.end_s - mission.t0_s, 3), "wall_s": round(wall_s, 3),
            "detections_sent": mission.detections_sent, "paths_sent": mission.paths_sent,
            "states_received": mission.states_received, "clearance_checks": obs.checks,
            "time_limit_s": scenario.time_limit_s,
            # this process only (the services are measured by their diagnostics)
            "demo_cpu_s": round(_own_cpu_s(), 3),
        },
    }


def run(args: argparse.Namespace) -> int:
    from sim.scenarios import load_scenario

    t_start = time.monotonic()
    try:
        scenario = load_scenario(args.scenario)
        world, plan = mission_setup(args, scenario)
        if not args.detection_rate > 0:
            raise ConfigError("--detection-rate", "must be positive")
        if args.record and not Path(args.record).resolve().parent.is_dir():
            raise ConfigError("--record", f"no folder for {args.record}")
    except ConfigError as exc:
        print(f"gmpcc demo: {exc}", file=sys.stderr)
        return EXIT_USAGE

    # zenoh (through orchestration) only once the arguments are good
    from common.runtime.client import harness_client
    from orchestration.processes import OrchestraError, ServiceGroup, fresh_namespace, loopback_plan

    namespace = fresh_namespace("demo")
    keep_logs = args.log_dir is not None
    log_dir = Path(args.log_dir) if keep_logs else Path(tempfile.mkdtemp(prefix="gmpcc-demo-"))
    certs = demo_certs(log_dir) if args.secure else None
    specs, me = loopback_plan(plan["names"], rates_hz=plan["rates_hz"], configs=plan["configs"],
                              options=plan["options"], factories=plan["factories"],
                              world=args.world, certs=certs)
    group = ServiceGroup(specs, namespace, log_dir)
    stop, restore_signals = stop_on_signals()
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    say(f"gmpcc demo: {scenario.name}, method {args.method}, seed {args.seed}: starting "
        f"{', '.join(plan['names'])} (namespace {namespace}, logs {log_dir})")
    say("gmpcc demo: watch it live with: gmpcc monitor --ns " + namespace + " "
        + " ".join(f"-e {ep}" for ep in group.listen_endpoints())
        + (f" --certs {certs}" if certs else ""))
    mission = None
    code = EXIT_SERVICES
    try:
        # this process is the world: the detections, and the path the bridge leaves to it
        with harness_client(group.client_options(listen=(me,), identity=HARNESS_IDENTITIES[0]),
                            namespace, HARNESS_IDENTITIES) as link:
            recorder = _record_loop(link, namespace, args, say)
            try:
                group.start()
                say("gmpcc demo: pids " + ", ".join(f"{n} {p}" for n, p in group.pids.items())
                    + "; waiting until every service is alive and linked")
                mission = _mission(group, link, scenario, args, world, stop, say)
            finally:
                codes = group.stop()
                if recorder is not None:
                    recorder.stop()
        bad_exit = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGTERM)}
        if bad_exit:
            say(f"gmpcc demo: services exited with {bad_exit}")
    except OrchestraError as exc:
        print(f"gmpcc demo: {exc}", file=sys.stderr)
        print(f"gmpcc demo: logs kept in {log_dir}", file=sys.stderr)
        return EXIT_SERVICES
    finally:
        restore_signals()
    if mission is None:   # interrupted before the mission started
        print("gmpcc demo: interrupted", file=sys.stderr)
        return EXIT_SERVICES

    wall_s = time.monotonic() - t_start
    doc = summary_doc(args, scenario, plan, namespace, mission, wall_s)
    rec = mission.record
    ok = rec.outcome == "success" and not rec.collided
    code = EXIT_OK if ok else EXIT_FAILED_RUN
    outcome = (f"{rec.outcome} in {rec.duration_s:.2f} s" if rec.duration_s is not None
               else rec.outcome)
    clear = "-" if doc["min_clearance_m"] is None else f"{doc['min_clearance_m']:.3f} m"
    print(f"gmpcc demo: {scenario.name}, {args.method}, seed {args.seed}: {outcome}; "
          f"collisions: {doc['collision_runs']} run ({rec.collision_steps} checks in collision"
          + (f", first at {rec.first_collision_s:.2f} s" if rec.first_collision_s is not None
             else "") + f"); min clearance {clear}")
    print(timing_table(doc["services"]))
    workers = doc["services"].get("mpcc", {}).get("extra", {}).get("worker_answered")
    for w in workers or ():    # T-MPC's Zenoh workers, as the controller saw them
        e = doc["services"]["mpcc"]["extra"]
        print(f"tmpc worker {w}: {e['worker_answered'][w]} answers in time, "
              f"{e['worker_late'][w]} late, {e['worker_dropped'][w]} dropped; round trip "
              f"{_fmt(e['worker_wait_ms_p50'][w], '.1f')}/{_fmt(e['worker_wait_ms_max'][w], '.1f')} ms p50/max")
    if workers:
        e = doc["services"]["mpcc"]["extra"]
        print(f"tmpc: {e.get('decided_early', 0)} of {e.get('planned_count', '-')} commands sent "
              "before the workers were asked (the plan of the guidance's choice clear)")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if args.plot:
        _plot(mission, scenario, args, world)
    if ok and not keep_logs:
        shutil.rmtree(log_dir, ignore_errors=True)
    elif not ok:
        say(f"gmpcc demo: logs kept in {log_dir}")
    return code


def demo_certs(log_dir: Path) -> str:
    """Certificates for one secure run (demo, bench latency), in its (temporary or kept) log
    folder."""
    from common.certs import make_certs
    from common.security import IDENTITIES

    make_certs(log_dir / "certs", IDENTITIES, days=1, force=True)   # the run's own folder
    return str(log_dir / "certs")


def _record_loop(link, namespace, args, say):
    """The recorder and live viewer of --record / --view, listening from the demo's own session
    in a thread (None without either)."""
    if not args.record and args.view is None:
        return None
    from record.loop import RecordLoop

    sinks = []
    if args.record:
        from record.mcap_log import McapSink
        sinks.append(McapSink(args.record, namespace))
        say(f"gmpcc demo: recording into {args.record}")
    if args.view is not None:
        from record.live import FoxgloveSink
        try:
            sinks.append(FoxgloveSink(port=args.view))
        except Exception as exc:  # noqa: BLE001 - the SDK missing, or the port taken
            for sink in sinks:
                sink.close()
            raise ConfigError("--view", str(exc)) from None
        say(f"gmpcc demo: Foxglove viewer on ws://127.0.0.1:{sinks[-1].port} (docs/view.md)")
    return RecordLoop(link, sinks).start()


def _mission(group, link, scenario, args, world, stop, say):
    from orchestration.mission import run_mission

    def started(ready_s):
        say(f"gmpcc demo: all services ready after {ready_s:.1f} s; mission started")

    mission = run_mission(group, link, scenario, args.seed, world=world,
                          detection_rate_hz=args.detection_rate, with_ids=not args.no_ids,
                          ready_timeout_s=args.ready_timeout,
                          plan_every=args.plans_every if args.plot else 0, stop_event=stop,
                          on_start=started)
    return mission


def _plot(mission, scenario, args, world) -> None:
    from sim.plots import plot_run

    result = mission.observer.run_result(scenario, args.method, args.seed, mission.record,
                                         plans=mission.plans, road_width_m=scenario.road_width_m)
    rec = mission.record
    path = plot_run(result, args.plot, title=(
        f"gmpcc demo ({len(mission.services)} processes, real time): {scenario.name}, "
        f"{args.method}, seed {args.seed}: {rec.outcome}"
        + (f" in {rec.duration_s:.2f} s" if rec.duration_s else "")
        + f", min clearance {rec.min_clearance_m:.2f} m" + (", COLLISION" if rec.collided else "")))
    print(f"gmpcc demo: plot written to {path}", file=sys.stderr)
