"""A plain Zenoh client for tools and tests: open a session, publish encoded messages, receive
decoded ones, on keys relative to a namespace. Keeps zenoh inside common/runtime/.

    with Client(SessionOptions(connect=("tcp/127.0.0.1:7451",)), "gmpcc") as c:
        publish = c.publisher(keys.PEDS_DETECTIONS)
        publish(PedestrianDetections(...))
        inbox = c.subscribe(keys.ROBOT_STATE)
        for msg in inbox.take(timeout_s=1.0): ...

Receiving goes through `Tap` (the callback stores bytes; decoding happens in the caller's
thread), publishing through one declared publisher per key.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any, Callable

import zenoh

from common import codec, keys
from common.runtime.links import link_status
from common.runtime.session import SessionOptions, open_session
from common.config import ConfigError
from common.security import may_put, writers
from common.runtime.tap import LivelinessWatch, Tap


class Inbox:
    """Messages arriving on one key, decoded with the key's type (or `msg_type`).

    `take(timeout_s)` returns the valid messages since the last call (waiting up to timeout_s
    for the first arrival); refused payloads are counted in `rejected` with the last reason.
    """

    def __init__(self, tap: Tap, msg_type: type | None):
        self._tap = tap
        self.msg_type = msg_type
        self.received = 0
        self.rejected = 0
        self.last_error = ""

    def take(self, timeout_s: float = 0.0) -> list:
        out = []
        for _key, payload, _t in self._tap.take(timeout_s):
            try:
                out.append(codec.decode(payload, expected=self.msg_type))
                self.received += 1
            except codec.DecodeError as exc:
                self.rejected += 1
                self.last_error = str(exc)
        return out

    def close(self) -> None:
        self._tap.close()


class Client:
    """An open session bound to a namespace; a context manager that closes everything."""

    def __init__(self, opts: SessionOptions | argparse.Namespace,
                 namespace: str = keys.DEFAULT_NAMESPACE, *, check_rules: bool = True):
        self.namespace = namespace
        if isinstance(opts, argparse.Namespace):
            opts = SessionOptions.from_args(opts)
        if opts.identity is not None:
            opts = dataclasses.replace(opts, namespace=namespace)   # the rules' namespace
        # a put the access rules drop is dropped silently where it arrives: refuse it here
        self.identity = opts.identity.name if opts.identity is not None and check_rules else None
        self._session = open_session(opts)
        self._connect = opts.connect
        self._publishers: dict[str, Any] = {}
        self._inboxes: list[Inbox] = []
        self._watches: list[LivelinessWatch] = []
        self._taps: list[Tap] = []
        self._queries: list = []

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _publisher(self, relative_key: str):
        pub = self._publishers.get(relative_key)
        if pub is None:
            if self.identity is not None and not may_put(self.identity, relative_key):
                raise ConfigError("--identity", f"{self.identity} may not put "
                                  f"{keys.key(self.namespace, relative_key)} (may: "
                                  f"{', '.join(writers(relative_key)) or 'nobody'})")
            pub = self._session.declare_publisher(keys.key(self.namespace, relative_key))
            self._publishers[relative_key] = pub
        return pub

    def publisher(self, relative_key: str) -> Callable[[Any], None]:
        """A function that encodes a message and publishes it on the key."""
        pub = self._publisher(relative_key)
        return lambda msg: pub.put(codec.encode(msg))

    def put_raw(self, relative_key: str, payload: bytes) -> None:
        """Publish raw bytes (tests of malformed input)."""
        self._publisher(relative_key).put(payload)

    def subscribe(self, relative_key: str, msg_type: type | None = None) -> Inbox:
        """An inbox of the key's messages, decoded as `msg_type` (default: the key's type)."""
        tap = Tap(self._session, keys.key(self.namespace, relative_key))
        inbox = Inbox(tap, msg_type or keys.type_for(relative_key))
        self._inboxes.append(inbox)
        return inbox

    def tap(self, relative_key_expr: str) -> Tap:
        """Raw (key, payload, receive time) samples of a key, for callers that need arrival
        times (latency measurements) or decode only some messages."""
        tap = Tap(self._session, keys.key(self.namespace, relative_key_expr))
        self._taps.append(tap)
        return tap

    def liveliness(self, relative_key_expr: str = f"{keys.ALIVE_PREFIX}/**") -> LivelinessWatch:
        """Liveliness tokens appearing and disappearing under the key expression."""
        watch = LivelinessWatch(self._session, keys.key(self.namespace, relative_key_expr))
        self._watches.append(watch)
        return watch

    def queries(self, node, name: str) -> "Queries":
        """The asks and serves of `node` on this session as service `name` (a controller driven
        from a test or a tool; common/runtime/queries.py), undeclared with the client."""
        from common.runtime.queries import Queries

        q = Queries(node, self.namespace, name)
        q.declare(self._session)
        self._queries.append(q)
        return q

    def links(self) -> dict[str, str | None]:
        """{connect endpoint: the identity proven there ('' without TLS), None: no link}."""
        return link_status(self._session, self._connect)

    def wait_linked(self, timeout_s: float) -> bool:
        """Wait until every connect endpoint has a link; False if one has none by the deadline."""
        deadline = time.monotonic() + timeout_s
        while any(who is None for who in self.links().values()):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        return True

    def close(self) -> None:
        if self._session is None:
            return
        for q in self._queries:
            q.undeclare()
        self._queries.clear()
        for w in [*self._watches, *self._taps]:
            try:
                w.close()
            except Exception:  # noqa: BLE001 - closing must go on (session already gone)
                pass
        self._watches.clear()
        self._taps.clear()
        for inbox in self._inboxes:
            try:
                inbox.close()
            except zenoh.ZError:
                pass
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._inboxes.clear()
        self._publishers.clear()
        self._session.close()
        self._session = None


class RoleClient:
    """A Client per identity for a process that plays several roles of a secure deployment (the
    world of a demo or test: the detector's detections, and the reference path that a mission's
    bridge leaves to it): `publisher(key)` goes through the first identity the access rules let
    put on the key, everything else through the first identity. The interface of `Client`."""

    def __init__(self, opts: SessionOptions, namespace: str, identities: tuple[str, ...]):
        self.namespace = namespace
        self._clients: dict[str, Client] = {}
        try:
            for i, name in enumerate(identities):
                # only the first listens: the services connect to that endpoint
                one = dataclasses.replace(opts, identity=dataclasses.replace(opts.identity,
                                                                             name=name),
                                          listen=opts.listen if i == 0 else ())
                self._clients[name] = Client(one, namespace)
        except BaseException:
            self.close()
            raise
        self._main = next(iter(self._clients.values()))

    def __enter__(self) -> "RoleClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _writer(self, relative_key: str) -> Client:
        for name, client in self._clients.items():
            if may_put(name, relative_key):
                return client
        return self._main

    def publisher(self, relative_key: str) -> Callable[[Any], None]:
        return self._writer(relative_key).publisher(relative_key)

    def put_raw(self, relative_key: str, payload: bytes) -> None:
        self._writer(relative_key).put_raw(relative_key, payload)

    def subscribe(self, relative_key: str, msg_type: type | None = None) -> Inbox:
        return self._main.subscribe(relative_key, msg_type)

    def tap(self, relative_key_expr: str) -> Tap:
        return self._main.tap(relative_key_expr)

    def liveliness(self, relative_key_expr: str = f"{keys.ALIVE_PREFIX}/**") -> LivelinessWatch:
        return self._main.liveliness(relative_key_expr)

    def close(self) -> None:
        for client in self._clients.values():
            client.close()


def harness_client(opts: SessionOptions, namespace: str,
                   identities: tuple[str, ...]) -> Client | RoleClient:
    """The session(s) of a harness that publishes as `identities`: one plain Client for a plain
    session, a RoleClient for a secure one."""
    if opts.identity is None:
        return Client(opts, namespace)
    return RoleClient(opts, namespace, identities)
