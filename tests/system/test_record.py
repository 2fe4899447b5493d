"""Recording (issue 14): a real demo (four service processes, Zenoh on loopback) recorded with
`gmpcc demo --record`, read back with the mcap reader; a damaged file or another schema version
refused with a clear error."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from cli.demo import plan_services
from common import codec, keys
from common.config import WorldConfig
from common.runtime.client import Client
from orchestration.diagnostics import DiagCollector
from orchestration.mission import wait_ready
from orchestration.processes import ServiceGroup, loopback_plan, stop_processes
from record.mcap_log import RAW_ENCODING, RecordingError, read_recording
from record.scene import SCENE_TOPIC, TIMING_PREFIX
from sim.judge import RunObserver
from sim.metrics import SUCCESS
from sim.scenarios import load_scenario
from tests.conftest import ROOT, gmpcc_cmd, unique_ns

SERVICES = ("robot_bridge", "predictor", "guidance", "mpcc")
# message rates of the demo (deploy/local.yaml, the demo's detections, the mission repeat)
RATES_HZ = {keys.ROBOT_STATE: 50.0, keys.PEDS_DETECTIONS: 20.0, keys.PEDS_PREDICTIONS: 20.0,
            keys.GUIDANCE_TRAJECTORIES: 20.0, keys.MPCC_PLAN: 20.0, keys.ROBOT_CMD: 20.0,
            keys.MISSION_GOAL: 1.0, **{f"diag/{s}": 1.0 for s in SERVICES}}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded headon-2 demo: (MCAP path, the demo's JSON summary)."""
    d = tmp_path_factory.mktemp("rec")
    path, summary = d / "demo.mcap", d / "demo.json"
    out = subprocess.run(gmpcc_cmd("demo", "--record", path, "--json", summary, "--quiet"),
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    return path, json.loads(summary.read_text())


def _rate_hz(stamps):
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def test_record_demo_reads_back(recorded):
    path, doc = recorded
    ns = doc["mission"]["namespace"]
    with open(path, "rb") as f:       # the mcap package's own reader
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        per_topic: dict[str, list] = {}
        for _schema, channel, msg in reader.iter_messages(log_time_order=True):
            per_topic.setdefault(channel.topic, []).append(msg)
    for rel in [*RATES_HZ, keys.PATH_REFERENCE, keys.MISSION_STATUS,
                *(f"alive/{s}" for s in SERVICES)]:
        assert keys.key(ns, rel) in topics, f"no channel for {rel}"
    for rel, hz in RATES_HZ.items():
        stamps = [m.log_time / 1e9 for m in per_topic[keys.key(ns, rel)]]
        assert _rate_hz(stamps) == pytest.approx(hz, rel=0.10), rel
    for topic, msgs in per_topic.items():
        ch = topics[topic]
        if ch.message_encoding != RAW_ENCODING:
            continue
        want = keys.type_for(ch.metadata["key"])
        schema = summary.schemas[ch.schema_id]
        assert schema.name == f"gmpcc/{want.TYPE_TAG}/v{want.SCHEMA_VERSION}"
        for m in msgs:
            codec.decode(m.data, expected=want)
    # one scene per planner tick, and timing per service
    assert len(per_topic[SCENE_TOPIC]) == len(per_topic[keys.key(ns, keys.MPCC_PLAN)])
    scene = json.loads(per_topic[SCENE_TOPIC][-1].data)
    ids = {e["id"] for e in scene["entities"]}
    assert {"road", "robot", "guidance", "plan", "ped/0", "ped/1"} <= ids
    for s in SERVICES:
        timing = [json.loads(m.data) for m in per_topic[TIMING_PREFIX + s]]
        assert timing and all(t["service"] == s and t["rate_hz"] >= 0 for t in timing)
    # liveliness: each service appeared and, at its stop, disappeared
    for s in SERVICES:
        seen = [json.loads(m.data)["alive"] for m in per_topic[keys.key(ns, f"alive/{s}")]]
        assert seen[0] is True and seen[-1] is False


def test_truncated_and_corrupt_files_refused(recorded, tmp_path):
    data = recorded[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="corrupt or truncated"):
        read_recording(cut)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is no mcap file at all" * 10)
    with pytest.raises(RecordingError, match="not a readable MCAP"):
        read_recording(bad)
    flipped = bytearray(data)
    flipped[len(data) // 3: len(data) // 3 + 64] = bytes(64)
    (tmp_path / "flip.mcap").write_bytes(bytes(flipped))
    with pytest.raises(RecordingError):
        read_recording(tmp_path / "flip.mcap")
    missing = tmp_path / "none.mcap"
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(missing)
    out = subprocess.run(gmpcc_cmd("replay", cut), cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "corrupt or truncated" in out.stderr


def test_other_schema_version_named(tmp_path):
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("gmpcc", {"format": "gmpcc-recording", "version": "1", "namespace": "g"})
        sid = w.register_schema("gmpcc/mpcc.plan/v2", "gmpcc-msgpack", b"{}")
        cid = w.register_channel("g/mpcc/plan", "msgpack", sid, {"key": "mpcc/plan"})
        w.add_message(cid, log_time=1, data=b"\x80", publish_time=1)
        w.finish()
    with pytest.raises(RecordingError, match="schema version 2 of 'mpcc.plan', this build "
                                             "speaks version 3"):
        read_recording(path)


def _side(values) -> float:
    """+1 left, -1 right: the sign of the largest lateral excursion."""
    values = np.asarray(values, float)
    return float(np.sign(values[np.argmax(np.abs(values))]))


def _selected_side(trajectories) -> float:
    """The side the guidance selected most often (sign of the selected trajectory's mean y)."""
    signs = [np.sign(np.mean(g.positions_m[g.selected, :, 1])) for g in trajectories
             if 0 <= g.selected < g.count]
    return float(np.sign(np.sum(signs)))


def test_replay_detections_and_mission_into_fresh_launch(recorded, tmp_path):
    """The recorded run's detections and mission replayed into four fresh service processes:
    the mission ends the same way and the guidance passes on the same side."""
    path, doc = recorded
    rec = read_recording(path)
    assert doc["outcome"] == "success" and not doc["collided"]
    t0_rec = codec.decode(rec.on(keys.MISSION_GOAL)[0].data).stamp_s
    rec_states = [codec.decode(x.data) for x in rec.on(keys.ROBOT_STATE)]
    rec_side = _side([s.y_m for s in rec_states if s.stamp_s >= t0_rec])
    rec_guidance = _selected_side(codec.decode(x.data) for x in rec.on(keys.GUIDANCE_TRAJECTORIES))
    assert rec_side != 0 and rec_guidance == rec_side

    scenario = load_scenario("headon-2")
    world = dataclasses.replace(WorldConfig(), road_width_m=scenario.road_width_m)
    plan = plan_services("guidance", scenario, world)
    specs, me = loopback_plan(plan["names"], rates_hz=plan["rates_hz"], configs=plan["configs"],
                              options=plan["options"], factories=plan["factories"])
    ns = unique_ns("replay")
    with ServiceGroup(specs, ns, tmp_path) as group, \
            Client(group.client_options(listen=(me,)), ns) as link:
        states = link.subscribe(keys.ROBOT_STATE)
        goals = link.subscribe(keys.MISSION_GOAL)
        status = link.subscribe(keys.MISSION_STATUS)
        guidance = link.subscribe(keys.GUIDANCE_TRAJECTORIES)
        wait_ready(group, link, DiagCollector(), timeout_s=120.0)
        cmd = gmpcc_cmd("replay", path, "--only", "peds/detections,mission/goal", "--ns", ns,
                        *[a for ep in group.listen_endpoints() for a in ("-e", ep)])
        replay = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        try:
            got_states, got_guidance, final = [], [], None
            goal = None
            deadline = time.monotonic() + scenario.time_limit_s + 40.0
            while time.monotonic() < deadline and final is None:
                got_states += states.take(0.1)
                got_guidance += guidance.take()
                goal = goal or next(iter(goals.take()), None)
                for st in status.take():
                    if goal is not None and st.id == goal.id and st.state in (
                            "succeeded", "aborted", "cancelled"):
                        final = st
            replay.wait(timeout=scenario.time_limit_s + 20.0)
        finally:
            stop_processes({"replay": replay})
            replay.stderr.close()
    assert goal is not None and goal.id.startswith(codec.decode(
        rec.on(keys.MISSION_GOAL)[0].data).id + "~replay-")
    assert goal.stamp_s > t0_rec                     # moved to the replay's time
    assert final is not None and final.state == "succeeded", final
    observer = RunObserver(scenario.instantiate(0), scenario.waypoints_m, goal.stamp_s,
                           scenario.time_limit_s, world)
    for s in sorted(got_states, key=lambda s: s.stamp_s):
        observer.add_state(s)
    assert observer.outcome == SUCCESS and observer.collision_checks == 0
    assert _side([s.y_m for s in got_states if s.stamp_s >= goal.stamp_s]) == rec_side
    assert _selected_side(got_guidance) == rec_guidance


def test_plot_mcap_draws_the_recording(recorded, tmp_path):
    out = tmp_path / "rec.png"
    done = subprocess.run(gmpcc_cmd("plot", "--mcap", recorded[0], "--out", out), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 50_000
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    done = subprocess.run(gmpcc_cmd("plot", "--mcap", bad), cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "not a readable MCAP" in done.stderr
