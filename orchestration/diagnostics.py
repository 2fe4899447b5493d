"""Every service's diagnostics (`diag/<service>`, about one message a second each), summarised per
service over an interval: achieved rate, compute ms, overruns, pid."""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from common.messages import ServiceDiagnostics

def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    v, w = values[order], weights[order]
    c = np.cumsum(w)
    return float(v[np.searchsorted(c, 0.5 * c[-1])])


class DiagCollector:
    """Every diagnostics message per service (about one per second each)."""

    def __init__(self) -> None:
        self.history: dict[str, list[ServiceDiagnostics]] = {}

    def add(self, msgs: Iterable[ServiceDiagnostics]) -> None:
        for d in msgs:
            self.history.setdefault(d.service, []).append(d)

    def latest(self, name: str) -> ServiceDiagnostics | None:
        h = self.history.get(name)
        return h[-1] if h else None

    def summary(self, since_s: float | None = None, until_s: float | None = None) -> dict:
        """Per service over the windows stamped in [since_s, until_s] (wall time):

        - `rate_hz`: achieved tick rate, (ticks of the last window - ticks before the first)
          / time between them; `target_hz` the configured one;
        - `compute_ms`: `mean` tick-weighted over windows, `p50` / `p95` the tick-weighted
          median of the windows' own p50 / p95 (each window holds about 1 s of ticks), `max`
          the largest; `std` is None (the windows do not carry it), `count` the ticks;
        - `overruns` (ticks longer than the period) and `rejected` messages within the
          interval, `tick_errors`, `pid`, `host`, `windows`, and the last window's `extra`.

        A service restarted in between (a new pid: fault tests) is summarised over its newest
        process only (its counters start afresh); `pids` lists every pid seen, oldest first.
        """
        out = {}
        for name, every in sorted(self.history.items()):
            pids = list(dict.fromkeys(d.pid for d in every))
            hist = [d for d in every if d.pid == every[-1].pid]
            before = [d for d in hist if since_s is not None and d.stamp_s < since_s]
            inside = [d for d in hist if (since_s is None or d.stamp_s >= since_s)
                      and (until_s is None or d.stamp_s <= until_s + 1.0)]
            if not inside:
                inside = hist[-1:]
            last = inside[-1]
            base = before[-1] if before else None
            # ticks in each window: the difference of the cumulative counts
            prev_ticks = base.ticks if base else None
            weights = []
            for d in inside:
                if prev_ticks is None:
                    weights.append(max(1.0, d.rate_hz))   # ~1 s window: rate ~ ticks
                else:
                    weights.append(max(0.0, float(d.ticks - prev_ticks)))
                prev_ticks = d.ticks
            w = np.asarray(weights, dtype=float)
            if w.sum() <= 0:
                w = np.ones_like(w)
            ref = base if base is not None else (inside[0] if len(inside) > 1 else None)
            if ref is not None and last.stamp_s > ref.stamp_s:
                rate = (last.ticks - ref.ticks) / (last.stamp_s - ref.stamp_s)
            else:
                rate = last.rate_hz
            mean = np.asarray([d.compute_ms_mean for d in inside])
            out[name] = {
                "pid": last.pid, "host": last.host,
                "target_hz": float(last.target_hz), "rate_hz": float(rate),
                "compute_ms": {
                    "mean": float(np.sum(w * mean) / np.sum(w)),
                    "std": None,
                    "p50": _weighted_median(np.asarray([d.compute_ms_p50 for d in inside]), w),
                    "p95": _weighted_median(np.asarray([d.compute_ms_p95 for d in inside]), w),
                    "max": float(max(d.compute_ms_max for d in inside)),
                    "count": int(last.ticks - (base.ticks if base else 0)),
                },
                "ticks": int(last.ticks),
                "overruns": int(last.overruns - (base.overruns if base else 0)),
                "rejected": int(last.rejected - (base.rejected if base else 0)),
                "tick_errors": int((last.extra or {}).get("tick_errors", 0) or 0),
                "windows": len(inside),
                "pids": pids,
                "extra": dict(last.extra or {}),
            }
        return out
