"""The listening loop of `gmpcc record` and `gmpcc view`: every sample under the namespace (or
the keys asked for) and every liveliness change, from a `common.runtime` client, handed to
sinks with its receive time; decoded messages feed a `SceneBuilder` whose views go to the same
sinks. A sink has `raw(full_key, payload, t_s, msg_type)`, `alive(full_key, alive, t_s)`,
`view(topic, schema, json_schema, doc, t_s)` and `close()`."""
from __future__ import annotations

import threading
import time

from common import codec, keys
from record.scene import SceneBuilder


class RecordLoop:
    def __init__(self, client, sinks: list, key_exprs: list[str] | None = None,
                 liveliness: bool = True):
        self.namespace = client.namespace
        self.sinks = sinks
        self.scene = SceneBuilder()
        self.taps = [client.tap(k) for k in (key_exprs or ["**"])]
        self.watch = client.liveliness() if liveliness else None
        self.counts: dict[str, int] = {}
        self.undecodable = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def poll(self, timeout_s: float = 0.05) -> int:
        """Hand over what arrived (waiting up to timeout_s for the first tap); returns how many."""
        items = []
        for i, tap in enumerate(self.taps):
            items += tap.take(timeout_s if i == 0 else 0.0)
        events = self.watch.changes() if self.watch is not None else []
        for full_key, alive, t_s in events:
            for s in self.sinks:
                s.alive(full_key, alive, t_s)
        items.sort(key=lambda it: it[2])
        for full_key, payload, t_s in items:
            rel = keys.split(self.namespace, full_key)
            self.counts[rel] = self.counts.get(rel, 0) + 1
            try:
                msg = codec.decode(payload)
            except codec.DecodeError:
                msg = None
                self.undecodable += 1
            msg_type = type(msg) if msg is not None else keys.type_for(rel)
            for s in self.sinks:
                s.raw(full_key, payload, t_s, msg_type)
            if msg is not None:
                for topic, schema, json_schema, doc in self.scene.add(rel, msg):
                    for s in self.sinks:
                        s.view(topic, schema, json_schema, doc, t_s)
        return len(items) + len(events)

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
        """Poll until `duration_s` passes or `stop` (or `self.stop()`) is set."""
        end = None if duration_s is None else time.monotonic() + duration_s
        stop = stop or self._stop
        while not (stop.is_set() or self._stop.is_set()):
            if end is not None and time.monotonic() >= end:
                break
            self.poll(0.05)
        self.poll(0.0)

    def start(self) -> "RecordLoop":
        """Run in a thread (inside `gmpcc demo`) until `stop()`."""
        self._thread = threading.Thread(target=self.run, name="record", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        for s in self.sinks:
            s.close()
