"""Requests and answers of a Node through Zenoh queries (the runner's `Ask` and `Serve` specs,
common/runtime/node.py): used by the T-MPC controller and its planner workers (docs/tmpc.md).

- `Serve`: the node answers requests on `<ns>/<key>` (a queryable; `{name}` in the key is the
  service's name), each answer on that key too (the access rules let a server answer only
  there, so the key names the server). The Zenoh callback only queues the query; a thread of
  its own takes the newest request waiting (older ones are dropped unanswered and counted as
  `superseded`: a server that fell behind answers the current request, not a backlog), decodes
  the request (its type checked: a malformed one is dropped without an answer, counted and
  logged once per reason), calls `node.serve(name, request)` and sends its answer (None: no
  answer).
- `Ask`: the node sends one request to every queryable on `<ns>/<key>` (a key expression such as
  'tmpc/solve/*') with a deadline; `ctx.ask(name, msg, timeout_s)` returns an `Asking` at once
  and `Asking.wait(timeout_s)` collects the answers that came: it returns as soon as every
  answerer has answered (Zenoh finalises the query then), else at the deadline. An answer after
  the deadline, or after `wait` returned, is dropped (Zenoh drops replies to a timed-out query;
  `Asking` drops the ones that still come in). Malformed answers: dropped, counted, logged once.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

import zenoh

from common import codec, keys

log = logging.getLogger("gmpcc.runtime")


class _Once:
    """Counts malformed messages and logs each distinct reason once (at most 64)."""

    def __init__(self, what: str):
        self.what = what
        self.count = 0
        self.last_error = ""
        self._seen: set = set()

    def reject(self, reason: str) -> None:
        self.count += 1
        self.last_error = reason
        if reason not in self._seen and len(self._seen) < 64:
            self._seen.add(reason)
            log.warning("%s: dropped a malformed message: %s", self.what, reason)


class Asking:
    """One request in flight: the valid answers so far, until `wait` returns."""

    def __init__(self, reply_type: type, rejects: _Once):
        self._type = reply_type
        self._rejects = rejects
        self._lock = threading.Lock()
        self._answers: list = []
        self._closed = False
        self.done = threading.Event()    # every answerer answered, or the deadline passed
        self.late = 0                    # answers that came after `wait` returned

    def _on_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is None:    # an error reply: Zenoh's "Timeout" at the deadline
            return
        payload = reply.ok.payload.to_bytes()
        with self._lock:
            if self._closed:
                self.late += 1
                return
        try:
            msg = codec.decode(payload, expected=self._type)
        except codec.DecodeError as exc:
            self._rejects.reject(str(exc))
            return
        with self._lock:
            if self._closed:
                self.late += 1
            else:
                self._answers.append((msg, time.monotonic(), str(reply.ok.key_expr)))

    def _on_final(self) -> None:
        self.done.set()

    def wait(self, timeout_s: float) -> list:
        """The valid answers [(message, monotonic arrival time, the key it came on)], waiting at
        most `timeout_s` [s] for the rest; later ones are dropped."""
        self.done.wait(max(0.0, timeout_s))
        with self._lock:
            self._closed = True
            return list(self._answers)


class Queries:
    """The asks and serves of one node under a namespace (the Zenoh runner holds one)."""

    def __init__(self, node: Any, namespace: str, name: str):
        self.node = node
        self.namespace = namespace
        self.name = name
        self.asks = {s.name: s for s in getattr(node, "asks", ())}
        self.serves = {s.name: s for s in getattr(node, "serves", ())}
        self._session: zenoh.Session | None = None
        self._ask_rejects = {n: _Once(f"{name}: answer to {n}") for n in self.asks}
        self._serve_rejects = {n: _Once(f"{name}: request on {n}") for n in self.serves}
        self.sent = {n: 0 for n in self.asks}
        self.served = {n: 0 for n in self.serves}
        self.superseded = {n: 0 for n in self.serves}   # requests dropped for a newer one
        self._queryables: list = []
        self._queue: queue.Queue = queue.Queue(maxsize=64)
        self._thread: threading.Thread | None = None
        if self.serves and hasattr(node, "service_name"):
            node.service_name = name    # a server names itself in its answers

    def key_of(self, spec) -> str:
        return keys.key(self.namespace, spec.key.format(name=self.name))

    # --- setup / teardown
    def declare(self, session: zenoh.Session) -> None:
        self._session = session
        for spec in self.serves.values():
            self._queryables.append(session.declare_queryable(
                self.key_of(spec), zenoh.handlers.Callback(
                    lambda q, s=spec: self._enqueue(s, q))))
        if self.serves:
            self._thread = threading.Thread(target=self._serve_loop, name=f"{self.name}-serve",
                                            daemon=True)
            self._thread.start()

    def undeclare(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=30.0)
            self._thread = None
        for q in self._queryables:
            try:
                q.undeclare()
            except zenoh.ZError:
                pass
        self._queryables.clear()
        self._session = None

    # --- serving
    def _enqueue(self, spec, query: zenoh.Query) -> None:
        # the Zenoh thread only queues: the answer is computed in the serve thread
        try:
            self._queue.put_nowait((spec, query, query.payload.to_bytes() if query.payload else b""))
        except queue.Full:
            self._serve_rejects[spec.name].reject("request queue full")
            query.drop()

    def _serve_loop(self) -> None:
        while True:
            items = [self._queue.get()]
            while True:                 # what else is waiting: only the newest is served
                try:
                    items.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            if None in items:
                for item in items:
                    if item is not None:
                        item[1].drop()
                return
            newest = {spec.name: (spec, query, payload) for spec, query, payload in items}
            for spec, query, _payload in items:
                if newest[spec.name][1] is not query:
                    # a request that waited while a newer one came: its asker has moved on
                    self.superseded[spec.name] += 1
                    query.drop()
            for spec, query, payload in newest.values():
                try:
                    self._serve_one(spec, query, payload)
                finally:
                    query.drop()   # finalises the query for the asker (no more answers from here)

    def _serve_one(self, spec, query, payload: bytes) -> None:
        try:
            request = codec.decode(payload, expected=spec.request_type)
        except codec.DecodeError as exc:
            self._serve_rejects[spec.name].reject(str(exc))
            return
        try:
            answer = self.node.serve(spec.name, request)
        except Exception:  # noqa: BLE001 - a node bug must not end the serve thread
            log.exception("%s: serving %s failed", self.name, spec.name)
            return
        if answer is None:
            return
        if type(answer) is not spec.reply_type:
            log.error("%s: %s answers with %s, got %s", self.name, spec.name,
                      spec.reply_type.__name__, type(answer).__name__)
            return
        try:
            # on its own key, not the query's: the asker then knows which server answered
            query.reply(self.key_of(spec), codec.encode(answer))
            self.served[spec.name] += 1
        except zenoh.ZError as exc:
            log.warning("%s: answer on %s not sent: %s", self.name, spec.name, exc)

    # --- asking
    def ask(self, name: str, msg: Any, timeout_s: float) -> Asking:
        """Send `msg` to every answerer of ask `name`; the answers within `timeout_s` [s]."""
        spec = self.asks[name]
        if type(msg) is not spec.request_type:
            raise TypeError(f"{name} asks with {spec.request_type.__name__}, got {type(msg).__name__}")
        asking = Asking(spec.reply_type, self._ask_rejects[name])
        if self._session is None:
            asking.done.set()
            return asking
        self._session.get(self.key_of(spec), zenoh.handlers.Callback(asking._on_reply, asking._on_final),
                          payload=codec.encode(msg), timeout=max(1e-3, float(timeout_s)),
                          target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
        self.sent[name] += 1
        return asking

    def diagnostics(self) -> dict:
        out = {}
        for n in self.asks:
            out[f"ask_{n}"] = {"sent": self.sent[n], "rejected": self._ask_rejects[n].count,
                               "last_error": self._ask_rejects[n].last_error}
        for n in self.serves:
            out[f"serve_{n}"] = {"answered": self.served[n], "superseded": self.superseded[n],
                                 "rejected": self._serve_rejects[n].count,
                                 "last_error": self._serve_rejects[n].last_error}
        return out
