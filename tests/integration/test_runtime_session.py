"""Session settings that recovery depends on, checked on real Zenoh sessions on loopback."""
from __future__ import annotations

import socket
import threading
import time

from common.runtime.session import SessionOptions, open_session
from tests.conftest import free_port, wait_until


def test_a_handshake_with_a_frozen_peer_is_abandoned_and_retried():
    """A frozen process's port still completes TCP connects (the kernel accepts them), but the
    Zenoh handshake gets no answer: the connector waits out the handshake timeout before it
    tries again. Here a silent listener plays the frozen peer; once it is replaced by a real one
    the data must flow within the default handshake timeout (2 s) plus a retry (0.5 s) and
    slack. With Zenoh's own default (10 s) this took 10.6 s; with 2 s, 2.6 s."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    frozen = socket.socket()
    frozen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    frozen.bind(("127.0.0.1", port))
    frozen.listen(8)
    held: list[socket.socket] = []

    def accept_and_stay_silent():
        frozen.settimeout(10.0)
        try:
            held.append(frozen.accept()[0])
        except OSError:
            pass

    acceptor = threading.Thread(target=accept_and_stay_silent, daemon=True)
    acceptor.start()
    arrived: list[float] = []
    connector = open_session(SessionOptions(connect=(endpoint,)))
    real = None
    try:
        sub = connector.declare_subscriber("gmpcc-test/handshake", lambda _s: arrived.append(time.monotonic()))
        wait_until(lambda: held, 10.0, message="the connector's TCP connect to the frozen peer")
        frozen.close()
        t_up = time.monotonic()
        real = open_session(SessionOptions(listen=(endpoint,)))
        pub = real.declare_publisher("gmpcc-test/handshake")

        def delivered():
            pub.put(b"x")
            return arrived

        wait_until(delivered, 20.0, interval_s=0.05, message="data from the peer that replaced it")
        recovery_s = arrived[0] - t_up
        assert recovery_s <= 2.0 + 0.5 + 1.0, f"data flowed {recovery_s:.2f} s after the peer was up"
        pub.undeclare()
        sub.undeclare()
    finally:
        for s in held:
            s.close()
        frozen.close()
        acceptor.join(10.0)
        connector.close()
        if real is not None:
            real.close()
