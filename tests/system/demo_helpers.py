"""Running `gmpcc demo` / `gmpcc bench latency` as a user does (a fresh interpreter), with every
process it started stopped by PID even when the test fails or times out."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

from tests.conftest import ROOT, gmpcc_cmd, pid_alive

_PIDS = re.compile(r"pids ((?:\w+ \d+(?:, )?)+)")


def service_pids(stderr: str) -> dict[str, int]:
    """The service PIDs the demo printed ('pids robot_bridge 123, predictor 124, ...')."""
    m = _PIDS.search(stderr)
    if not m:
        return {}
    return {name: int(pid) for name, pid in (p.split() for p in m.group(1).split(", "))}


def installed_gmpcc() -> str | None:
    """The `gmpcc` console script installed for this interpreter (pip install -e .), if any."""
    script = Path(sys.executable).parent / "gmpcc"
    return str(script) if script.is_file() else None


def run_gmpcc(tmp_path: Path, *args: str, timeout_s: float = 240.0,
              script: str | None = None, probe: bool = False) -> tuple[int, str, str]:
    """Run `gmpcc ARGS` to its end (through `script`, the installed console script, when
    given; with `probe` through tests/system/figure_probe.py, which keeps every figure it saves;
    else `python -m cli`); returns (exit code, stdout, stderr).

    On a timeout the command gets SIGTERM (it stops its services), then SIGKILL; afterwards any
    service PID it printed that is still alive is killed, so nothing outlives the test."""
    err_path = tmp_path / "gmpcc.err"
    with open(err_path, "w") as err:
        if script:
            cmd = [script, *map(str, args)]
        elif probe:
            cmd = [sys.executable, "-m", "tests.system.figure_probe", *map(str, args)]
        else:
            cmd = gmpcc_cmd(*args)
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=err,
                             text=True)
        try:
            out, _ = p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGTERM)
            try:
                out, _ = p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                out, _ = p.communicate()
        finally:
            stderr = err_path.read_text()
            for pid in service_pids(stderr).values():
                if pid_alive(pid):
                    os.kill(pid, signal.SIGKILL)
    return p.returncode, out, stderr


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())
