"""Two hosts on one machine for the system tests: the robot/laptop split in two network
namespaces, its service processes, the mission process and the record of a run.

`SplitRun` creates fresh namespaces `gm<hex>-robot` / `gm<hex>-laptop` and the `gm<hex>-link`
between them (deploy/netns.sh, a unique prefix per run, so tests and helpers running at the same
time never share addresses or ports), optionally shapes the link (`LinkShape`: delay, jitter and
loss, `netns.sh shape`) and measures it with a ping (deploy/shaped_link.py), starts the services of deploy/robot.yaml in the robot's namespace and those of
deploy/laptop.yaml in the laptop's, each as `gmpcc service NAME --placement FILE` in a fresh
interpreter under `ip netns exec` (which execs: the PID we hold is the service's), and the
mission process (tests/system/netns_mission.py: the world and the recorder, on the robot's side,
since this process cannot reach into the namespaces). `close()` stops every process by its PID
(SIGCONT first, so a frozen one can handle SIGTERM; SIGKILL if it does not exit) and deletes the
namespaces (netns.sh stops a shaping relay by its PID first); tests call it in a finalizer.

From `orchestration` (what `gmpcc demo` runs on): `ServiceGroup` (processes by PID),
`ServiceSpec` (here started from the placement files, `PlacedService`), `bridge_options` (the
robot held at rest until the mission's path at t0) and `RunObserver` (outcome, collisions and
clearance, here over the recorded states).

Every wait is on a condition of the recorded streams with a deadline (`wait`), never a sleep.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.config import WorldConfig
from common.messages import RobotState
from common.placement import DEPLOY_DIR, load_placement
from orchestration.mission import bridge_options
from orchestration.processes import ServiceGroup, ServiceSpec, stop_processes
from sim.judge import RunObserver
from sim.scenarios import load_scenario

ROOT = DEPLOY_DIR.parent
NETNS_SH = DEPLOY_DIR / "netns.sh"
SHAPED_LINK = DEPLOY_DIR / "shaped_link.py"
ROBOT_PLACEMENT = DEPLOY_DIR / "robot.yaml"
LAPTOP_PLACEMENT = DEPLOY_DIR / "laptop.yaml"
MISSION_LISTEN = "tcp/10.213.0.1:7459"   # the mission process, on the robot's side
LAPTOP_IP = "10.213.0.2"                 # deploy/netns.sh's default, as in deploy/laptop.yaml


def have_netns() -> bool:
    """True if this process may create network namespaces (root and `ip` present)."""
    if os.geteuid() != 0:
        return False
    try:
        return subprocess.run(["ip", "netns", "list"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@dataclass(frozen=True)
class LinkShape:
    """Each direction of the robot-laptop link: every packet waits delay_ms +- jitter_ms
    (uniform) and is lost with probability loss_pct % (`deploy/netns.sh shape`)."""

    delay_ms: float
    jitter_ms: float
    loss_pct: float

    def args(self) -> list[str]:
        return [f"{self.delay_ms:g}ms", f"{self.jitter_ms:g}ms", f"{self.loss_pct:g}%"]

    def __str__(self) -> str:
        return f"{self.delay_ms:g} +- {self.jitter_ms:g} ms, {self.loss_pct:g} % loss"


class NetnsPair:
    """The namespaces of deploy/netns.sh under one prefix: robot, laptop and the link between."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.is_up = False
        self.relay_pid: int | None = None   # the user-space link of `shape`, if it runs one

    def _sh(self, *args: str) -> str:
        r = subprocess.run(["bash", str(NETNS_SH), *args, self.prefix], capture_output=True,
                           text=True, timeout=30, env={**os.environ, "GMPCC_PYTHON": sys.executable})
        if r.returncode != 0:
            raise RuntimeError(f"netns.sh {' '.join(args)} {self.prefix}: {r.stderr.strip()}")
        return r.stdout

    def up(self) -> None:
        self.is_up = True   # before: a half-made pair is still torn down by down()
        self._sh("up")

    def down(self) -> None:
        if self.is_up:
            self._sh("down")
            self.is_up = False
        if self.relay_pid is not None:
            # netns.sh stopped it by its PID; were it still there, it would be ours to end
            if _is_relay(self.relay_pid):
                os.kill(self.relay_pid, signal.SIGKILL)
            self.relay_pid = None

    def shape(self, link: LinkShape) -> str:
        """Delay, jitter and loss on the link; returns how: "netem" or "relay" (user space)."""
        out = self._sh("shape", *link.args())
        match = re.search(r"\(relay, pid (\d+)\)", out)
        self.relay_pid = int(match.group(1)) if match else None
        return "relay" if match else "netem"

    def shape_off(self) -> None:
        self._sh("shape", "off")
        self.relay_pid = None

    def ping(self, count: int = 400, interval_ms: float = 5.0, wait_s: float = 1.0) -> dict:
        """Round trips from the robot to the laptop (ICMP, deploy/shaped_link.py ping)."""
        argv = [sys.executable, str(SHAPED_LINK), "ping", LAPTOP_IP, "--count", str(count),
                "--interval-ms", str(interval_ms), "--wait-s", str(wait_s)]
        r = subprocess.run(self.argv("robot", argv), capture_output=True, text=True,
                           timeout=60 + count * interval_ms / 1e3)
        if r.returncode != 0:
            raise RuntimeError(f"ping over {self.prefix}: {r.stderr.strip()}")
        return json.loads(r.stdout)

    def cut(self) -> float:
        """Take the veth link down; returns the wall time it was down."""
        self._sh("cut")
        return time.time()

    def restore(self) -> float:
        """Bring the link back; returns the wall time just before it was up again."""
        t = time.time()
        self._sh("restore")
        return t

    def argv(self, side: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", f"{self.prefix}-{side}", *argv]


def report(tag: str, **figures) -> None:
    """Print one `TAG {json}` line (pytest -s) and append the JSON to $GMPCC_FAULTS_REPORT if
    set: the figures of docs/faults.md, floats to the millisecond and millimetre."""
    rounded = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in figures.items()}
    line = json.dumps(rounded)
    print(f"\n{tag} {line}")
    path = os.environ.get("GMPCC_FAULTS_REPORT")
    if path:
        with open(path, "a") as f:
            f.write(line + "\n")


def _is_relay(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return SHAPED_LINK.name.encode() in f.read()
    except OSError:
        return False


class RunLog:
    """The mission's JSON lines, read incrementally; records by kind, in arrival order."""

    KINDS = ("alive", "ready", "t0", "state", "cmd", "plan", "guid", "pred", "diag", "peds")

    def __init__(self, path: Path):
        self.path = path
        self._offset = 0
        self._partial = ""
        self.by_kind: dict[str, list[dict]] = {k: [] for k in self.KINDS}

    def poll(self) -> "RunLog":
        if not self.path.exists():
            return self
        with open(self.path) as f:
            f.seek(self._offset)
            chunk = f.read()
            self._offset = f.tell()
        lines = (self._partial + chunk).split("\n")
        self._partial = lines.pop()   # a line not yet complete
        for line in lines:
            if line.strip():
                rec = json.loads(line)
                self.by_kind.setdefault(rec["k"], []).append(rec)
        return self

    def __getitem__(self, kind: str) -> list[dict]:
        return self.by_kind[kind]

    @property
    def t0(self) -> float | None:
        return self.by_kind["t0"][0]["t0"] if self.by_kind["t0"] else None

    def alive(self, svc: str) -> bool:
        events = [e for e in self.by_kind["alive"] if e["svc"] == svc]
        return bool(events) and events[-1]["alive"]

    def after(self, kind: str, t_s: float, key: str = "t") -> list[dict]:
        return [r for r in self.by_kind[kind] if r[key] > t_s]


class RecordedPedestrians:
    """The true pedestrian positions the mission process stepped and recorded (its "peds"
    lines: run time t [s], positions [m]), for the judge: linear in time between records, the
    first before the first record, extrapolated at the last records' velocity after the last.

    The scenario's own `PedestrianSet` cannot stand in for them: social-force pedestrians move
    only when stepped with the robot's state, which only the mission process saw."""

    def __init__(self, records: list[dict]):
        self.times_s = np.array([r["t"] for r in records], dtype=float)
        self.positions_m = np.array([r["xy"] for r in records], dtype=float).reshape(
            len(records), len(records[0]["xy"]), 2)   # no pedestrians: (n, 0, 2)

    @property
    def count(self) -> int:
        return int(self.positions_m.shape[1])

    def positions(self, t_s: float) -> np.ndarray:
        t, times, xy = float(t_s), self.times_s, self.positions_m
        if times.size == 1 or t <= times[0]:
            return xy[0].copy()
        if t >= times[-1]:
            v = (xy[-1] - xy[-2]) / max(times[-1] - times[-2], 1e-9)
            return xy[-1] + v * (t - times[-1])
        i = int(np.searchsorted(times, t, side="right"))   # times[i - 1] <= t < times[i]
        a = (t - times[i - 1]) / (times[i] - times[i - 1])
        return (1.0 - a) * xy[i - 1] + a * xy[i]


@dataclass(frozen=True)
class PlacedService(ServiceSpec):
    """A service started from its placement file (`gmpcc service NAME --placement FILE`): the
    file gives endpoints, rate, lease, options and the Zenoh config (the connect retry settings
    of deploy/zenoh/split-peer.json5), as `gmpcc launch FILE` would. `options` are further
    `--set` overrides; `prefix` runs it in a network namespace."""

    placement: str = ""

    def command(self, namespace: str, python: str = sys.executable) -> list[str]:
        # --parent-pid (as `gmpcc launch` passes): the service stops by itself if the test
        # process dies before its finalizer could stop it
        cmd = [*self.prefix, python, "-m", "cli", "service", self.name,
               "--placement", self.placement, "--ns", namespace, "--log-level", self.log_level,
               "--parent-pid", str(os.getpid())]
        for k, v in self.options.items():
            cmd += ["--set", f"{k}={json.dumps(v)}"]   # JSON is YAML: `--set` reads it back
        if self.certs is not None:
            cmd += ["--certs", str(self.certs)]
        return cmd


class SplitRun:
    """One run of a scenario with the robot/laptop split (see the module docstring).

    `options` are per-service `--set` overrides on top of the placement's; the robot bridge also
    gets `orchestration.mission.bridge_options(scenario)` (held at rest until the mission at t0).
    `link` shapes the robot-laptop link before anything starts; `link_method` and `link_ping`
    then say how it was shaped and what a ping measured on it.
    """

    def __init__(self, log_dir: Path, scenario: str = "headon-2", seed: int = 0,
                 options: dict[str, dict] | None = None, link: LinkShape | None = None, *,
                 robot_placement: Path = ROBOT_PLACEMENT, laptop_placement: Path = LAPTOP_PLACEMENT,
                 certs: str | None = None):
        self.log_dir = Path(log_dir)
        self.scenario_name = scenario
        self.scenario = load_scenario(scenario)
        self.seed = seed
        self.peds = self.scenario.instantiate(seed)
        self.world = WorldConfig()
        tag = uuid.uuid4().hex[:8]
        self.net = NetnsPair(f"gm{tag}")
        self.link = link
        self.link_method: str | None = None
        self.link_ping: dict | None = None
        self.ns = f"t{tag}"                       # key namespace, unique as well
        opts = options or {}
        self.certs = certs   # the secure placements (deploy/secure/): TLS, each its identity
        self.robot = load_placement(robot_placement)
        self.laptop = load_placement(laptop_placement)
        specs = []
        for side, placement in (("robot", self.robot), ("laptop", self.laptop)):
            for name in placement.services:
                extra = dict(bridge_options(self.scenario)) if name == "robot_bridge" else {}
                extra.update(opts.get(name, {}))
                specs.append(PlacedService(
                    name=name, listen=tuple(placement.services[name].listen), options=extra,
                    prefix=tuple(self.net.argv(side, [])), placement=placement.source,
                    log_level="WARNING", certs=certs))
        self.group = ServiceGroup(specs, self.ns, self.log_dir)
        self.mission: subprocess.Popen | None = None
        self.log = RunLog(self.log_dir / f"mission-{tag}.jsonl")
        # success: past the path's end, or past the scenario's success_x_m (the corridors)
        self.path_end_x_m = float(self.scenario.waypoints_m[-1, 0] if self.scenario.success_x_m
                                  is None else min(self.scenario.success_x_m,
                                                   self.scenario.waypoints_m[-1, 0]))

    # --- processes ----------------------------------------------------------------------------
    @property
    def procs(self) -> dict[str, subprocess.Popen]:
        return self.group.procs

    def start_service(self, name: str) -> subprocess.Popen:
        """Start (or restart) one service on its host; returns its process."""
        self.group.start([name])
        return self.group.procs[name]

    def _mission_argv(self) -> list[str]:
        argv = [sys.executable, "-m", "tests.system.netns_mission", "--ns", self.ns,
                "--scenario", self.scenario_name, "--seed", str(self.seed),
                "--wait-for", ",".join(self.group.names),
                "--zenoh-config", str(self.robot.resolve(self.robot.zenoh_config)),
                "--listen", MISSION_LISTEN if self.certs is None else
                "tls/" + MISSION_LISTEN.split("/", 1)[1]]
        if self.certs is not None:
            argv += ["--certs", self.certs]
        for ep in dict.fromkeys(self.robot.listen_endpoints() + self.laptop.listen_endpoints()):
            if "/127." not in ep:   # the other host's loopback is not reachable
                argv += ["--connect", ep]
        return argv

    def start(self, up_timeout_s: float = 60.0) -> float:
        """Namespaces (the link shaped and measured), the four services and the mission;
        returns t0 (the mission start)."""
        self.net.up()
        if self.link is not None:
            self.link_method = self.net.shape(self.link)
            self.link_ping = self.net.ping()
        self.group.start()
        with open(self.log.path, "w") as out, open(self.log_dir / "mission.log", "w") as err:
            self.mission = subprocess.Popen(self.net.argv("robot", self._mission_argv()),
                                            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=out,
                                            stderr=err)
        self.wait(lambda: self.log.t0 is not None, up_timeout_s,
                  "every service up and linked (t0)")
        return self.log.t0

    def signal(self, name: str, sig: int) -> float:
        """Send `sig` to a service by its PID; returns the wall time just before."""
        t = time.time()
        os.kill(self.group.procs[name].pid, sig)
        return t

    def kill(self, name: str) -> float:
        """SIGKILL a service (no clean shutdown: its token vanishes with its transport)."""
        t = self.signal(name, signal.SIGKILL)
        self.group.procs[name].wait(10)
        return t

    def close(self) -> None:
        """Stop every process this run started, by PID, then delete the namespaces."""
        try:
            if self.mission is not None:
                stop_processes({"mission": self.mission}, 10.0)
            self.group.stop()
        finally:
            self.net.down()

    # --- waiting and judging ------------------------------------------------------------------
    def wait(self, condition, timeout_s: float, message: str):
        """Poll the record until `condition()` is truthy (returned) or the deadline passes
        (AssertionError naming what was awaited); fails early if a process died unasked."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.log.poll()
            value = condition()
            if value:
                return value
            if self.mission is not None and self.mission.poll() is not None:
                raise AssertionError(f"mission process exited while waiting for {message}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {message}; "
                                     f"{self.account()}")
            time.sleep(0.02)

    def account(self, tail_lines: int = 8) -> str:
        """What a failed wait needs, since CI keeps no log directory: the summary, the last
        liveliness changes and guidance messages, each service's last diagnostics and the tail of
        each service's log."""
        now = time.time()
        lines = [self.summary(), f"now={now:.3f}"]
        for kind, count in (("alive", 8), ("guid", 3), ("plan", 3)):
            for rec in self.log[kind][-count:]:
                lines.append(f"{kind}: {json.dumps(rec)[:300]}")
        last_diag = {}
        for rec in self.log["diag"]:
            last_diag[rec.get("svc")] = rec
        for svc, rec in last_diag.items():
            lines.append(f"diag {svc}: {json.dumps(rec)[:600]}")
        for path in sorted(self.log_dir.glob("*.log")):
            text = path.read_text(errors="replace").splitlines()[-tail_lines:]
            lines.append(f"--- {path.name} (last {len(text)} lines)")
            lines.extend(text)
        return "\n".join(lines)

    def last_state(self) -> dict | None:
        states = self.log["state"]
        return states[-1] if states else None

    def robot_x(self) -> float:
        s = self.last_state()
        return s["x"] if s else 0.0

    def finished(self) -> bool:
        """The robot is past the end of the reference path or the scenario's success_x_m
        (EXPERIMENTS.md: success)."""
        return self.robot_x() > self.path_end_x_m

    def observer(self) -> RunObserver:
        """The run judged so far (sim.judge.RunObserver: success, collisions, clearance at every
        state and in between, against the true pedestrians at t - t0 as the mission process
        stepped and recorded them)."""
        peds = RecordedPedestrians(self.log["peds"]) if self.log["peds"] else self.peds
        obs = RunObserver(peds, self.scenario.waypoints_m, self.log.t0,
                          self.scenario.time_limit_s, self.world,
                          obstacles=self.scenario.static_obstacles,
                          success_x_m=self.scenario.success_x_m)
        for s in self.log["state"]:
            obs.add_state(RobotState(stamp_s=s["t"], x_m=s["x"], y_m=s["y"],
                                     heading_rad=s["h"], v_mps=s["v"], omega_radps=s["w"]))
        return obs

    def min_clearance_m(self) -> float:
        return float(self.observer().min_clearance_m) if self.log.t0 is not None else float("inf")

    def first(self, kind: str, after_s: float, pred, key: str = "t") -> dict | None:
        """The first record of `kind` stamped after `after_s` for which pred(record) holds."""
        for r in self.log[kind]:
            if r[key] > after_s and pred(r):
                return r
        return None

    def guidance_view(self) -> dict:
        """What the MPCC saw of the guidance from t0 to the end of the run (the last state judged):
        the guidance's age at each plan (the plan's stamp minus that of the newest guidance the
        MPCC held, `guidance_stamp_s`), and its fallbacks to LMPCC: each from its first LMPCC plan
        to the next plan that follows guidance (or to the last plan)."""
        obs = self.observer()
        end_s = self.log.t0 + (obs.last_time_s or 0.0)
        plans = [p for p in self.log.after("plan", self.log.t0) if p["t"] <= end_s]
        ages_s = np.array([p["t"] - p["gs"] for p in plans if p.get("gs", -1.0) >= 0.0])
        fallbacks_s, start = [], None
        for p in plans:
            if p["m"] != "guidance" and start is None:
                start = p["t"]
            elif p["m"] == "guidance" and start is not None:
                fallbacks_s.append(p["t"] - start)
                start = None
        if start is not None:
            fallbacks_s.append(plans[-1]["t"] - start)
        pct = (lambda q: float(np.percentile(ages_s, q))) if ages_s.size else (lambda q: float("nan"))
        return {"plans": len(plans), "guided": sum(p["m"] == "guidance" for p in plans),
                "age_p50_s": pct(50), "age_p95_s": pct(95), "age_max_s": pct(100),
                "fallbacks": len(fallbacks_s), "fallback_total_s": float(sum(fallbacks_s)),
                "fallback_max_s": max(fallbacks_s, default=0.0),
                "fallback_s": [round(f, 3) for f in fallbacks_s]}

    def summary(self) -> str:
        """A short account of the run for assertion messages and -s output."""
        s = self.last_state()
        plans = self.log["plan"]
        methods = {}
        for p in plans:
            methods[p["m"]] = methods.get(p["m"], 0) + 1
        return (f"x={s['x'] if s else float('nan'):.2f} states={len(self.log['state'])} "
                f"plans={methods} min_clearance={self.min_clearance_m():.3f} m logs={self.log_dir}")
