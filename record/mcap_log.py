"""MCAP files of a gmpcc run: `McapSink` writes them, `read_recording` reads them back.

Channels (docs/view.md):
- one per received key, topic the full key, message encoding 'msgpack', the payload bytes as
  received; schema name 'gmpcc/<type tag>/v<schema version>' (encoding 'gmpcc-msgpack', data a
  JSON description of the fields), metadata {namespace, key (relative)};
- liveliness changes: topic '<ns>/alive/<service>', JSON {"alive": bool};
- the views of `record.scene` (/scene, /timing/<service>), JSON with a JSON schema.
Log time is the receive time (wall clock, ns); a metadata record 'gmpcc' names the format.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from common import keys
from common.messages import MESSAGE_TYPES

FORMAT = "gmpcc-recording"
FORMAT_VERSION = "1"
RAW_ENCODING = "msgpack"
RAW_SCHEMA_ENCODING = "gmpcc-msgpack"
ALIVE_SCHEMA = "gmpcc/liveliness"
ALIVE_JSON_SCHEMA = json.dumps({"type": "object",
                                "properties": {"alive": {"type": "boolean"}}}).encode()


class RecordingError(ValueError):
    """A file that is not a readable gmpcc recording (the message says why)."""


def raw_schema_name(tag: str, version: int) -> str:
    return f"gmpcc/{tag}/v{version}"


def parse_raw_schema(name: str) -> tuple[str, int] | None:
    parts = name.split("/")
    if len(parts) != 3 or parts[0] != "gmpcc" or not parts[2].startswith("v"):
        return None
    try:
        return parts[1], int(parts[2][1:])
    except ValueError:
        return None


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


class McapSink:
    """Writes a recording; `close()` finishes the file (its summary and index)."""

    def __init__(self, path: str | Path, namespace: str):
        self.path = Path(path)
        self.namespace = namespace
        self._file = open(self.path, "wb")
        self._w = Writer(self._file)
        self._w.start(profile="", library="gmpcc")
        self._w.add_metadata("gmpcc", {"format": FORMAT, "version": FORMAT_VERSION,
                                       "namespace": namespace})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.messages = 0

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self._w.register_schema(name, encoding, data)
        return sid

    def _channel(self, topic: str, encoding: str, schema_id: int, meta: dict) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channels[topic] = self._w.register_channel(topic, encoding, schema_id,
                                                                   meta)
        return cid

    def _put(self, cid: int, t_s: float, data: bytes) -> None:
        self._w.add_message(cid, log_time=_ns(t_s), data=data, publish_time=_ns(t_s))
        self.messages += 1

    def raw(self, full_key: str, payload: bytes, t_s: float, msg_type: type | None) -> None:
        """A payload as received; `msg_type` its decoded (or the key's) type, None if unknown."""
        cid = self._channels.get(full_key)
        if cid is None:
            if msg_type is None:
                sid = self._schema("gmpcc/unknown", RAW_SCHEMA_ENCODING, b"{}")
            else:
                desc = {"type": msg_type.TYPE_TAG, "version": msg_type.SCHEMA_VERSION,
                        "fields": [f.name for f in fields(msg_type)]}
                sid = self._schema(raw_schema_name(msg_type.TYPE_TAG, msg_type.SCHEMA_VERSION),
                                   RAW_SCHEMA_ENCODING, json.dumps(desc).encode())
            cid = self._channel(full_key, RAW_ENCODING, sid,
                                {"namespace": self.namespace,
                                 "key": keys.split(self.namespace, full_key)})
        self._put(cid, t_s, payload)

    def alive(self, full_key: str, alive: bool, t_s: float) -> None:
        sid = self._schema(ALIVE_SCHEMA, "jsonschema", ALIVE_JSON_SCHEMA)
        cid = self._channel(full_key, "json", sid, {"namespace": self.namespace,
                                                    "key": keys.split(self.namespace, full_key)})
        self._put(cid, t_s, json.dumps({"alive": alive}).encode())

    def view(self, topic: str, schema: str, json_schema: bytes, doc: dict, t_s: float) -> None:
        cid = self._channel(topic, "json", self._schema(schema, "jsonschema", json_schema), {})
        self._put(cid, t_s, json.dumps(doc).encode())

    def close(self) -> None:
        if self._file is not None:
            self._w.finish()
            self._file.close()
            self._file = None


@dataclass
class Message:
    topic: str
    key: str            # relative key ('' for a view channel)
    encoding: str
    schema: str
    log_time_s: float
    data: bytes


@dataclass
class Recording:
    path: Path
    namespace: str
    messages: list[Message] = field(default_factory=list)

    def on(self, rel_key: str) -> list[Message]:
        return [x for x in self.messages if x.key == rel_key]

    def topics(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for x in self.messages:
            out[x.topic] = out.get(x.topic, 0) + 1
        return out


def read_recording(path: str | Path) -> Recording:
    """Every message of a recording, in log-time order. Raises RecordingError for a file that
    is missing, not MCAP, truncated or corrupt, not a gmpcc recording, or recorded with a message
    schema version this build does not speak."""
    path = Path(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open: {exc.strerror}") from None
    with f:
        try:
            reader = make_reader(f, validate_crcs=True)   # a flipped byte is refused too
            meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
            out = []
            for schema, channel, msg in reader.iter_messages(log_time_order=True):
                out.append(Message(channel.topic, channel.metadata.get("key", ""),
                                   channel.message_encoding, schema.name if schema else "",
                                   msg.log_time / 1e9, bytes(msg.data)))
        except Exception as exc:  # noqa: BLE001 - a damaged file fails in the reader, the
            # decompressors (zstd, lz4) or struct unpacking, each with its own error types
            raise RecordingError(f"{path}: not a readable MCAP file (corrupt or truncated: "
                                 f"{type(exc).__name__}: {exc})") from None
    info = meta.get("gmpcc")
    if info is None or info.get("format") != FORMAT:
        raise RecordingError(f"{path}: an MCAP file but not a gmpcc recording (no 'gmpcc' "
                             "metadata)")
    if info.get("version") != FORMAT_VERSION:
        raise RecordingError(f"{path}: gmpcc recording format version {info.get('version')}, "
                             f"this build reads {FORMAT_VERSION}")
    for schema_name in sorted({x.schema for x in out if x.encoding == RAW_ENCODING}):
        parsed = parse_raw_schema(schema_name)
        if parsed is None:
            continue
        tag, version = parsed
        cls = MESSAGE_TYPES.get(tag)
        if cls is None:
            raise RecordingError(f"{path}: recorded message type {tag!r} is unknown to this "
                                 "build")
        if cls.SCHEMA_VERSION != version:
            raise RecordingError(f"{path}: recorded with schema version {version} of {tag!r}, "
                                 f"this build speaks version {cls.SCHEMA_VERSION}")
    return Recording(path, info.get("namespace", ""), out)
