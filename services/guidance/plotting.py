"""Plots of recorded guidance debug data (GuidanceResult.debug), like the paper's Figs. 2 and 4.

    draw_state_time(ax3d, debug)  obstacles as slanted cylinders in (x, y, t), the PRM graph
                                  (start/goal red, guards orange, connectors coloured), geometric
                                  paths, control points, splines (the selected one thick)
    draw_top_view(ax, debug)      the same seen from above

The planner never calls these; `gmpcc plot --guidance` draws recorded results with them.
"""
from __future__ import annotations

import numpy as np

_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
            "tab:cyan", "tab:gray")


def _colour(i: int) -> str:
    return _COLOURS[i % len(_COLOURS)]


def draw_state_time(ax, debug: dict, *, inflate: bool = True, cylinder_every: int = 4,
                    show_graph: bool = True, show_control_points: bool = True) -> None:
    """Draw one guidance iteration in state-time on a 3-D axes (projection='3d').

    inflate: draw each pedestrian with radius r + r_obs (the region the robot's centre must avoid,
    as in the paper's snapshots) instead of r_obs. Times are seconds from the iteration's now."""
    obst = np.asarray(debug["obstacle_positions"])
    times = np.asarray(debug["obstacle_times_s"])
    radius = debug["obstacle_radius_m"] + (debug["robot_radius_m"] if inflate else 0.0)
    ang = np.linspace(0.0, 2.0 * np.pi, 24)
    ts = times[::max(1, cylinder_every)]
    for j in range(obst.shape[0]):
        c = obst[j, ::max(1, cylinder_every)]
        xs = c[:, 0, None] + radius * np.cos(ang)[None]
        ys = c[:, 1, None] + radius * np.sin(ang)[None]
        zs = np.repeat(ts[:, None], ang.size, axis=1)
        ax.plot_surface(xs, ys, zs, color="0.3", alpha=0.25, linewidth=0, shade=False)
    if show_graph:
        for e in np.asarray(debug["edges_xyt"]).reshape(-1, 3, 3):
            ax.plot(e[:, 0], e[:, 1], e[:, 2], color="0.55", lw=0.8, ls=":")
        nodes = np.asarray(debug["nodes_xyt"]).reshape(-1, 3)
        kinds = list(debug["node_kind"])
        for kind, colour, size in (("start", "red", 40), ("goal", "red", 40), ("guard", "orange", 30),
                                   ("connector", "tab:blue", 20)):
            sel = np.array([k == kind for k in kinds], dtype=bool)
            if sel.any():
                ax.scatter(nodes[sel, 0], nodes[sel, 1], nodes[sel, 2], color=colour, s=size,
                           depthshade=False, label=kind)
        goals = np.asarray(debug["goals_xyt"]).reshape(-1, 3)
        if goals.shape[0] > 1:
            ax.scatter(goals[:, 0], goals[:, 1], goals[:, 2], color="red", marker="x", s=25)
    for i, p in enumerate(debug["geometric_paths"]):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_colour(i), lw=1.0, alpha=0.7)
    ct = np.asarray(debug["control_times_s"])
    if show_control_points:
        for i, q in enumerate(np.asarray(debug["control_points_initial"])):
            ax.scatter(q[:, 0], q[:, 1], ct, color="green", marker="s", s=6, depthshade=False)
        for i, q in enumerate(np.asarray(debug["control_points"])):
            ax.scatter(q[:, 0], q[:, 1], ct, color="black", marker="s", s=6, depthshade=False)
    t_out = np.asarray(debug["times_s"])
    for i, s in enumerate(np.asarray(debug["spline_positions"])):
        thick = i == debug["selected"]
        ax.plot(s[:, 0], s[:, 1], t_out, color=_colour(i), lw=3.5 if thick else 1.2,
                label=f"id {int(debug['ids'][i])}" + (" (selected)" if thick else ""))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("t [s]")


def draw_top_view(ax, debug: dict, *, inflate: bool = False, track_every: int = 20) -> None:
    """Draw one guidance iteration from above on a 2-D axes: pedestrians now (discs) and their
    predictions (dotted, a faint disc every `track_every` steps), graph nodes, geometric paths,
    splines (the selected one thick)."""
    from matplotlib.patches import Circle

    obst = np.asarray(debug["obstacle_positions"])
    radius = debug["obstacle_radius_m"] + (debug["robot_radius_m"] if inflate else 0.0)
    for j in range(obst.shape[0]):
        ax.plot(obst[j, :, 0], obst[j, :, 1], color="0.4", lw=0.8, ls=":")
        ax.add_patch(Circle(obst[j, 0], radius, color="0.2", alpha=0.8))
        for c in obst[j, ::max(1, track_every)][1:]:
            ax.add_patch(Circle(c, radius, color="0.5", alpha=0.12))
    start = np.asarray(debug["start_xyt"])
    ax.add_patch(Circle(start[:2], debug["robot_radius_m"], color="tab:red", alpha=0.6))
    nodes = np.asarray(debug["nodes_xyt"]).reshape(-1, 3)
    kinds = list(debug["node_kind"])
    for kind, colour in (("guard", "orange"), ("connector", "tab:blue"), ("goal", "red")):
        sel = np.array([k == kind for k in kinds], dtype=bool)
        if sel.any():
            ax.scatter(nodes[sel, 0], nodes[sel, 1], color=colour, s=14, zorder=3, label=kind)
    for i, p in enumerate(debug["geometric_paths"]):
        ax.plot(p[:, 0], p[:, 1], color=_colour(i), lw=0.8, ls="--", alpha=0.8)
    for i, s in enumerate(np.asarray(debug["spline_positions"])):
        thick = i == debug["selected"]
        ax.plot(s[:, 0], s[:, 1], color=_colour(i), lw=3.0 if thick else 1.2,
                label=f"id {int(debug['ids'][i])}" + (" (selected)" if thick else ""))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
