"""One-hop Zenoh latency between two processes on loopback (for `gmpcc bench transport`).

The pong process (`python -m common.runtime.pingpong --listen EP --ns NS`, a fresh interpreter)
sends back every payload it receives on `<ns>/bench/ping` to `<ns>/bench/pong`; the ping side
(`measure`) sends one payload at a time and times the round trip. One-hop latency is half the
round trip. Both sides receive through a channel with a blocking `recv()` in their own loop,
which DESIGN.md found faster than callbacks (its figures), and publish
with `express` (no batching: a message goes out at once).
"""
from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

import zenoh

from common.runtime.session import SessionOptions, open_session

STOP = b"\x00stop"


def _keys(namespace: str) -> tuple[str, str]:
    return f"{namespace}/bench/ping", f"{namespace}/bench/pong"


def pong(listen: str, namespace: str) -> int:
    """Echo every ping until the STOP payload."""
    ping_key, pong_key = _keys(namespace)
    with open_session(SessionOptions(listen=(listen,))) as session:
        sub = session.declare_subscriber(ping_key, zenoh.handlers.FifoChannel(16))
        pub = session.declare_publisher(pong_key, express=True)
        while True:
            sample = sub.recv()
            payload = sample.payload.to_bytes()
            if payload == STOP:
                break
            pub.put(payload)
        sub.undeclare()
        pub.undeclare()
    return 0


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class PingPong:
    """A pong process and the ping side's session; `round_trips(payload, n)` in seconds."""

    def __init__(self, namespace: str = "gmpccbench"):
        self.namespace = namespace
        self.endpoint = free_endpoint()
        self.proc = subprocess.Popen([sys.executable, "-m", "common.runtime.pingpong",
                                      "--listen", self.endpoint, "--ns", namespace])
        self.session = open_session(SessionOptions(connect=(self.endpoint,)))
        ping_key, pong_key = _keys(namespace)
        self._sub = self.session.declare_subscriber(pong_key, zenoh.handlers.FifoChannel(16))
        self._pub = self.session.declare_publisher(ping_key, express=True)
        deadline = time.monotonic() + 30.0
        while not self._pub.matching_status.matching:  # the pong process is up and subscribed
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("pong process did not come up")
            time.sleep(0.01)

    def round_trips(self, payload: bytes, n: int, warmup: int = 100) -> list[float]:
        out = []
        for i in range(warmup + n):
            t0 = time.perf_counter()
            self._pub.put(payload)
            self._sub.recv()
            if i >= warmup:
                out.append(time.perf_counter() - t0)
        return out

    def close(self) -> None:
        try:
            self._pub.put(STOP)
            self.proc.wait(5)
        except (subprocess.TimeoutExpired, zenoh.ZError, AttributeError):
            self.proc.kill()
            self.proc.wait(5)
        finally:
            for entity in (getattr(self, "_sub", None), getattr(self, "_pub", None)):
                if entity is not None:
                    entity.undeclare()
            if getattr(self, "session", None) is not None:
                self.session.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="pong side of gmpcc bench transport")
    p.add_argument("--listen", required=True)
    p.add_argument("--ns", default="gmpccbench")
    args = p.parse_args(argv)
    return pong(args.listen, args.ns)


if __name__ == "__main__":
    sys.exit(main())
