"""Listening to keys and liveliness from the tools (monitor, echo, hz), without zenoh outside
common/runtime/. The callbacks only store bytes, key and receive time; the tool decodes."""
from __future__ import annotations

import threading
import time
from collections import deque

import zenoh


class Tap:
    """Samples on a key expression (wildcards allowed), buffered for the tool's own loop.

    `take(timeout_s)` returns [(key, payload bytes, receive time s)] oldest first, waiting up to
    `timeout_s` for the first one; at most `limit` samples are buffered (the oldest dropped).
    """

    def __init__(self, session: zenoh.Session, key_expr: str, limit: int = 10_000):
        self._items: deque = deque(maxlen=limit)
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key_expr, self._callback)

    def _callback(self, sample: zenoh.Sample) -> None:
        item = (str(sample.key_expr), sample.payload.to_bytes(), time.time())
        with self._lock:
            self._items.append(item)
        self._ready.set()

    def take(self, timeout_s: float = 0.0) -> list[tuple[str, bytes, float]]:
        if timeout_s > 0:
            self._ready.wait(timeout_s)
        with self._lock:
            items = list(self._items)
            self._items.clear()
            self._ready.clear()
        return items

    def close(self) -> None:
        self._sub.undeclare()


class LivelinessWatch:
    """Liveliness tokens under a key expression: which are present now.

    Starts with a liveliness get (the tokens already there), then follows a liveliness
    subscriber (puts and deletes). `changes()` returns [(key, alive, time s)] since last call.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, get_timeout_s: float = 1.0):
        self._lock = threading.Lock()
        self._events: deque = deque(maxlen=10_000)
        # the get first, then the subscriber: its events (history included) come after the
        # get's answers, so a token that vanished in between ends up gone
        for reply in session.liveliness().get(key_expr, timeout=get_timeout_s):
            if reply.ok is not None:
                with self._lock:
                    self._events.append((str(reply.ok.key_expr), True, time.time()))
        self._sub = session.liveliness().declare_subscriber(key_expr, self._callback,
                                                            history=True)

    def _callback(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self._events.append((str(sample.key_expr), alive, time.time()))

    def changes(self) -> list[tuple[str, bool, float]]:
        with self._lock:
            events = list(self._events)
            self._events.clear()
        return events

    def close(self) -> None:
        self._sub.undeclare()
