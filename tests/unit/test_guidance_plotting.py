"""The plotting helpers draw recorded debug data (Agg backend, no display)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.config import WorldConfig  # noqa: E402
from common.messages import PedestrianPredictions, ReferencePath, RobotState  # noqa: E402
from services.guidance.config import load_config  # noqa: E402
from services.guidance.core import GuidancePlanner  # noqa: E402
from services.guidance.plotting import draw_state_time, draw_top_view  # noqa: E402


def test_draw_state_time_and_top_view(tmp_path):
    p0 = np.array([[15.0, 0.6], [15.0, -0.6]])
    v = np.array([[-1.5, 0.0], [-1.5, 0.0]])
    k = np.arange(121) * 0.05
    pos = p0[:, None] + v[:, None] * k[None, :, None]
    pred = PedestrianPredictions(0.0, 0.05, 0.3, np.arange(2), pos, v, np.zeros((2, 121, 2, 2)))
    path = ReferencePath(0.0, 6.0, 2.0, np.array([[0.0, 0.0], [25.0, 0.0]]))
    res = GuidancePlanner(load_config(), WorldConfig()).step(RobotState(0.0, 0, 0, 0, 0), pred, path, 0.0,
                                                             debug=True)
    fig = plt.figure(figsize=(10, 4))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    draw_state_time(ax3, res.debug)
    ax2 = fig.add_subplot(1, 2, 2)
    draw_top_view(ax2, res.debug)
    out = tmp_path / "guidance.png"
    fig.savefig(out, dpi=60)
    plt.close(fig)
    assert out.stat().st_size > 1000
    assert len(ax2.lines) >= res.trajectories.count
