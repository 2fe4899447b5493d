"""Which of a session's connect endpoints have a link, and why one does not.

Zenoh keeps retrying a peer's connect endpoint for ever, and a TLS handshake that fails (a
certificate of another CA, expired, not naming the address) is only a warning in Zenoh's own log
(zenoh issue #2720): `zenoh.open` succeeds and the link silently never comes up. So:

- `link_status(session, endpoints)`: {endpoint: the identity proven at its other end ('' without
  TLS), or None: no link}; services publish it in their diagnostics (extra["links"]) and
  `gmpcc monitor` shows it;
- `LinkWatch`: a service's log says when a connect endpoint has stayed without a link for
  `grace_s`, with the reason a TLS handshake of our own finds (`common.certs.probe_tls`), and
  when it comes up again.
"""
from __future__ import annotations

import logging
import threading
import time

import zenoh

from common.security import Identity

log = logging.getLogger("gmpcc.links")


def _bare(endpoint: str) -> str:
    """An endpoint without its metadata and config parts (`tls/1.2.3.4:5?x=y#iface=eth0`)."""
    return endpoint.split("#", 1)[0].split("?", 1)[0]


def link_status(session: zenoh.Session, endpoints) -> dict[str, str | None]:
    """For each endpoint this session connects to: the identity of the link opened to it ('' if
    the link has none: plain TCP), None if there is no link to it."""
    up: dict[str, str] = {}
    for link in session.info.links():
        up.setdefault(_bare(str(link.dst)), link.auth_identifier or "")
    return {ep: up.get(_bare(ep)) for ep in endpoints}


def probe_reason(endpoint: str, identity: Identity | None, timeout_s: float = 1.0) -> str:
    """Why a link to `endpoint` may not come up, as a TLS handshake with `identity` finds it."""
    if identity is None or not endpoint.startswith("tls/"):
        return "no link (the host down, or nothing listening there)"
    from common.certs import probe_tls   # cryptography only for secure sessions

    return probe_tls(_bare(endpoint), identity.certs_dir, identity.name, timeout_s)


class LinkWatch:
    """Logs a connect endpoint without a link for `grace_s` (once, with a probe's reason, from a
    background thread so the caller never waits on the network) and its link coming back."""

    def __init__(self, name: str, endpoints, identity: Identity | None, grace_s: float = 5.0):
        self.name = name
        self.endpoints = tuple(endpoints)
        self.identity = identity
        self.grace_s = grace_s
        self._down_since: dict[str, float] = {}
        self._warned: set[str] = set()

    def update(self, status: dict[str, str | None], now_s: float | None = None) -> None:
        now_s = time.monotonic() if now_s is None else now_s
        for ep, who in status.items():
            if who is not None:
                if ep in self._warned:
                    log.warning("%s: link to %s up again (%s)", self.name, ep, who or "no TLS")
                self._warned.discard(ep)
                self._down_since.pop(ep, None)
                continue
            since = self._down_since.setdefault(ep, now_s)
            if now_s - since >= self.grace_s and ep not in self._warned:
                self._warned.add(ep)
                threading.Thread(target=self._warn, args=(ep, now_s - since), daemon=True).start()

    def _warn(self, endpoint: str, down_s: float) -> None:
        reason = probe_reason(endpoint, self.identity)
        log.error("%s: NOT LINKED to %s for %.0f s: %s (Zenoh keeps retrying)", self.name,
                  endpoint, down_s, reason)
