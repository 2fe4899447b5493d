"""`python -m tests.system.figure_probe ARGS` runs `gmpcc ARGS` (a fresh interpreter, as a user
runs it) with every matplotlib figure it saves also pickled next to the image, as
`<image path>.fig.pickle`: a test reads back what was drawn (`load_figure`), the lines' and
collections' data, instead of trusting a PNG's size (an empty figure has a large one too).
"""
from __future__ import annotations

import pickle
import sys
from pathlib import Path


def pickle_path(image: str | Path) -> Path:
    return Path(f"{image}.fig.pickle")


def load_figure(image: str | Path):
    """The figure the probed command saved to `image`."""
    import matplotlib
    matplotlib.use("Agg")
    with open(pickle_path(image), "rb") as f:
        return pickle.load(f)


def _install() -> None:
    from matplotlib.figure import Figure

    savefig = Figure.savefig

    def savefig_and_pickle(self, fname, *args, **kwargs):
        savefig(self, fname, *args, **kwargs)
        with open(pickle_path(fname), "wb") as f:
            pickle.dump(self, f)

    Figure.savefig = savefig_and_pickle


if __name__ == "__main__":   # not in a spawned worker (it imports this module as __mp_main__)
    _install()
    from cli.main import main
    sys.exit(main(sys.argv[1:]))


# --- reading a figure back ---------------------------------------------------------------------
def polyline(collection):
    """The points (n + 1, 2) of a LineCollection drawn as consecutive segments p_k -> p_k+1
    (sim.plots._time_line); AssertionError if the segments do not join up."""
    import numpy as np

    seg = np.asarray(collection.get_segments(), dtype=float)
    assert seg.ndim == 3 and seg.shape[1:] == (2, 2), seg.shape
    assert np.array_equal(seg[1:, 0], seg[:-1, 1]), "segments do not join up"
    return np.concatenate([seg[:, 0], seg[-1:, 1]])


def box_medians(ax, width: float = 0.6) -> list[float]:
    """The median of each box of a boxplot/bxp, left to right: the horizontal line drawn across
    the whole box (`width`; the caps are half as wide, the whiskers vertical)."""
    import numpy as np

    found = {}
    for line in ax.lines:
        x, y = (np.asarray(a, dtype=float) for a in line.get_data())
        if x.size == 2 and y[0] == y[1] and np.isclose(x[1] - x[0], width):
            found[round(float(x.mean()), 6)] = float(y[0])
    return [found[k] for k in sorted(found)]
