"""Recording (issue 14): a real demo (four service processes, Zenoh on loopback) recorded with
`gmpcc demo --record`, read back with the mcap reader; a damaged file or another schema version
refused with a clear error."""
from __future__ import annotations

import json
import subprocess

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from common import codec, keys
from record.mcap_log import RAW_ENCODING, RecordingError, read_recording
from record.scene import SCENE_TOPIC, TIMING_PREFIX
from tests.conftest import ROOT, gmpcc_cmd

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
