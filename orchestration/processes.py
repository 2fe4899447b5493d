"""Service processes started together and stopped by PID.

- `ServiceSpec` / `loopback_mesh(...)` / `loopback_plan(...)`: how to start one service (`python
  -m cli service NAME ...` with its endpoints, namespace, rate, config, build_node overrides,
  and an optional command prefix such as `ip netns exec h1` for another network namespace);
- `ServiceGroup`: starts the services as OS processes (fresh interpreters through `subprocess`,
  never a fork), knows their PIDs, stops them by PID, keeps their logs;
- `stop_processes(...)`: the one way processes are stopped by PID (SIGCONT and SIGTERM, then
  SIGKILL), for the groups here, `gmpcc launch` and the tests' processes.

No zenoh is imported here (only `ServiceGroup.client_options` reaches the session module), so
`gmpcc launch` stops its services without loading it.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from common.security import OBSERVER, Identity

if TYPE_CHECKING:
    from common.runtime.session import SessionOptions

log = logging.getLogger("gmpcc.orchestration")
KILL_WAIT_S = 5.0   # how long a process gets to vanish after SIGKILL

ROOT = Path(__file__).resolve().parent.parent   # the source tree (installed editable)


class OrchestraError(RuntimeError):
    """A service did not start, died, or never became ready; the message says which and why."""

def free_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """`count` distinct TCP ports free on `host` right now (all bound at once, then released)."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def fresh_namespace(prefix: str = "demo") -> str:
    """A key namespace no other run uses (a launch on `gmpcc` is never disturbed)."""
    return f"{prefix}-{uuid.uuid4().hex[:10]}"


@dataclass(frozen=True)
class ServiceSpec:
    """How to start one service process.

    `name` is the service name on the wire (diag/<name>, alive/<name>); `factory` the registered
    service or "package.module:function" to build (default: `name`); `options` are build_node
    keyword overrides (`gmpcc service --set KEY=VALUE`, values JSON-encoded); `prefix` is put in
    front of the command line (e.g. ("ip", "netns", "exec", "h1")); `env` is added to the
    environment.
    """

    name: str
    listen: tuple[str, ...]
    connect: tuple[str, ...] = ()
    rate_hz: float | None = None
    config: str | None = None
    world: str | None = None
    options: dict = field(default_factory=dict)
    factory: str | None = None
    lease_ms: int = 1000
    prefix: tuple[str, ...] = ()
    env: dict = field(default_factory=dict)
    log_level: str = "INFO"
    certs: str | None = None   # TLS only, proving the identity `name` (docs/security.md)

    def command(self, namespace: str, python: str = sys.executable) -> list[str]:
        """The command line that runs this service under `namespace`."""
        cmd = [*self.prefix, python, "-m", "cli", "service", self.factory or self.name,
               "--name", self.name, "--ns", namespace, "--mode", "peer",
               "--lease-ms", str(int(self.lease_ms)), "--log-level", self.log_level]
        for ep in self.listen:
            cmd += ["--listen", ep]
        for ep in self.connect:
            cmd += ["--connect", ep]
        if self.rate_hz is not None:
            cmd += ["--rate", repr(float(self.rate_hz))]
        if self.config is not None:
            cmd += ["--config", str(self.config)]
        if self.world is not None:
            cmd += ["--world", str(self.world)]
        for k, v in self.options.items():
            cmd += ["--set", f"{k}={json.dumps(v)}"]   # JSON is YAML: `--set` reads it back
        if self.certs is not None:
            cmd += ["--certs", str(self.certs)]
        return cmd


def loopback_mesh(names: Iterable[str], *, host: str = "127.0.0.1",
                  rates_hz: dict | None = None, configs: dict | None = None,
                  options: dict | None = None, factories: dict | None = None,
                  world: str | None = None, lease_ms: int = 1000,
                  ports: dict | None = None,
                  extra_connect: tuple[str, ...] = (),
                  certs: str | None = None) -> list[ServiceSpec]:
    """Specs of services on one host: each listens on its own free port (or `ports[name]`) and
    connects to every other's, a full mesh of peers with no router. Dicts are keyed by name.

    `extra_connect` are endpoints every service also connects to: the orchestrating process's
    own listen endpoint (see `ServiceGroup.client_options`), so that whichever side starts
    later connects at once, with no dependence on Zenoh's connect retry period. With `certs`
    the endpoints are tls/ and each service proves its own name's identity."""
    names = list(names)
    ports = dict(ports or {})
    missing = [n for n in names if n not in ports]
    ports.update(zip(missing, free_ports(len(missing), host)))
    scheme = "tls" if certs is not None else "tcp"
    listen = {n: f"{scheme}/{host}:{ports[n]}" for n in names}
    rates_hz, configs = rates_hz or {}, configs or {}
    options, factories = options or {}, factories or {}
    return [ServiceSpec(name=n, listen=(listen[n],),
                        connect=tuple(listen[o] for o in names if o != n) + tuple(extra_connect),
                        rate_hz=rates_hz.get(n), config=configs.get(n), world=world,
                        options=dict(options.get(n, {})), factory=factories.get(n),
                        lease_ms=lease_ms, certs=certs)
            for n in names]


def loopback_plan(names: Iterable[str], host: str = "127.0.0.1",
                  **kwargs) -> tuple[list[ServiceSpec], str]:
    """`loopback_mesh` specs plus the orchestrating process's own listen endpoint, which every
    service connects to (all ports drawn at once, so they are distinct)."""
    names = list(names)
    ports = free_ports(len(names) + 1, host)
    me = f"{'tls' if kwargs.get('certs') else 'tcp'}/{host}:{ports[-1]}"
    specs = loopback_mesh(names, host=host, ports=dict(zip(names, ports)), extra_connect=(me,),
                          **kwargs)
    return specs, me


# the math libraries' thread counts (BLAS, OpenMP)
MATH_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_math_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """One math thread per process: each of MATH_THREAD_VARS "1" unless set in `environ`
    (default os.environ). Several processes on a 2-core machine must not each start a
    BLAS/OpenMP thread per core (unless the user asked otherwise)."""
    environ = os.environ if environ is None else environ
    return {var: environ.get(var, "1") for var in MATH_THREAD_VARS}


@contextmanager
def single_threaded_math():
    """`single_threaded_math_env()` in os.environ while inside, for processes started there
    that inherit this environment (spawned pool workers); restored on exit."""
    saved = {var: os.environ.get(var) for var in MATH_THREAD_VARS}
    os.environ.update(single_threaded_math_env())
    try:
        yield
    finally:
        for var, old in saved.items():
            if old is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = old


def _send(pid: int, *signals: int) -> None:
    """Send `signals` in order to `pid`; a process already gone is not an error."""
    try:
        for sig in signals:
            os.kill(pid, sig)
    except ProcessLookupError:
        pass


def stop_processes(procs: Mapping[str, subprocess.Popen], timeout_s: float = 10.0,
                   on_kill: Callable[[str, int], None] | None = None) -> dict[str, int | None]:
    """Stop processes by PID: SIGCONT (a frozen one cannot handle SIGTERM) and SIGTERM to all
    at once, wait up to `timeout_s` [s] for them all, then SIGKILL each one left, after
    `on_kill(name, pid)` (default: a warning in the log). Returns {name: exit code}, None for
    one still there `KILL_WAIT_S` after SIGKILL."""
    for proc in procs.values():
        if proc.poll() is None:
            _send(proc.pid, signal.SIGCONT, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for name, proc in procs.items():
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill is None:
                log.warning("%s (pid %d) ignored SIGTERM for %.0f s: SIGKILL", name, proc.pid,
                            timeout_s)
            else:
                on_kill(name, proc.pid)
            _send(proc.pid, signal.SIGKILL)
            try:
                proc.wait(KILL_WAIT_S)
            except subprocess.TimeoutExpired:
                log.error("%s (pid %d) still there %.0f s after SIGKILL", name, proc.pid,
                          KILL_WAIT_S)
    return {name: proc.returncode for name, proc in procs.items()}


class ServiceGroup:
    """Service processes started together and stopped by PID; a context manager (start on
    enter, stop on exit, whatever happens). Each process's stderr goes to log_dir/<name>.log."""

    def __init__(self, specs: Iterable[ServiceSpec], namespace: str, log_dir: str | Path,
                 *, python: str = sys.executable, cwd: str | Path = ROOT):
        self.specs = {s.name: s for s in specs}
        self.namespace = namespace
        self.log_dir = Path(log_dir)
        self.python = python
        self.cwd = str(cwd)
        self.procs: dict[str, subprocess.Popen] = {}
        self.returncodes: dict[str, int | None] = {}

    def __enter__(self) -> "ServiceGroup":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def names(self) -> list[str]:
        return list(self.specs)

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def start(self, names: Iterable[str] | None = None) -> None:
        """Start the services (all, or `names`), each a fresh interpreter."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in (list(names) if names is not None else self.names):
            if name in self.procs and self.procs[name].poll() is None:
                raise OrchestraError(f"{name} is already running (pid {self.procs[name].pid})")
            spec = self.specs[name]
            with open(self.log_path(name), "a") as err:
                self.procs[name] = subprocess.Popen(
                    spec.command(self.namespace, self.python), cwd=self.cwd,
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                    env={**os.environ, "PYTHONUNBUFFERED": "1", **single_threaded_math_env(),
                         **spec.env})
            self.returncodes.pop(name, None)

    @property
    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}

    def poll(self) -> dict[str, int | None]:
        """Each started service's exit code, None while it runs."""
        return {name: p.poll() for name, p in self.procs.items()}

    def exited(self) -> dict[str, int]:
        """The services that have exited, with their exit codes."""
        return {name: rc for name, rc in self.poll().items() if rc is not None}

    def signal(self, name: str, sig: int) -> None:
        """Send `sig` to one service by its PID (fault tests: SIGSTOP, SIGKILL, ...)."""
        p = self.procs[name]
        if p.poll() is None:
            _send(p.pid, sig)

    def stop(self, names: Iterable[str] | None = None, timeout_s: float = 10.0) -> dict:
        """Stop services by PID (`stop_processes`: SIGCONT and SIGTERM to all at once, SIGKILL
        after `timeout_s`). Returns {name: exit code}."""
        chosen = [n for n in (list(names) if names is not None else list(self.procs))
                  if n in self.procs]
        codes = stop_processes({n: self.procs[n] for n in chosen}, timeout_s)
        self.returncodes.update(codes)
        return codes

    def log_tail(self, name: str, lines: int = 25) -> str:
        try:
            text = self.log_path(name).read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def listen_endpoints(self) -> tuple[str, ...]:
        eps = [ep for s in self.specs.values() for ep in s.listen]
        return tuple(dict.fromkeys(eps))

    def client_options(self, listen: tuple[str, ...] = (), lease_ms: int = 1000,
                       identity: str = OBSERVER) -> SessionOptions:
        """Session options of an orchestrating process: connect to every service and listen on
        `listen` (the `extra_connect` the services were given, if any); with services that
        have certificates, TLS proving `identity`."""
        from common.runtime.session import SessionOptions   # zenoh: only for a session

        certs = next((s.certs for s in self.specs.values() if s.certs is not None), None)
        return SessionOptions(mode="peer", connect=self.listen_endpoints(), listen=tuple(listen),
                              lease_ms=lease_ms, namespace=self.namespace,
                              identity=Identity(certs, identity) if certs is not None else None)

    def check_running(self, tolerate: Iterable[str] = ()) -> None:
        """Raise OrchestraError naming a service that exited (other than those in
        `tolerate`), with its log's last lines."""
        tolerate = set(tolerate)
        dead = {n: rc for n, rc in self.exited().items() if n not in tolerate}
        if dead:
            name, rc = next(iter(dead.items()))
            raise OrchestraError(f"service {name} exited with code {rc}; its log "
                                 f"({self.log_path(name)}) ends:\n{self.log_tail(name)}")
