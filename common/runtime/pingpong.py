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

from common import keys
from common.runtime.session import SessionOptions, open_session
from common.security import Identity

STOP = b"\x00stop"
# over TLS (`certs`), a hop the access rules allow, checked as every message of a secure
# deployment is: the ping side is the MPCC putting robot/cmd, the pong side the robot bridge
# answering on robot/state
SECURE_ROLES = (("mpcc", keys.ROBOT_CMD), ("robot_bridge", keys.ROBOT_STATE))


def _keys(namespace: str, secure: bool = False) -> tuple[str, str]:
    if secure:
        return tuple(keys.key(namespace, rel) for _who, rel in SECURE_ROLES)
    return f"{namespace}/bench/ping", f"{namespace}/bench/pong"


def _options(namespace: str, certs: str | None, side: int, **endpoints) -> SessionOptions:
    identity = Identity(certs, SECURE_ROLES[side][0]) if certs is not None else None
    return SessionOptions(identity=identity, namespace=namespace, **endpoints)


def pong(listen: str, namespace: str, certs: str | None = None) -> int:
    """Echo every ping until the STOP payload."""
    ping_key, pong_key = _keys(namespace, certs is not None)
    with open_session(_options(namespace, certs, 1, listen=(listen,))) as session:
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


def free_endpoint(scheme: str = "tcp") -> str:
    """A loopback endpoint on a TCP port free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"{scheme}/127.0.0.1:{s.getsockname()[1]}"


class PingPong:
    """A pong process and the ping side's session; `round_trips(payload, n)` in seconds. With
    `certs` (a `gmpcc certs` folder) both sides speak TLS under the access rules."""

    def __init__(self, namespace: str = "gmpccbench", certs: str | None = None):
        self.namespace = namespace
        self.endpoint = free_endpoint("tls" if certs is not None else "tcp")
        extra = ["--certs", certs] if certs is not None else []
        self.proc = subprocess.Popen([sys.executable, "-m", "common.runtime.pingpong",
                                      "--listen", self.endpoint, "--ns", namespace, *extra])
        self.session = open_session(_options(namespace, certs, 0, connect=(self.endpoint,)))
        ping_key, pong_key = _keys(namespace, certs is not None)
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
    p.add_argument("--certs", default=None)
    args = p.parse_args(argv)
    return pong(args.listen, args.ns, args.certs)


if __name__ == "__main__":
    sys.exit(main())
