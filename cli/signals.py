"""Ctrl-C and SIGTERM as a request to stop: a command then ends cleanly, stopping what it
started, instead of dying in the middle of it."""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def stop_on_signals() -> tuple[threading.Event, Callable[[], None]]:
    """An event set on SIGINT or SIGTERM from now on, and a function that puts back the
    handlers it replaced (for a command that goes on after its stoppable part)."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stop, restore
