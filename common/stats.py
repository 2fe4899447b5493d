"""Summary statistics of samples (compute times, latencies, durations): one definition of the
mean, the percentiles and the rest for the runtime's diagnostics, the simulator's metrics and the
benchmarks."""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np


def summary(samples: Iterable[float] | np.ndarray,
            fields: Sequence[str] = ("mean", "p50", "p95", "max"), *, scale: float = 1.0,
            empty: float | None = 0.0) -> dict[str, float | int | None]:
    """The statistics named in `fields`, in that order, of `samples` times `scale` (e.g. 1e3
    for seconds to milliseconds): `mean`, `std` (population, ddof = 0, so one sample gives 0),
    `min`, `max`, `count`, and `pNN` the NN-th percentile (numpy's linear interpolation).
    Without samples every field is `empty` and `count` is 0."""
    x = np.asarray(samples, dtype=float).ravel() * scale
    if x.size == 0:
        return {name: 0 if name == "count" else empty for name in fields}
    levels = [name for name in fields if name.startswith("p")]
    pct = dict(zip(levels, np.percentile(x, [float(p[1:]) for p in levels]))) if levels else {}
    out: dict[str, float | int | None] = {}
    for name in fields:
        if name in pct:
            out[name] = float(pct[name])
        elif name == "count":
            out[name] = int(x.size)
        elif name in ("mean", "std", "min", "max"):
            out[name] = float(getattr(np, name)(x))
        else:
            raise ValueError(f"unknown statistic {name!r}")
    return out
