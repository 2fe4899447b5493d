"""Pictures of a recording without any viewer (`gmpcc plot --mcap`): the top view (road, robot
and pedestrians coloured by time, selected guidance and MPCC plans), the state-time view (the
same in (x, y, t)) and compute time per service over time (p50 and p95 of each diagnostics
window). Time is from the recorded mission's stamp (or the first message)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from common import codec, keys
from common import messages as m
from record.mcap_log import RAW_ENCODING, Recording
from sim.plots import _road_edges, _save, _time_line, plt


def _decoded(rec: Recording, rel: str) -> list:
    """The valid messages on a relative key (every key under it for 'prefix/')."""
    out = []
    for x in rec.messages:
        if x.encoding != RAW_ENCODING or not (
                x.key == rel or (rel.endswith("/") and x.key.startswith(rel))):
            continue
        try:
            out.append(codec.decode(x.data))
        except codec.DecodeError:
            continue
    return out


def plot_recording(rec: Recording, path: str | Path, every: int = 10,
                   title: str | None = None) -> Path:
    """Draw the recording into one PNG; `every`: draw every N-th plan and selected guidance."""
    goals = [g for g in _decoded(rec, keys.MISSION_GOAL) if g.kind != "cancel"]
    raw = [x for x in rec.messages if x.encoding == RAW_ENCODING]
    t0 = goals[0].stamp_s if goals else (raw[0].log_time_s if raw else 0.0)
    states = [s for s in _decoded(rec, keys.ROBOT_STATE) if s.stamp_s >= t0]
    dets = _decoded(rec, keys.PEDS_DETECTIONS)
    paths = _decoded(rec, keys.PATH_REFERENCE)
    guidance = _decoded(rec, keys.GUIDANCE_TRAJECTORIES)
    plans = _decoded(rec, keys.MPCC_PLAN)
    diags = [d for d in _decoded(rec, keys.DIAG_PREFIX + "/")
             if isinstance(d, m.ServiceDiagnostics)]
    if paths:
        wp, width = paths[-1].waypoints_m, paths[-1].road_width_m
    elif goals and len(goals[0].waypoints_m) >= 2:
        wp, width = goals[0].waypoints_m, goals[0].road_width_m
    else:
        wp, width = np.zeros((0, 2)), 0.0

    robot = np.array([[s.x_m, s.y_m, s.stamp_s - t0] for s in states]).reshape(-1, 3)
    tracks: dict[int, list] = {}
    for d in dets:
        for i, pid in enumerate(d.ids):
            tracks.setdefault(int(pid) if pid >= 0 else -1 - i, []).append(
                (*d.positions_m[i], d.stamp_s - t0))
    t_end = max([robot[-1, 2] if len(robot) else 1.0]
                + [tr[-1][2] for tr in tracks.values()])
    norm = plt.Normalize(0.0, max(t_end, 1e-6))
    cmap = plt.get_cmap("viridis")

    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(2, 2, height_ratios=(1, 1.3))
    ax = fig.add_subplot(grid[0, :])
    if len(wp) >= 2:
        ax.plot(wp[:, 0], wp[:, 1], "k--", lw=0.8, label="reference path")
        _road_edges(ax, wp, width / 2)
    line = None
    for pid, tr in tracks.items():
        tr = np.array([p for p in tr if p[2] >= 0]).reshape(-1, 3)
        if len(tr) > 1:
            line = _time_line(ax, tr[:, :2], tr[:, 2], norm, cmap, lw=1.2, ls=(0, (2, 1.5)))
            ax.annotate(f"ped {pid}", tr[0, :2], fontsize=7)
    for i, p in enumerate(plans[::every]):
        if p.stamp_s >= t0 and len(p.states):
            ax.plot(p.states[:, 0], p.states[:, 1], "-", color="tab:red", lw=0.6, alpha=0.6,
                    label="MPCC plans" if i == 0 else None)
    first = True
    for g in guidance[::every]:
        if 0 <= g.selected < g.count and g.stamp_s >= t0:
            sel = g.positions_m[g.selected]
            ax.plot(sel[:, 0], sel[:, 1], "--", color="tab:orange", lw=0.6, alpha=0.7,
                    label="selected guidance" if first else None)
            first = False
    if len(robot) > 1:
        line = _time_line(ax, robot[:, :2], robot[:, 2], norm, cmap, lw=3.0)
    if line is not None:
        fig.colorbar(line, ax=ax, label="time [s]", pad=0.01)
    xs = np.concatenate([robot[:, 0], wp[:, 0] if len(wp) else [0.0]])
    ax.set_xlim(xs.min() - 2, xs.max() + 2)
    if len(wp):
        ax.set_ylim(wp[:, 1].min() - width / 2 - 1, wp[:, 1].max() + width / 2 + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(title or f"recording {rec.path.name}: top view")

    ax3 = fig.add_subplot(grid[1, 0], projection="3d")
    if len(robot):
        ax3.plot(robot[:, 0], robot[:, 1], robot[:, 2], color="tab:red", lw=2, label="robot")
    for pid, tr in tracks.items():
        tr = np.array([p for p in tr if p[2] >= 0]).reshape(-1, 3)
        if len(tr):
            ax3.plot(tr[:, 0], tr[:, 1], tr[:, 2], color="tab:blue", lw=1)
    for g in guidance[::every * 2]:
        if 0 <= g.selected < g.count and g.stamp_s >= t0:
            ts = g.stamp_s - t0 + np.arange(g.positions_m.shape[1]) * g.dt_s
            ax3.plot(g.positions_m[g.selected, :, 0], g.positions_m[g.selected, :, 1], ts,
                     color="tab:orange", lw=0.5, alpha=0.6)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("t [s]")
    ax3.set_title("state-time view (robot red, pedestrians blue, selected guidance orange)",
                  fontsize=9)

    axc = fig.add_subplot(grid[1, 1])
    per: dict[str, list] = {}
    for d in diags:
        per.setdefault(d.service, []).append(d)
    for i, (name, ds) in enumerate(sorted(per.items())):
        t = np.array([d.stamp_s - t0 for d in ds])
        colour = f"C{i}"
        axc.plot(t, [d.compute_ms_p50 for d in ds], "-", color=colour, label=f"{name} p50")
        axc.plot(t, [d.compute_ms_p95 for d in ds], ":", color=colour, label=f"{name} p95")
    axc.set_xlabel("time [s]")
    axc.set_ylabel("compute per tick [ms]")
    axc.set_title("compute time per service (diagnostics windows)", fontsize=9)
    axc.grid(alpha=0.3)
    if per:
        axc.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _save(fig, path)

