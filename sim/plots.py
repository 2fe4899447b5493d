"""Figures from recorded results (never from inside an algorithm): matplotlib, Agg backend.

- `plot_bench(doc, path)`: distributions of task duration and compute time per method and
  scenario from a bench JSON;
- `plot_run(result, path)`: one run's robot and pedestrian trajectories in the top view,
  coloured by time, like Fig. 5 of the paper;
- `plot_guidance(debug, path)`: the guidance planner's debug data at one instant, drawn by
  `services.guidance.plotting` (3-D state-time view and top view).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")   # files only: no display on the robot, in CI or in a worker process
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from common.geometry import road_edges  # noqa: E402
from sim.metrics import QUANTILE_LEVELS_PCT  # noqa: E402
from sim.paper import METHOD_TITLES, SCENARIO_TITLES  # noqa: E402

SHORT_TITLES = {"lmpcc": "LMPCC", "guidance": "G-MPCC", "orca": "ORCA", "straight": "pursuit"}
METHOD_COLOURS = {"lmpcc": "tab:blue", "guidance": "tab:orange", "orca": "tab:green",
                  "straight": "tab:gray"}


def _quantile_box(levels_pct, values, label) -> dict:
    """A boxplot entry (for Axes.bxp) from stored quantiles: box p25-p75, whiskers p5-p95."""
    q = dict(zip(levels_pct, values))

    def at(p):
        return float(np.interp(p, levels_pct, values))
    return {"label": label, "med": at(50), "q1": at(25), "q3": at(75), "whislo": at(5),
            "whishi": at(95), "fliers": [q.get(100, values[-1])]}


def plot_bench(doc: dict, path: str | Path) -> Path:
    """Task duration (finished runs) and compute time per update, per scenario and method."""
    results = doc["results"]
    scenarios = list(results)
    methods = []
    for per in results.values():
        methods += [m for m in per if m not in methods]
    comps = []
    for per in results.values():
        for m in per.values():
            comps += [c for c in m["compute_ms"] if c not in comps]
    ncols = max(1, len(scenarios))
    fig, axes = plt.subplots(2, ncols, figsize=(3.6 * ncols + 1, 7.5), squeeze=False)
    for j, sc in enumerate(scenarios):
        ax = axes[0, j]
        data, labels, colours = [], [], []
        for m in methods:
            met = results[sc].get(m)
            if met is None:
                continue
            d = [r["duration_s"] for r in met["run_records"] if r["duration_s"] is not None]
            data.append(d if d else [np.nan])
            labels.append(f"{METHOD_TITLES.get(m, m)}\n{met['collision_runs']}/{met['runs']} coll.")
            colours.append(METHOD_COLOURS.get(m, "tab:purple"))
        parts = ax.boxplot(data, patch_artist=True, widths=0.6)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        for patch, c in zip(parts["boxes"], colours):
            patch.set_facecolor(c)
            patch.set_alpha(0.5)
        ax.set_title(SCENARIO_TITLES.get(sc, sc))
        if j == 0:
            ax.set_ylabel("task duration [s] (finished runs)")
        ax.grid(alpha=0.3)

        ax = axes[1, j]
        boxes, colours = [], []
        for m in methods:
            met = results[sc].get(m)
            if met is None:
                continue
            for comp, qs in met.get("compute_ms_quantiles", {}).items():
                boxes.append(_quantile_box(list(QUANTILE_LEVELS_PCT), qs,
                                           f"{SHORT_TITLES.get(m, m)}: {comp}"))
                colours.append(METHOD_COLOURS.get(m, "tab:purple"))
        if boxes:
            parts = ax.bxp(boxes, patch_artist=True, showfliers=True, widths=0.6)
            for patch, c in zip(parts["boxes"], colours):
                patch.set_facecolor(c)
                patch.set_alpha(0.5)
            ax.tick_params(axis="x", labelsize=7, labelrotation=60)
        if j == 0:
            ax.set_ylabel("compute per update [ms]\n(box p25-p75, whiskers p5-p95, dot max)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    cfg = doc.get("config", {})
    fig.suptitle(f"gmpcc bench: {cfg.get('runs', '?')} runs per scenario and method, "
                 f"{'oracle' if cfg.get('oracle_predictions') else 'Kalman'} predictions")
    fig.tight_layout()
    return _save(fig, path)


def plot_run(result, path: str | Path, title: str | None = None, snapshot_every_s: float = 2.0) -> Path:
    """Top view of one run: the road, the reference path, the robot's and the pedestrians'
    trajectories coloured by time [s], and their discs every `snapshot_every_s` (Fig. 5 style)."""
    t = result.times_s
    t_end = float(t[-1]) if t.size else 1.0
    norm = plt.Normalize(0.0, max(t_end, 1e-6))
    cmap = plt.get_cmap("viridis")
    fig, ax = plt.subplots(figsize=(12, 4.2))
    wp = result.waypoints_m
    half = result.road_width_m / 2.0
    ax.plot(wp[:, 0], wp[:, 1], "k--", lw=0.8, label="reference path")
    _road_edges(ax, wp, half)
    # pedestrians: dashed lines, discs at snapshots (the disc's colour is its time)
    peds = result.ped_positions_m
    snap = np.arange(0, t.size, max(1, int(round(snapshot_every_s / result.step_s))))
    for i in range(peds.shape[1]):
        _time_line(ax, peds[:, i, :], t, norm, cmap, lw=1.2, ls=(0, (2, 1.5)))
        for k in snap:
            ax.add_patch(Circle(peds[k, i], result.ped_radius_m, fc=cmap(norm(t[k])), ec="k",
                                lw=0.4, alpha=0.35))
        ax.annotate(f"p{i}", peds[0, i], fontsize=7, ha="center", va="center")
    robot = result.robot_states[:, :2]
    line = _time_line(ax, robot, t, norm, cmap, lw=3.0)
    for k in snap:
        ax.add_patch(Circle(robot[k], result.robot_radius_m, fc=cmap(norm(t[k])), ec="r",
                            lw=1.0, alpha=0.6))
    rec = result.record
    if rec.first_collision_s is not None:
        k = int(np.searchsorted(t, rec.first_collision_s))
        ax.plot(*robot[min(k, len(robot) - 1)], "rx", ms=12, mew=2, label="first collision")
    for i, (stamp, plan) in enumerate(result.plans):
        states = np.asarray(plan.states)
        ax.plot(states[:, 0], states[:, 1], "-", color="tab:red", lw=0.6, alpha=0.6,
                label="MPCC plans" if i == 0 else None)
    first = True
    for stamp, g in result.guidance:
        if 0 <= g.selected < g.count:
            sel = np.asarray(g.positions_m[g.selected])
            ax.plot(sel[:, 0], sel[:, 1], "--", color="tab:orange", lw=0.6, alpha=0.7,
                    label="selected guidance" if first else None)
            first = False
    fig.colorbar(line, ax=ax, label="time [s]", pad=0.01)
    xs = np.concatenate([robot[:, 0], peds[..., 0].ravel(), wp[:, 0]])
    ax.set_xlim(min(-1.0, xs.min() - 1), max(wp[:, 0].max() + 2, robot[:, 0].max() + 1))
    ax.set_ylim(wp[:, 1].min() - half - 1.0, wp[:, 1].max() + half + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    outcome = (f"{rec.outcome} in {rec.duration_s:.2f} s" if rec.duration_s is not None
               else rec.outcome)
    ax.set_title(title or (f"{SCENARIO_TITLES.get(result.scenario, result.scenario)}, "
                           f"{METHOD_TITLES.get(result.method, result.method)}, seed {result.seed}: "
                           f"{outcome}, min clearance {rec.min_clearance_m:.2f} m"
                           f"{', COLLISION' if rec.collided else ''}"))
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_guidance(debug, path: str | Path, title: str = "") -> Path:
    """The guidance debug data at one instant: 3-D (x, y, t) state-time view and top view,
    drawn by the guidance package's own plotting functions."""
    from services.guidance.plotting import draw_state_time, draw_top_view

    fig = plt.figure(figsize=(14, 6))
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    ax2d = fig.add_subplot(1, 2, 2)
    draw_state_time(ax3d, debug)
    draw_top_view(ax2d, debug)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def _time_line(ax, xy: np.ndarray, t: np.ndarray, norm, cmap, **kw):
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(seg, cmap=cmap, norm=norm, **kw)
    lc.set_array(t[:-1])
    ax.add_collection(lc)
    return lc


def _road_edges(ax, wp: np.ndarray, half: float) -> None:
    # the road goes on beyond the path's ends (the axes clip it)
    for _side, _n, p, q in road_edges(wp, half, 100.0):
        ax.plot([p[0], q[0]], [p[1], q[1]], "k-", lw=1.5)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
