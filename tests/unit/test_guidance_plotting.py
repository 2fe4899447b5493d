"""The plotting helpers draw recorded debug data (Agg backend, no display): what they draw is
the planner's output, read back from the matplotlib artists."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from common.config import WorldConfig  # noqa: E402
from common.messages import PedestrianPredictions, ReferencePath, RobotState  # noqa: E402
from services.guidance.config import load_config  # noqa: E402
from services.guidance.core import GuidancePlanner  # noqa: E402
from services.guidance.plotting import draw_state_time, draw_top_view  # noqa: E402


def _by_label(ax) -> dict:
    return {line.get_label(): line for line in ax.lines if not line.get_label().startswith("_")}


def _same_xy(line, xy) -> bool:
    x, y = line.get_data()
    return np.asarray(x).shape == xy[:, 0].shape and np.allclose(x, xy[:, 0]) and np.allclose(y, xy[:, 1])


def test_draw_state_time_and_top_view(tmp_path):
    p0 = np.array([[15.0, 0.6], [15.0, -0.6]])
    v = np.array([[-1.5, 0.0], [-1.5, 0.0]])
    k = np.arange(121) * 0.05
    pos = p0[:, None] + v[:, None] * k[None, :, None]
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(2), pos, v, np.zeros((2, 121, 2, 2)))
    path = ReferencePath(0.0, 6.0, 2.0, np.array([[0.0, 0.0], [25.0, 0.0]]))
    res = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(0.0, 0, 0, 0, 0), pred, path, 0.0,
                                                             debug=True)
    tr, debug = res.trajectories, res.debug
    assert tr.count >= 2 and 0 <= tr.selected < tr.count     # something to draw, one selected
    fig = plt.figure(figsize=(10, 4))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    draw_state_time(ax3, debug)
    ax2 = fig.add_subplot(1, 2, 2)
    draw_top_view(ax2, debug)
    out = tmp_path / "guidance.png"
    fig.savefig(out, dpi=60)
    plt.close(fig)
    assert out.stat().st_size > 1000

    # top view: each published trajectory is a line through its samples, labelled with its ID,
    # the selected one thick
    lines = _by_label(ax2)
    for i in range(tr.count):
        label = f"id {int(tr.ids[i])}" + (" (selected)" if i == tr.selected else "")
        assert label in lines, (label, sorted(lines))
        assert _same_xy(lines[label], tr.positions_m[i]), label
        assert lines[label].get_linewidth() == (3.0 if i == tr.selected else 1.2)
    # each pedestrian's prediction dotted, its disc now (radius r_obs), the robot's disc at start
    dotted = [ln for ln in ax2.lines if ln.get_linestyle() == ":"]
    assert len(dotted) == pos.shape[0]
    assert all(_same_xy(ln, pos[j]) for j, ln in enumerate(dotted))
    discs = [(tuple(np.round(c.center, 6)), c.radius) for c in ax2.patches if isinstance(c, Circle)]
    for j in range(pos.shape[0]):
        assert (tuple(np.round(pos[j, 0], 6)), 0.3) in discs
    assert ((0.0, 0.0), WorldConfig().robot.radius_m) in discs
    # the geometric paths (dashed) under the splines
    dashed = [ln for ln in ax2.lines if ln.get_linestyle() == "--"]
    assert len(dashed) == len(debug["geometric_paths"])
    assert all(_same_xy(ln, np.asarray(p)[:, :2]) for ln, p in zip(dashed, debug["geometric_paths"]))

    # state-time view: the same trajectories at their times, one slanted cylinder per pedestrian
    lines3 = _by_label(ax3)
    times = np.asarray(debug["times_s"])
    assert times[0] == 0.0 and np.isclose(times[-1], 120 * 0.05)
    for i in range(tr.count):
        label = f"id {int(tr.ids[i])}" + (" (selected)" if i == tr.selected else "")
        x, y, t = lines3[label].get_data_3d()
        assert np.allclose(x, tr.positions_m[i, :, 0]) and np.allclose(y, tr.positions_m[i, :, 1])
        assert np.allclose(t, times)
        assert lines3[label].get_linewidth() == (3.5 if i == tr.selected else 1.2)
    assert sum(isinstance(c, Poly3DCollection) for c in ax3.collections) == pos.shape[0]
