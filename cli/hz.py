"""`gmpcc hz KEY`: the message rate on a key, like `ros2 topic hz`.

Every --period s it prints the average rate over the last --window arrivals with the min, max
and standard deviation of the intervals between them (arrival times at this process). Counts
every sample, valid or not (`gmpcc echo` shows which are rejected).
"""
from __future__ import annotations

import argparse
import json
import time
from collections import deque

import numpy as np

from cli.echo import full_key
from cli.signals import stop_on_signals
from common.runtime.session import add_zenoh_arguments, open_session
from common.runtime.tap import Tap


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("key", help="key expression, e.g. gmpcc/robot/state or robot/state")
    p.add_argument("--window", "-w", type=int, default=100, metavar="N",
                   help="arrivals the statistics are computed over")
    p.add_argument("--period", type=float, default=1.0, metavar="S", help="report period, s")
    p.add_argument("--count", type=int, default=0, metavar="N",
                   help="exit after N reports (0: until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="one JSON object per report")
    add_zenoh_arguments(p)


def rate_stats(arrivals_s) -> dict | None:
    """{"rate_hz", "min_s", "max_s", "std_s", "window"} of arrival times (None: < 2)."""
    t = np.asarray(arrivals_s, dtype=float)
    if t.size < 2:
        return None
    dt = np.diff(t)
    return {"rate_hz": float((t.size - 1) / (t[-1] - t[0])) if t[-1] > t[0] else float("inf"),
            "min_s": float(dt.min()), "max_s": float(dt.max()), "std_s": float(dt.std()),
            "window": int(t.size)}


def run(args: argparse.Namespace) -> int:
    stop, _restore = stop_on_signals()
    expr = full_key(args.ns, args.key)
    arrivals: deque = deque(maxlen=max(2, args.window))
    reports = 0
    fresh = 0
    with open_session(args) as session:
        tap = Tap(session, expr)
        try:
            next_t = time.monotonic() + args.period
            while not stop.is_set():
                items = tap.take(0.05)
                arrivals.extend(t for _k, _p, t in items)
                fresh += len(items)
                if time.monotonic() < next_t:
                    continue
                next_t += args.period
                # like ros2 topic hz: a key that went quiet reports no rate, not a stale one
                stats = rate_stats(arrivals) if fresh else None
                fresh = 0
                if args.json:
                    print(json.dumps({"key": expr, **(stats or {"rate_hz": 0.0, "window": 0})}),
                          flush=True)
                elif stats is None:
                    print(f"no new messages on {expr}", flush=True)
                else:
                    print(f"average rate: {stats['rate_hz']:.3f}\n\tmin: {stats['min_s']:.3f}s "
                          f"max: {stats['max_s']:.3f}s std dev: {stats['std_s']:.5f}s "
                          f"window: {stats['window']}", flush=True)
                reports += 1
                if args.count and reports >= args.count:
                    break
            return 0
        except BrokenPipeError:
            return 0
        finally:
            tap.close()
