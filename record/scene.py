"""Views Foxglove understands, built from decoded gmpcc messages, as JSON documents: a
foxglove.SceneUpdate per planner tick (each MPCC plan) and a timing document per service
diagnostics. The same documents go into an MCAP recording and to a live WebSocket viewer, so
recording needs no Foxglove package.

Scene: frame 'world' (x forward along the road, y left, metres); predicted positions, guidance
candidates and the plan are drawn at z = time ahead [s] (1 m per s), so that the 3D panel shows
the state-time view and the top-down camera the top view.
"""
from __future__ import annotations

import json
import math

import numpy as np

from common import messages as m
from common.config import RobotConfig, WorldConfig
from common.geometry import road_edges

SCENE_TOPIC = "/scene"
TIMING_PREFIX = "/timing/"
SCENE_SCHEMA = "foxglove.SceneUpdate"
TIMING_SCHEMA = "gmpcc.Timing"
FRAME = "world"

# colours (r, g, b, a)
ROAD = (0.2, 0.2, 0.2, 1.0)
ROBOT = (0.85, 0.1, 0.1, 0.9)
PED = (0.1, 0.35, 0.85, 0.8)
PREDICTION = (0.1, 0.35, 0.85, 0.5)
CANDIDATE = (0.6, 0.6, 0.6, 0.6)
SELECTED = (1.0, 0.55, 0.0, 1.0)
PLAN = (0.85, 0.1, 0.1, 1.0)

TIMING_FIELDS = ("target_hz", "rate_hz", "compute_ms_mean", "compute_ms_p50", "compute_ms_p95",
                 "compute_ms_max", "overruns", "ticks", "rejected")

# JSON schemas (Foxglove needs one per JSON channel; it draws a SceneUpdate by its name)
SCENE_JSON_SCHEMA = json.dumps({
    "title": SCENE_SCHEMA, "type": "object",
    "properties": {"deletions": {"type": "array"}, "entities": {"type": "array"}}}).encode()
TIMING_JSON_SCHEMA = json.dumps({
    "title": TIMING_SCHEMA, "type": "object",
    "properties": {"stamp_s": {"type": "number"}, "service": {"type": "string"},
                   **{f: {"type": "number"} for f in TIMING_FIELDS}}}).encode()


def _time(t_s: float) -> dict:
    sec = math.floor(t_s)
    return {"sec": int(sec), "nsec": int(round((t_s - sec) * 1e9)) % 1_000_000_000}


def _colour(c) -> dict:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _line(points_xyz, colour, thickness_m: float) -> dict:
    # millimetres are enough for a picture and keep the JSON (most of a recording) short
    pts = np.round(np.asarray(points_xyz, dtype=float), 3).tolist()
    return {"type": 0, "pose": _pose(), "thickness": thickness_m, "scale_invariant": False,
            "points": [{"x": x, "y": y, "z": z} for x, y, z in pts],
            "color": _colour(colour), "colors": [], "indices": []}


def _entity(t_s: float, eid: str, **prims) -> dict:
    out = {"timestamp": _time(t_s), "frame_id": FRAME, "id": eid, "lifetime": _time(0.0),
           "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = prims.get(kind, [])
    return out


def _text(x, y, z, text: str) -> dict:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 14.0,
            "scale_invariant": True, "color": _colour((0, 0, 0, 1)), "text": text}


def _cylinder(x, y, radius_m, height_m, colour, yaw=0.0) -> dict:
    return {"pose": _pose(x, y, height_m / 2, yaw),
            "size": {"x": 2 * radius_m, "y": 2 * radius_m, "z": height_m},
            "bottom_scale": 1.0, "top_scale": 1.0, "color": _colour(colour)}


class SceneBuilder:
    """Keeps the newest message of each kind; `add(rel_key, msg)` returns the views to log now:
    [(topic, schema name, JSON schema bytes, document)]."""

    def __init__(self, robot_radius_m: float = RobotConfig().radius_m,
                 pedestrian_radius_m: float = WorldConfig().pedestrian_radius_m):
        self.robot_radius_m = robot_radius_m
        self.pedestrian_radius_m = pedestrian_radius_m   # detections carry no radius
        self.state: m.RobotState | None = None
        self.path: m.ReferencePath | None = None
        self.predictions: m.PedestrianPredictions | None = None
        self.detections: m.PedestrianDetections | None = None
        self.guidance: m.GuidanceTrajectories | None = None
        self.scenes = 0

    def add(self, rel_key: str, msg) -> list[tuple[str, str, bytes, dict]]:
        if isinstance(msg, m.ServiceDiagnostics):
            return [(TIMING_PREFIX + msg.service, TIMING_SCHEMA, TIMING_JSON_SCHEMA,
                     timing_doc(msg))]
        if isinstance(msg, m.RobotState):
            self.state = msg
        elif isinstance(msg, m.ReferencePath):
            self.path = msg
        elif isinstance(msg, m.Mission) and msg.kind == "path" and self.path is None:
            self.path = m.ReferencePath(stamp_s=msg.stamp_s, road_width_m=msg.road_width_m,
                                        v_ref_mps=msg.v_ref_mps, waypoints_m=msg.waypoints_m,
                                        obstacles=list(msg.obstacles))
        elif isinstance(msg, m.PedestrianPredictions):
            self.predictions = msg
        elif isinstance(msg, m.PedestrianDetections):
            self.detections = msg
        elif isinstance(msg, m.GuidanceTrajectories):
            self.guidance = msg
        elif isinstance(msg, m.MpccPlan):
            self.scenes += 1
            return [(SCENE_TOPIC, SCENE_SCHEMA, SCENE_JSON_SCHEMA, self.scene(msg))]
        return []

    def scene(self, plan: m.MpccPlan) -> dict:
        """A SceneUpdate at the plan's stamp: everything replaced (a deletion of all first)."""
        now = plan.stamp_s
        ents = []
        if self.path is not None and len(self.path.waypoints_m) >= 2:
            wp = self.path.waypoints_m
            lines = [_line([(*a, 0), (*b, 0)], ROAD, 0.05)
                     for _s, _n, a, b in road_edges(wp, self.path.road_width_m / 2, 5.0)]
            lines.append(_line([(*p, 0) for p in wp], (0.4, 0.4, 0.4, 0.6), 0.02))
            ents.append(_entity(now, "road", lines=lines))
        if self.state is not None:
            s = self.state
            ents.append(_entity(now, "robot", cylinders=[
                _cylinder(s.x_m, s.y_m, self.robot_radius_m, 0.3, ROBOT)],
                arrows=[{"pose": _pose(s.x_m, s.y_m, 0.3, s.heading_rad),
                         "shaft_length": 0.5, "shaft_diameter": 0.05, "head_length": 0.2,
                         "head_diameter": 0.15, "color": _colour(ROBOT)}]))
        p = self.predictions
        if p is not None:
            for i in range(p.count):
                pid = int(p.ids[i])
                xy = p.positions_m[i]
                ahead = np.arange(len(xy)) * p.dt_s
                ents.append(_entity(now, f"ped/{pid}", cylinders=[
                    _cylinder(xy[0, 0], xy[0, 1], p.radius_m, 0.15, PED)],
                    lines=[_line(np.column_stack([xy, ahead]), PREDICTION, 0.03)],
                    texts=[_text(xy[0, 0], xy[0, 1], 0.6, f"ped {pid}")]))
        elif self.detections is not None:
            d = self.detections
            for i in range(len(d.ids)):
                x, y = d.positions_m[i]
                ents.append(_entity(now, f"ped/{int(d.ids[i])}/{i}", cylinders=[
                    _cylinder(x, y, self.pedestrian_radius_m, 0.15, PED)],
                    texts=[_text(x, y, 0.6, f"ped {int(d.ids[i])}")]))
        g = self.guidance
        if g is not None:
            ahead = np.arange(g.positions_m.shape[1]) * g.dt_s
            lines, texts = [], []
            for i in range(g.count):
                sel = i == g.selected
                xyz = np.column_stack([g.positions_m[i], ahead])
                lines.append(_line(xyz, SELECTED if sel else CANDIDATE, 0.08 if sel else 0.03))
                end = g.positions_m[i, -1]
                texts.append(_text(end[0], end[1], ahead[-1] if len(ahead) else 0.0,
                                   f"{'* ' if sel else ''}g{int(g.ids[i])} "
                                   f"J={float(g.costs[i]):.1f}"))
            ents.append(_entity(now, "guidance", lines=lines, texts=texts))
        if len(plan.states):
            ahead = np.arange(len(plan.states)) * plan.dt_s
            ents.append(_entity(now, "plan", lines=[
                _line(np.column_stack([plan.states[:, :2], ahead]), PLAN, 0.06)]))
        return {"deletions": [{"timestamp": _time(now), "type": 1, "id": ""}], "entities": ents}


def timing_doc(d: m.ServiceDiagnostics) -> dict:
    """A service's timing for Foxglove's Plot panel: the diagnostics' numbers by name."""
    return {"stamp_s": d.stamp_s, "service": d.service,
            **{f: float(getattr(d, f)) for f in TIMING_FIELDS}}
