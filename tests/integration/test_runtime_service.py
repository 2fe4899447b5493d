"""A service fed malformed messages on every input keeps its rate, counts the rejections per
input in its diagnostics and logs each distinct reason once (real processes, real Zenoh on
loopback)."""
from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest

from common import codec, keys
from common import messages as m
from common.registry import factory
from common.runtime.session import SessionOptions, open_session
from common.runtime.tap import Tap
from tests.conftest import endpoint, unique_ns, wait_until

TEST_NODE = "tests.integration.nodes:build_node"


def valid_message(cls: type):
    """A valid instance of a message class: zeros, empty arrays of the declared rank."""
    values = {}
    for f in dataclasses.fields(cls):
        if f.metadata.get("array"):
            shape = [d if isinstance(d, int) else 1 for d in f.metadata["shape"]]
            values[f.name] = np.zeros(shape, dtype=f.metadata["dtype"])
        elif f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
            continue
        else:
            values[f.name] = {"float": 0.0, "int": 0, "str": "x", "bool": False,
                              "dict": {}}[str(f.type)]
    return cls(**values)


def _frame(msg) -> dict:
    return msgpack.unpackb(codec.encode(msg), raw=False)


def bad_payloads(cls: type) -> dict[str, bytes]:
    """One payload per kind of fault a sender can make, for an input of message type `cls`."""
    good = codec.encode(valid_message(cls))
    out = {"garbage": b"\x00\xff not msgpack \xc1\xc1",
           "truncated": good[: len(good) // 2]}
    frame = _frame(valid_message(cls))
    frame["v"] = cls.SCHEMA_VERSION + 41
    out["wrong_version"] = msgpack.packb(frame, use_bin_type=True)
    other = m.RobotState if cls is not m.RobotState else m.VelocityCommand
    out["wrong_type"] = codec.encode(valid_message(other))
    frame = _frame(valid_message(cls))
    floats = [f.name for f in dataclasses.fields(cls) if str(f.type) == "float"]
    frame["f"][floats[0]] = float("nan")
    out["nan"] = msgpack.packb(frame, use_bin_type=True)
    frame = _frame(valid_message(cls))
    arrays = [f for f in dataclasses.fields(cls) if f.metadata.get("array")]
    if arrays:  # an array with a named dimension far beyond its limit
        f = arrays[0]
        shape = [d if isinstance(d, int) else m.DIM_LIMITS[d] + 1 for d in f.metadata["shape"]]
        arr = np.zeros(shape, dtype=f.metadata["dtype"])
        frame["f"][f.name] = {"d": arr.dtype.str, "s": list(arr.shape), "b": arr.tobytes()}
    else:  # no arrays: a string far beyond the limit
        strings = [f.name for f in dataclasses.fields(cls) if str(f.type) == "str"]
        frame["f"][strings[0] if strings else floats[0]] = "x" * (codec.MAX_STRING_CHARS + 1)
    out["oversized"] = msgpack.packb(frame, use_bin_type=True)
    return out


# the test node, plus the real light services (docs/contracts.md)
CASES = [("counter", TEST_NODE, 50.0)] + [(name, name, 20.0) for name in ("robot_bridge", "predictor")]


def _node_inputs(spec: str):
    return factory(spec)().inputs


def test_malformed_inputs_counted_rate_kept(procs):
    started = []
    for name, spec, rate_hz in CASES:
        ns, ep = unique_ns(), endpoint()
        p = procs.start("service", spec, "--name", name, "--rate", rate_hz, "--ns", ns,
                        "--listen", ep, name=name)
        started.append((name, spec, rate_hz, ns, ep, p))
    with open_session(SessionOptions(connect=tuple(s[4] for s in started))) as session:
        taps = {name: Tap(session, keys.diag_key(ns, name)) for name, _, _, ns, _, _ in started}
        latest: dict[str, m.ServiceDiagnostics] = {}

        def diag_where(name, predicate):
            def check():
                for _k, payload, _t in taps[name].take():
                    latest[name] = codec.decode(payload, expected=m.ServiceDiagnostics)
                d = latest.get(name)
                return d if d is not None and predicate(d) else None
            return check

        for name, *_ in started:
            wait_until(diag_where(name, lambda d: True), 30, message=f"{name} diagnostics")
        published: dict[str, dict[str, int]] = {}
        for name, spec, _rate, ns, _ep, _p in started:
            published[name] = {}
            for spec_in in _node_inputs(spec):
                pub = session.declare_publisher(keys.key(ns, spec_in.key))
                wait_until(lambda: pub.matching_status.matching, 10,
                           message=f"{name} subscribed to {spec_in.key}")
                payloads = bad_payloads(spec_in.msg_type)
                for payload in payloads.values():
                    pub.put(payload)
                pub.put(payloads["garbage"])  # a reason seen before: counted, not logged again
                published[name][spec_in.name] = len(payloads) + 1
                pub.undeclare()
        for name, _spec, rate_hz, _ns, _ep, p in started:
            d = wait_until(diag_where(name, lambda d, n=name: all(
                d.inputs[i]["rejected"] == k for i, k in published[n].items())), 15,
                message=f"{name} counting every rejection")
            assert d.rejected == sum(published[name].values())
            assert all(d.inputs[i]["last_error"] for i in published[name])
            # a diagnostics window entirely after the flood: still at its rate
            after = d.stamp_s
            d = wait_until(diag_where(name, lambda d: d.stamp_s > after + 0.5), 10)
            assert d.target_hz == rate_hz
            assert 0.8 * rate_hz <= d.rate_hz <= 1.2 * rate_hz, d.rate_hz
            assert p.poll() is None, f"{name} died: {procs.log(p)}"
        for tap in taps.values():
            tap.close()
    name, *_rest, p = started[0]
    with pytest.raises(codec.DecodeError) as garbage:
        codec.decode(bad_payloads(m.RobotState)["garbage"])
    log = procs.log(p)
    # published twice on each input, logged once on each
    assert log.count(f"rejected a message: {garbage.value}\n") == len(published[name]), log


def test_bad_payload_kinds_refused_by_codec():
    """The payloads above are each refused by the decoder (so the counts above mean what they say)."""
    for cls in (m.PedestrianDetections, m.VelocityCommand, m.ReferencePath):
        for kind, payload in bad_payloads(cls).items():
            with pytest.raises(codec.DecodeError):
                codec.decode(payload, expected=cls)
        codec.decode(codec.encode(valid_message(cls)), expected=cls)
