"""Shared test helpers: free ports, unique namespaces, processes started and stopped by PID,
and `wait_until(condition, timeout_s)` instead of sleeps.

Importable as `from tests.conftest import wait_until, free_port, Processes` as well as usable
through the fixtures `ns`, `procs`.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from orchestration.processes import stop_processes

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now (bind port 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int | None = None) -> str:
    """A loopback TCP endpoint on `port` (a fresh free one by default)."""
    return f"tcp/127.0.0.1:{port or free_port()}"


def unique_ns(prefix: str = "t") -> str:
    """A key namespace no other test (or helper running tests at the same time) uses."""
    return f"{prefix}{uuid.uuid4().hex[:12]}"


def wait_until(condition, timeout_s: float = 10.0, interval_s: float = 0.02, message: str = ""):
    """Poll `condition()` until it returns something truthy (returned) or `timeout_s` passes
    (AssertionError). The synchronisation primitive of these tests: never a bare sleep."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for "
                                 f"{message or getattr(condition, '__name__', 'condition')}")
        time.sleep(interval_s)


def gmpcc_cmd(*args: str) -> list[str]:
    """The command line of `gmpcc ARGS` run from the source tree with this interpreter."""
    return [sys.executable, "-m", "cli", *map(str, args)]


class Processes:
    """Processes started by a test, stopped by PID at the end (SIGTERM, then SIGKILL)."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.started: list[subprocess.Popen] = []

    def start(self, *args: str, name: str = "proc", stdout=None) -> subprocess.Popen:
        """Start `gmpcc ARGS` (fresh interpreter, never a fork of the test process)."""
        err = open(self.log_dir / f"{name}-{len(self.started)}.err", "w")
        if args and args[0] == "service":
            # a service also exits by itself if this test process dies without its finalizers
            # (pytest killed by a timeout): no orphan keeps publishing into later tests
            args = (*args, "--parent-pid", os.getpid())
        p = subprocess.Popen(gmpcc_cmd(*args), cwd=ROOT, stdout=stdout or subprocess.DEVNULL,
                             stderr=err, text=True)
        p.log_path = err.name
        err.close()
        self.started.append(p)
        return p

    def log(self, p: subprocess.Popen) -> str:
        return Path(p.log_path).read_text()

    def stop(self, p: subprocess.Popen, timeout_s: float = 10.0) -> int:
        """SIGTERM the process by its PID, wait, SIGKILL if it does not exit."""
        return stop_processes({"proc": p}, timeout_s)["proc"]

    def stop_all(self) -> None:
        for p in reversed(self.started):
            self.stop(p)
            for stream in (p.stdout, p.stderr):
                if stream is not None:
                    stream.close()


def pid_alive(pid: int) -> bool:
    """True while a process with this PID exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


@pytest.fixture
def ns() -> str:
    return unique_ns()


@pytest.fixture
def procs(tmp_path):
    group = Processes(tmp_path)
    yield group
    group.stop_all()
