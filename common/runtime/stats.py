"""Timing statistics of a service loop over a diagnostics window (no zenoh here)."""
from __future__ import annotations

import numpy as np


class TimingWindow:
    """Compute times (seconds) of the ticks of one window; summarised in milliseconds."""

    def __init__(self) -> None:
        self._compute_s: list[float] = []

    def record(self, compute_s: float) -> None:
        self._compute_s.append(compute_s)

    def __len__(self) -> int:
        return len(self._compute_s)

    def summary_ms(self) -> dict[str, float]:
        """{"mean", "p50", "p95", "max"} of the window's compute times in ms (zeros if empty)."""
        if not self._compute_s:
            return {"mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
        ms = np.asarray(self._compute_s) * 1e3
        p50, p95 = np.percentile(ms, [50, 95])
        return {"mean": float(ms.mean()), "p50": float(p50), "p95": float(p95),
                "max": float(ms.max())}

    def reset(self) -> None:
        self._compute_s.clear()


def percentiles_us(samples_s: list[float] | np.ndarray, qs=(50, 99)) -> dict[str, float]:
    """Percentiles of durations given in seconds, in microseconds: {"p50_us": .., "p99_us": ..}."""
    us = np.asarray(samples_s, dtype=float) * 1e6
    if us.size == 0:
        return {f"p{q}_us": float("nan") for q in qs}
    return {f"p{q}_us": float(v) for q, v in zip(qs, np.percentile(us, qs))}
