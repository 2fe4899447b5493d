"""The parts of recording that need no network (issue 14): the scene built from messages, stamps
and mission ids moved by a replay, the MCAP round trip, and the saved Foxglove layout."""
from __future__ import annotations

import json

import numpy as np
import pytest

from common import codec, keys
from common import messages as m
from record.mcap_log import McapSink, read_recording
from record.replay import Replay
from record.scene import SCENE_TOPIC, TIMING_PREFIX, SceneBuilder
from tests.conftest import ROOT


def _plan(t):
    return m.MpccPlan(stamp_s=t, dt_s=0.2, method="guidance", status="ok",
                      states=np.zeros((5, 5)), inputs=np.zeros((4, 2)), predictions_stamp_s=-1.0,
                      guidance_stamp_s=t - 0.05)


def test_scene_has_every_part_and_selected_highlighted():
    b = SceneBuilder()
    b.add(keys.ROBOT_STATE, m.RobotState(stamp_s=1.0, x_m=1.0, y_m=0.5, heading_rad=0.1,
                                         v_mps=1.0))
    b.add(keys.PATH_REFERENCE, m.ReferencePath(stamp_s=1.0, road_width_m=6.0, v_ref_mps=1.5,
                                               waypoints_m=np.array([[0.0, 0.0], [25.0, 0.0]])))
    b.add(keys.PEDS_PREDICTIONS, m.PedestrianPredictions(
        stamp_s=1.0, dt_s=0.2, radius_m=0.3, ids=np.array([7]),
        positions_m=np.zeros((1, 3, 2)), velocities_mps=np.zeros((1, 2)),
        covariances_m2=np.zeros((1, 3, 2, 2))))
    b.add(keys.GUIDANCE_TRAJECTORIES, m.GuidanceTrajectories(
        stamp_s=1.0, dt_s=0.2, selected=1, ids=np.array([3, 4]), costs=np.array([2.0, 1.0]),
        positions_m=np.zeros((2, 4, 2)), velocities_mps=np.zeros((2, 4, 2))))
    (topic, schema, _js, doc), = b.add(keys.MPCC_PLAN, _plan(1.0))
    assert topic == SCENE_TOPIC and schema == "foxglove.SceneUpdate"
    ents = {e["id"]: e for e in json.loads(json.dumps(doc))["entities"]}
    assert set(ents) == {"road", "robot", "ped/7", "guidance", "plan"}
    assert ents["ped/7"]["texts"][0]["text"] == "ped 7"
    widths = [ln["thickness"] for ln in ents["guidance"]["lines"]]
    assert widths[1] > widths[0]                      # the selected one
    assert ents["guidance"]["texts"][1]["text"].startswith("* g4")
    diag = m.ServiceDiagnostics(stamp_s=1.0, service="mpcc", host="h", pid=1, target_hz=20.0,
                                rate_hz=19.5, ticks=20, overruns=1, compute_ms_mean=3.0,
                                compute_ms_p50=2.5, compute_ms_p95=4.0, compute_ms_max=6.0,
                                rejected=0)
    (topic, _s, _js, doc), = b.add("diag/mpcc", diag)
    assert topic == TIMING_PREFIX + "mpcc" and doc["rate_hz"] == 19.5


def test_roundtrip_and_replay_shift(tmp_path):
    path = tmp_path / "r.mcap"
    sink = McapSink(path, "ns")
    mission = m.Mission(stamp_s=100.0, id="run-1", kind="goal", goal_m=np.array([5.0, 0.0]))
    sink.raw("ns/mission/goal", codec.encode(mission), 100.0, m.Mission)
    sink.raw("ns/mpcc/plan", codec.encode(_plan(101.0)), 101.0, m.MpccPlan)
    sink.alive("ns/alive/mpcc", True, 100.5)
    sink.close()
    rec = read_recording(path)
    assert rec.namespace == "ns" and len(rec.messages) == 3
    r = Replay(rec, speed=2.0)
    assert r.duration_s == pytest.approx(0.5)
    moved = r.shifted(codec.decode(rec.on("mpcc/plan")[0].data), 1000.0)
    assert moved.stamp_s == pytest.approx(1000.5)
    assert moved.guidance_stamp_s == pytest.approx(1000.475)
    assert moved.predictions_stamp_s == -1.0              # 'none' stays none
    again = r.shifted(mission, 1000.0)
    assert again.id == "run-1~replay-1000.000" and again.stamp_s == pytest.approx(1000.0)
    assert r.shifted(mission, 1000.0).id == again.id      # repeats stay one mission
    assert [k for k, _t, _m in Replay(rec, only=["mpcc/plan"]).items] == ["mpcc/plan"]


def test_saved_layout_names_the_channels():
    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    text = json.dumps(layout["configById"])
    assert SCENE_TOPIC in text
    for s in ("robot_bridge", "predictor", "guidance", "mpcc"):
        assert f"{TIMING_PREFIX}{s}.compute_ms_p95" in text


def _to_sdk(fm, name: str, value):
    """Build the Foxglove SDK's message objects from a scene document (keyword arguments: a
    field name the SDK does not know fails)."""
    classes = {"deletions": fm.SceneEntityDeletion, "entities": fm.SceneEntity,
               "timestamp": fm.Timestamp, "lifetime": fm.Duration, "metadata": fm.KeyValuePair,
               "arrows": fm.ArrowPrimitive, "cubes": fm.CubePrimitive,
               "spheres": fm.SpherePrimitive, "cylinders": fm.CylinderPrimitive,
               "lines": fm.LinePrimitive, "triangles": fm.TriangleListPrimitive,
               "texts": fm.TextPrimitive, "models": fm.ModelPrimitive, "pose": fm.Pose,
               "position": fm.Vector3, "orientation": fm.Quaternion, "size": fm.Vector3,
               "color": fm.Color, "colors": fm.Color, "points": fm.Point3}
    if isinstance(value, list):
        return [_to_sdk(fm, name, v) for v in value]
    if isinstance(value, dict):
        return classes[name](**{k: _to_sdk(fm, k, v) for k, v in value.items()})
    return value


def test_scene_document_fits_the_sdk_schema():
    fm = pytest.importorskip("foxglove.messages")
    b = SceneBuilder()
    b.add(keys.ROBOT_STATE, m.RobotState(stamp_s=1.0, x_m=1.0, y_m=0.5, heading_rad=0.1,
                                         v_mps=1.0))
    (_t, _s, _js, doc), = b.add(keys.MPCC_PLAN, _plan(1.0))
    doc = json.loads(json.dumps(doc))
    for d in doc["deletions"]:       # enums are ints in JSON, the SDK's own types in Python
        assert d["type"] == int(fm.SceneEntityDeletionType.All)
        d["type"] = fm.SceneEntityDeletionType.All
    for e in doc["entities"]:
        for ln in e["lines"]:
            assert ln["type"] == int(fm.LinePrimitiveLineType.LineStrip)
            ln["type"] = fm.LinePrimitiveLineType.LineStrip
    update = fm.SceneUpdate(**{k: _to_sdk(fm, k, v) for k, v in doc.items()})
    assert len(update.encode()) > 100
