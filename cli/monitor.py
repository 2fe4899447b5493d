"""`gmpcc monitor`: a live table of every service seen on the namespace.

State (alive/gone) comes from the liveliness tokens `<ns>/alive/<service>`: a killed service is
gone within milliseconds, a frozen one after its lease (1 s by default). Timing comes from
`<ns>/diag/<service>` (about once a second): target and achieved rate, compute ms p50/p95/max,
overruns, rejected messages, per-input age of the newest message. The robot's mission comes
from `<ns>/mission/status` (the robot bridge's, every second and at every change).

    gmpcc monitor                    table refreshed every --period s (default 1)
    gmpcc monitor --json             one JSON snapshot per line, every --period s
    gmpcc monitor --once --json      one snapshot, then exit; waits up to --wait s (default 2.5)
                                     for a diagnostics message from every live service
Snapshot: {"services": {NAME: {"alive", "host", "pid", "target_hz", "rate_hz",
           "compute_ms": {"p50", "p95", "max"}, "overruns", "rejected", "inputs": {...},
           "links": {ENDPOINT: IDENTITY or null}}}, "not_linked": [TEXT, ...],
           "mission": {"id", "state", "reason", "progress_m", "remaining_m", ...} or null}
          and for the robot bridge "safety": {"enabled", "reason" (last tick's, "" when it
          passed), "interventions" (ticks), "stops" (ticks braked), "yields" (ticks on which it let
          the command through because it kept clearer than any intervention), "source" (predictions,
          detections or none), "ms_p50", "ms_max"}; the table shows it in a line of its own.
("links" only for a service that connects to endpoints, "not_linked" only when one has no link)
          and with T-MPC planner workers "tmpc_workers": {NAME: {"alive", "planners", "solve_ms":
          {"p50", "max"} (its own solves over its last window), "late_self" (solves it finished
          after the deadline), "superseded" (problems it skipped for a newer one), "controller",
          "answered", "late", "dropped" (the controller's counts: answers in time, missed
          deadlines, malformed or stale answers), "wait_ms": {"p50", "max"} (the round trip of
          its answers, sent to arrived)}}; the table shows a line per worker.

Links: a service's connect endpoints without a link (its diagnostics' links; with TLS a failed
handshake is otherwise only retried, zenoh issue #2720) and this monitor's own, each listed as
NOT LINKED under the table, the monitor's with the reason its own TLS handshake finds.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from cli.signals import stop_on_signals
from cli.mission_tool import describe
from common import codec, keys
from common import messages as m
from common.runtime.links import link_status, probe_reason
from common.runtime.session import SessionOptions, add_zenoh_arguments, open_session
from common.runtime.tap import LivelinessWatch, Tap


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--json", action="store_true", help="JSON snapshots instead of a table")
    p.add_argument("--wait", type=float, default=2.5, metavar="S",
                   help="with --once: longest wait for every live service's diagnostics "
                        "(and the mission status), s")
    p.add_argument("--period", type=float, default=1.0, metavar="S", help="refresh period, s")
    p.add_argument("--count", type=int, default=0, metavar="N",
                   help="stop after N refreshes (0: until Ctrl-C)")
    add_zenoh_arguments(p)


class MonitorState:
    """What the monitor knows about each service: liveliness and the newest diagnostics."""

    def __init__(self, namespace: str):
        self.namespace = namespace
        self.alive: dict[str, bool] = {}
        self.diag: dict[str, m.ServiceDiagnostics] = {}
        self.rejected_diag = 0
        self.own_links: dict[str, str | None] = {}   # this monitor's connect endpoints
        self.own_reasons: dict[str, str] = {}        # why one of them has no link
        self.mission: m.MissionStatus | None = None

    def _service(self, full_key: str, prefix: str) -> str:
        return keys.split(self.namespace, full_key)[len(prefix) + 1:]

    def update(self, alive_events, diag_items, mission_items=()) -> None:
        for key, alive, _t in alive_events:
            self.alive[self._service(key, keys.ALIVE_PREFIX)] = alive
        for key, payload, _t in diag_items:
            try:
                msg = codec.decode(payload, expected=m.ServiceDiagnostics)
            except codec.DecodeError:
                self.rejected_diag += 1
                continue
            self.diag[self._service(key, keys.DIAG_PREFIX)] = msg
        for _key, payload, _t in mission_items:
            try:
                status = codec.decode(payload, expected=m.MissionStatus)
            except codec.DecodeError:
                continue
            if status.state != "refused":   # a refusal answers a request, the mission goes on
                self.mission = status

    def complete(self) -> bool:
        """True once every live service has sent diagnostics and, with a live robot bridge, its
        mission status has come (both are published once a second)."""
        return (bool(self.alive) and all(name in self.diag for name, a in self.alive.items() if a)
                and (self.mission is not None or not self.alive.get("robot_bridge", False)))

    def snapshot(self) -> dict:
        services = {}
        for name in sorted(set(self.alive) | set(self.diag)):
            d = self.diag.get(name)
            services[name] = {
                "alive": self.alive.get(name, False),
                "host": d.host if d else None,
                "pid": d.pid if d else None,
                "target_hz": d.target_hz if d else None,
                "rate_hz": d.rate_hz if d else None,
                "compute_ms": {"p50": d.compute_ms_p50 if d else None,
                               "p95": d.compute_ms_p95 if d else None,
                               "max": d.compute_ms_max if d else None},
                "overruns": d.overruns if d else None,
                "rejected": d.rejected if d else None,
                "inputs": dict(d.inputs) if d else {},
            }
            links = (d.extra or {}).get("links") if d else None
            if links:   # a service that connects to other endpoints
                services[name]["links"] = dict(links)
            if d and "safety_enabled" in d.extra:   # the robot bridge's safety layer
                services[name]["safety"] = {k: d.extra.get(f"safety_{k}") for k in SAFETY_FIELDS}
        not_linked = [f"{name} -> {ep}" for name, s in services.items() if s["alive"]
                      for ep, who in s.get("links", {}).items() if who is None]
        not_linked += [f"monitor -> {ep}: {self.own_reasons.get(ep, 'no link')}"
                       for ep, who in self.own_links.items() if who is None]
        snap = {"services": services,
                "mission": None if self.mission is None else codec.to_plain(self.mission)}
        workers = self._tmpc_workers(services)
        if workers:
            snap["tmpc_workers"] = workers
        if not_linked:
            snap["not_linked"] = not_linked
        return snap


    def _tmpc_workers(self, services: dict) -> dict:
        """T-MPC planner workers (docs/tmpc.md): each one's own solve time (its diagnostics) and
        what its controller (the MPCC) saw of it: answers in time, late, dropped, the wait."""
        out: dict = {}
        for name, d in self.diag.items():
            extra = d.extra or {}
            if "serve_solve" in extra:          # a worker's own diagnostics
                w = out.setdefault(name, {})
                w.update({"alive": services.get(name, {}).get("alive", False),
                          "planners": extra.get("planners"),
                          "solve_ms": {"p50": extra.get("solve_ms_p50"),
                                       "max": extra.get("solve_ms_max")},
                          "late_self": extra.get("late"),
                          "superseded": (extra.get("serve_solve") or {}).get("superseded")})
            answered = extra.get("worker_answered")
            if isinstance(answered, dict):      # a controller's view of its workers
                for wname in answered:
                    w = out.setdefault(wname, {})
                    w.setdefault("alive", services.get(wname, {}).get("alive", False))
                    w.update({"controller": name, "answered": answered.get(wname),
                              "late": (extra.get("worker_late") or {}).get(wname),
                              "dropped": (extra.get("worker_dropped") or {}).get(wname),
                              "wait_ms": {"p50": (extra.get("worker_wait_ms_p50") or {}).get(wname),
                                          "max": (extra.get("worker_wait_ms_max") or {}).get(wname)}})
        return dict(sorted(out.items()))


# the robot bridge's safety layer, as its diagnostics give it (extra "safety_<field>")
SAFETY_FIELDS = ("enabled", "reason", "interventions", "stops", "yields", "source", "ms_p50",
                 "ms_max")


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def render_table(snapshot: dict) -> str:
    """A fixed-width table of a snapshot (one row per service)."""
    head = (f"{'SERVICE':<14}{'STATE':<7}{'HOST':<12}{'PID':>8}{'TARGET':>8}{'RATE':>8}"
            f"{'P50ms':>8}{'P95ms':>8}{'MAXms':>8}{'OVR':>6}{'REJ':>6}  INPUTS (age ms/rejected)")
    rows = [head]
    for name, s in snapshot["services"].items():
        ins = []
        for iname, i in s["inputs"].items():
            age = i.get("age_s", -1.0)
            age_txt = "never" if age is None or age < 0 else f"{age * 1e3:.0f}"
            ins.append(f"{iname}={age_txt}/{i.get('rejected', 0)}")
        c = s["compute_ms"]
        rows.append(
            f"{name:<14}{'alive' if s['alive'] else 'GONE':<7}{(s['host'] or '-')[:11]:<12}"
            f"{_fmt(s['pid'], 'd'):>8}{_fmt(s['target_hz'], '.1f'):>8}{_fmt(s['rate_hz'], '.1f'):>8}"
            f"{_fmt(c['p50'], '.2f'):>8}{_fmt(c['p95'], '.2f'):>8}{_fmt(c['max'], '.2f'):>8}"
            f"{_fmt(s['overruns'], 'd'):>6}{_fmt(s['rejected'], 'd'):>6}  {' '.join(ins)}")
    if len(rows) == 1:
        rows.append("(no service seen yet)")
    rows += [f"NOT LINKED {text}" for text in snapshot.get("not_linked", ())]
    mission = snapshot.get("mission")
    if mission is not None:
        rows.append("MISSION: " + describe(m.MissionStatus(**{
            k: v for k, v in mission.items() if k != "type"})))
    for name, s in snapshot["services"].items():
        sf = s.get("safety")
        if sf:
            state = "on" if sf["enabled"] else "OFF"
            rows.append(f"{name} safety {state}: last {sf['reason'] or 'passed'}, "
                        f"{sf['interventions']} ticks intervened ({sf['stops']} braking), "
                        f"{sf['yields'] or 0} yielded to the planner, "
                        f"pedestrians from {sf['source']}, check {_fmt(sf['ms_p50'], '.2f')}/"
                        f"{_fmt(sf['ms_max'], '.2f')} ms p50/max")
    for name, w in snapshot.get("tmpc_workers", {}).items():
        solve, wait = w.get("solve_ms") or {}, w.get("wait_ms") or {}
        rows.append(f"tmpc worker {name} {'alive' if w.get('alive') else 'GONE'} planners "
                    f"{w.get('planners', '-')}: solve {_fmt(solve.get('p50'), '.2f')}/"
                    f"{_fmt(solve.get('max'), '.2f')} ms p50/max; at {w.get('controller', '-')}: "
                    f"{_fmt(w.get('answered'), 'd')} answered, {_fmt(w.get('late'), 'd')} late, "
                    f"{_fmt(w.get('dropped'), 'd')} dropped, round trip {_fmt(wait.get('p50'), '.2f')}/"
                    f"{_fmt(wait.get('max'), '.2f')} ms p50/max")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    stop, _restore = stop_on_signals()
    state = MonitorState(args.ns)
    opts = SessionOptions.from_args(args)
    with open_session(opts) as session:
        watch = LivelinessWatch(session, f"{args.ns}/{keys.ALIVE_PREFIX}/**")
        tap = Tap(session, f"{args.ns}/{keys.DIAG_PREFIX}/**")

        def own_links() -> None:
            state.own_links = link_status(session, opts.connect)
            for ep, who in state.own_links.items():
                if who is not None:
                    state.own_reasons.pop(ep, None)
                elif ep not in state.own_reasons:   # one probe per loss, not one per refresh
                    state.own_reasons[ep] = probe_reason(ep, opts.identity)

        missions = Tap(session, keys.key(args.ns, keys.MISSION_STATUS))
        try:
            if args.once:
                deadline = time.monotonic() + args.wait
                while not stop.is_set() and time.monotonic() < deadline:
                    state.update(watch.changes(), tap.take(0.05), missions.take())
                    if state.complete():
                        break
                state.update(watch.changes(), tap.take(), missions.take())
                own_links()
                print(json.dumps(state.snapshot()) if args.json else render_table(state.snapshot()))
                return 0
            refreshes = 0
            tty = sys.stdout.isatty() and not args.json
            next_t = time.monotonic()
            while not stop.is_set():
                next_t += args.period
                while not stop.is_set() and time.monotonic() < next_t:
                    state.update(watch.changes(), tap.take(min(0.05, args.period)),
                                 missions.take())
                state.update(watch.changes(), tap.take(), missions.take())
                own_links()
                snap = state.snapshot()
                if args.json:
                    print(json.dumps(snap), flush=True)
                else:
                    # clear the screen on a terminal; plain successive tables into a pipe
                    print(("\x1b[H\x1b[2J" if tty else "") + render_table(snap) + "\n", flush=True)
                refreshes += 1
                if args.count and refreshes >= args.count:
                    break
            return 0
        finally:
            missions.close()
            tap.close()
            watch.close()
