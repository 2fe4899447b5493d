"""`gmpcc monitor` on real service processes: the --once --json snapshot shape, a SIGKILLed
service shown gone within 1 s, a frozen (SIGSTOP) one within its lease."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time

from tests.conftest import endpoint, gmpcc_cmd, wait_until

TEST_NODE = "tests.integration.nodes:build_node"
LEASE_MS = 1000


def start_counter(procs, ns, name, ep, rate_hz=20.0):
    return procs.start("service", TEST_NODE, "--name", name, "--rate", rate_hz, "--ns", ns,
                       "--listen", ep, "--lease-ms", LEASE_MS, name=name)


class Lines:
    """Lines of a process's stdout, read by a thread, each with its arrival time."""

    def __init__(self, proc: subprocess.Popen):
        self.items: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.items.append((time.monotonic(), line))

    def snapshots_after(self, t0: float) -> list[tuple[float, dict]]:
        return [(t, json.loads(line)) for t, line in list(self.items) if t >= t0]


def test_monitor_once_json_shape(procs, ns):
    eps = [endpoint(), endpoint()]
    for i, ep in enumerate(eps):
        start_counter(procs, ns, f"svc{i}", ep, rate_hz=20.0 + 10 * i)
    connect = [a for ep in eps for a in ("--connect", ep)]

    def snapshot():
        out = subprocess.run(gmpcc_cmd("monitor", "--once", "--json", "--ns", ns, *connect),
                             capture_output=True, text=True, timeout=30)
        assert out.returncode == 0, out.stderr
        snap = json.loads(out.stdout)
        ok = all(snap["services"].get(f"svc{i}", {}).get("pid") for i in range(2))
        return snap if ok else None

    snap = wait_until(snapshot, 40, interval_s=0.2, message="both services in one snapshot")
    assert set(snap) == {"services", "mission"} and snap["mission"] is None   # no robot bridge
    assert set(snap["services"]) == {"svc0", "svc1"}
    for i, (name, s) in enumerate(sorted(snap["services"].items())):
        assert set(s) == {"alive", "host", "pid", "target_hz", "rate_hz", "compute_ms",
                          "overruns", "rejected", "inputs"}
        assert set(s["compute_ms"]) == {"p50", "p95", "max"}
        assert s["alive"] is True and s["target_hz"] == 20.0 + 10 * i
        assert s["pid"] == procs.started[i].pid and isinstance(s["host"], str)
        assert 0 <= s["compute_ms"]["p50"] <= s["compute_ms"]["p95"] <= s["compute_ms"]["max"]
        assert set(s["inputs"]) == {"detections", "cmds"}
        assert s["inputs"]["detections"]["age_s"] == -1.0  # nothing published to it
        assert s["rejected"] == 0 and s["overruns"] >= 0


def test_monitor_shows_killed_and_frozen_services_gone(procs, ns):
    eps = {"killed": endpoint(), "frozen": endpoint()}
    svc = {name: start_counter(procs, ns, name, ep) for name, ep in eps.items()}
    connect = [a for ep in eps.values() for a in ("--connect", ep)]
    mon = procs.start("monitor", "--json", "--period", 0.1, "--ns", ns, *connect,
                      name="monitor", stdout=subprocess.PIPE)
    lines = Lines(mon)

    def state(name, t0=0.0):
        snaps = lines.snapshots_after(t0)
        return snaps[-1][1]["services"].get(name) if snaps else None

    wait_until(lambda: all((state(n) or {}).get("alive") and (state(n) or {}).get("pid")
                           for n in eps), 40, message="both services alive in the monitor")

    def gone_after(name, t0):
        for t, snap in lines.snapshots_after(t0):
            s = snap["services"].get(name)
            if s is not None and not s["alive"]:
                return t
        return None

    t0 = time.monotonic()
    os.kill(svc["killed"].pid, signal.SIGKILL)
    t_gone = wait_until(lambda: gone_after("killed", t0), 10, message="killed shown gone")
    print(f"SIGKILL: shown gone after {(t_gone - t0) * 1e3:.0f} ms")
    assert t_gone - t0 < 1.0, f"killed service shown gone after {t_gone - t0:.2f} s"

    t0 = time.monotonic()
    os.kill(svc["frozen"].pid, signal.SIGSTOP)
    try:
        t_gone = wait_until(lambda: gone_after("frozen", t0), 15, message="frozen shown gone")
        # Zenoh declares a silent peer dead at its lease (1 s here, 10 s by default); allow the
        # lease check's granularity, the 0.1 s refresh and a loaded machine on top
        print(f"SIGSTOP: shown gone after {(t_gone - t0) * 1e3:.0f} ms (lease {LEASE_MS} ms)")
        assert t_gone - t0 < LEASE_MS / 1000 + 1.5, f"frozen shown gone after {t_gone - t0:.2f} s"
        assert (state("killed") or {}).get("alive") is False  # still listed, as gone
    finally:
        os.kill(svc["frozen"].pid, signal.SIGCONT)
