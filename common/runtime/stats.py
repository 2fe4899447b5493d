"""Timing statistics of a service loop over a diagnostics window (no zenoh here)."""
from __future__ import annotations

import numpy as np

from common.stats import summary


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
        return summary(self._compute_s, ("mean", "p50", "p95", "max"), scale=1e3)

    def reset(self) -> None:
        self._compute_s.clear()


def percentiles_us(samples_s: list[float] | np.ndarray, qs=(50, 99)) -> dict[str, float]:
    """Percentiles of durations given in seconds, in microseconds: {"p50_us": .., "p99_us": ..}."""
    stats = summary(samples_s, [f"p{q}" for q in qs], scale=1e6, empty=float("nan"))
    return {f"{name}_us": value for name, value in stats.items()}
