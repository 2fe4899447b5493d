"""Replay of a recording: its msgpack messages republished with their recorded timing, every
stamp inside them moved to now consistently (t -> start + (t - first) / speed for the log
times and the stamps alike), so that services take them as fresh. A mission's id (and the ids a
mission status names) get a replay suffix: a bridge answers an id it has seen and changes
nothing, so a second replay into the same launch still starts its mission; repeats of one
recorded mission stay repeats of one replayed id."""
from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

from common import codec
from common import messages as m
from record.mcap_log import RAW_ENCODING, Recording, RecordingError

STAMP_FIELDS = ("stamp_s", "predictions_stamp_s", "guidance_stamp_s")
ID_FIELDS = ("id", "request_id")
NO_STAMP_S = 0.0   # stamps below this are 'none' markers (-1), kept as they are


class Replay:
    """The messages of a recording on the relative keys `only` (None: every recorded key)."""

    def __init__(self, recording: Recording, only: list[str] | None = None, speed: float = 1.0):
        if not speed > 0:
            raise ValueError("speed must be positive")
        self.speed = speed
        raw = [x for x in recording.messages if x.encoding == RAW_ENCODING]
        if only:
            missing = sorted(set(only) - {x.key for x in raw})
            if missing:
                raise RecordingError(f"{recording.path}: nothing recorded on "
                                     f"{', '.join(missing)}")
            raw = [x for x in raw if x.key in only]
        self.items = []
        for x in raw:
            try:
                self.items.append((x.key, x.log_time_s, codec.decode(x.data)))
            except codec.DecodeError:
                continue   # recorded as received, refused as a service would
        self.first_s = self.items[0][1] if self.items else 0.0

    @property
    def duration_s(self) -> float:
        return (self.items[-1][1] - self.first_s) / self.speed if self.items else 0.0

    def shifted(self, msg, start_s: float):
        """The message with its stamps moved to a replay starting at wall time start_s."""
        changes = {}
        for name in STAMP_FIELDS:
            value = getattr(msg, name, None)
            if isinstance(value, float) and value >= NO_STAMP_S:
                changes[name] = start_s + (value - self.first_s) / self.speed
        if isinstance(msg, (m.Mission, m.MissionStatus)):
            for name in ID_FIELDS:
                value = getattr(msg, name, "")
                if value:
                    changes[name] = f"{value}~replay-{start_s:.3f}"
        return dataclasses.replace(msg, **changes)

    def run(self, publish: Callable[[str, object], None],
            stop: threading.Event | None = None) -> int:
        """Publish every message at its time (publish(rel_key, msg)); returns how many went."""
        stop = stop or threading.Event()
        start_s, start_mono = time.time(), time.monotonic()
        sent = 0
        for rel, t_s, msg in self.items:
            wait_s = start_mono + (t_s - self.first_s) / self.speed - time.monotonic()
            if wait_s > 0 and stop.wait(wait_s):
                break
            if stop.is_set():
                break
            publish(rel, self.shifted(msg, start_s))
            sent += 1
        return sent
