"""Opening Zenoh sessions: the one shared set of command-line flags and the config they build.

Every gmpcc program (services, launch, monitor, echo, hz, inject, router, benchmarks) calls
`add_zenoh_arguments(parser)` and then `open_session(args)`, so they all speak the same flags:

    --ns NS              key namespace (default gmpcc)
    --mode MODE          peer | client | router
    --connect ENDPOINT   repeatable, e.g. tcp/127.0.0.1:7451
    --listen ENDPOINT    repeatable
    --zenoh-config FILE  a Zenoh JSON5 config (deploy/zenoh/*.json5); the flags above override it
    --lease-ms MS        liveliness lease this process announces (transport/link/tx/lease)
    --certs DIR          TLS only, proving an identity of DIR (`gmpcc certs DIR`), under the
                         access rules of common.security; with no endpoint given, connect to
                         deploy/secure/local.yaml
    --identity NAME      the identity proven with --certs (default: the program's, e.g.
                         observer for monitor/echo/hz, detector for inject, the service's name)

Defaults (measured on these machines, see /work/shared/DESIGN.md): multicast scouting off (it is
unreliable in containers), explicit loopback endpoints. A program given no endpoint at all
connects to every listen endpoint of the local placement (deploy/local.yaml), so `gmpcc monitor`
reaches a `gmpcc launch deploy/local.yaml` with no flags.

Sessions must be closed explicitly: a process that exits with an open session and a callback
subscriber hangs (DESIGN.md). Use `with open_session(args) as session:`.
"""
from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field

# Zenoh closes a TCP link from its receive runtime, and the close blocks in the kernel for up to
# its 10 s SO_LINGER while unsent data sits in a dead link's socket (not configurable in 1.10).
# With the default two receive threads, losing the link to another host blocked both, and this
# process received nothing from any peer, local ones included, until the link came back
# (docs/faults.md, the link cut: the MPCC got no robot state). More receive
# threads keep the other links served; set before the first session starts Zenoh's runtimes,
# and only if the user has not chosen their own.
os.environ.setdefault("ZENOH_RUNTIME", "(rx: (worker_threads: 8))")

import zenoh  # noqa: E402  (after ZENOH_RUNTIME: it is read when Zenoh's runtimes start)

from common import keys
from common import placement as placement_mod
from common.security import OBSERVER, Identity, access_control, tls_settings

MODES = ("peer", "client", "router")


@dataclass(frozen=True)
class SessionOptions:
    """What a session is opened with; built from flags (`from_args`) or by code (tests, launch).

    `lease_ms` is the liveliness lease this session announces: a frozen process is declared gone
    by the others after it (Zenoh's default is 10 s, too slow to notice a stuck service).
    `handshake_timeout_ms` bounds one attempt to open or accept a link
    (transport/unicast/open_timeout and accept_timeout): an attempt begun while the other side
    was frozen or its link down holds that connector until it times out, Zenoh's default of
    10 s; on a LAN a handshake takes milliseconds, so a stuck one is abandoned after 2 s and
    retried.
    """

    mode: str | None = None       # None: the config file's mode, else peer
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    lease_ms: int = 1000
    handshake_timeout_ms: int = 2000
    multicast: bool = False
    extra: dict = field(default_factory=dict)   # further "path/in/config": value pairs
    identity: Identity | None = None   # TLS only, proving this identity (common.security)
    namespace: str = keys.DEFAULT_NAMESPACE     # where a secure session's access rules apply

    @classmethod
    def from_args(cls, args: argparse.Namespace, *, default_connect: bool = True) -> "SessionOptions":
        """Options from parsed `add_zenoh_arguments` flags.

        With `default_connect` and no endpoint and no config file given, connect to the local
        placement's listen endpoints, so tools find a local launch without flags.
        """
        connect = tuple(args.connect or ())
        listen = tuple(args.listen or ())
        config_file = args.zenoh_config
        identity = identity_from_args(args)
        if default_connect and not connect and not listen and not config_file:
            connect = placement_mod.default_endpoints(secure=identity is not None)
        lease_ms = args.lease_ms if args.lease_ms is not None else cls.lease_ms
        return cls(mode=args.mode, connect=connect, listen=listen, config_file=config_file,
                   lease_ms=lease_ms, identity=identity, namespace=args.ns)


def identity_from_args(args: argparse.Namespace, default: str | None = None) -> Identity | None:
    """The identity of `--certs DIR --identity NAME` (NAME defaulting to `default`, else the
    program's), None without --certs."""
    certs = getattr(args, "certs", None)
    if certs is None:
        return None
    name = (getattr(args, "identity", None) or default
            or getattr(args, "default_identity", None) or OBSERVER)
    return Identity(str(certs), name)


def add_zenoh_arguments(parser: argparse.ArgumentParser, identity: str = OBSERVER) -> None:
    """Add the common Zenoh flags (and --ns) to a command's parser; `identity` is the one
    proven with --certs when --identity is not given."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--ns", default=keys.DEFAULT_NAMESPACE,
                   help="key namespace (default %(default)s)")
    g.add_argument("--mode", choices=MODES, default=None, help="session mode (default peer)")
    g.add_argument("--connect", "-e", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7451 (repeatable); default: "
                        "the listen endpoints of deploy/local.yaml")
    g.add_argument("--listen", "-l", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh JSON5 config file (deploy/zenoh/*.json5); flags override it")
    g.add_argument("--lease-ms", type=int, default=None,
                   help="liveliness lease announced by this process, ms (default 1000, or the "
                        "placement's)")
    g.add_argument("--certs", default=None, metavar="DIR",
                   help="TLS only, with the certificates of DIR (gmpcc certs DIR) and the access "
                        "rules of docs/security.md; default endpoints: deploy/secure/local.yaml")
    g.add_argument("--identity", default=None, metavar="NAME",
                   help=f"identity proven with --certs (DIR/NAME.pem; default {identity})")
    parser.set_defaults(default_identity=identity)


CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 2}


def build_config(opts: SessionOptions) -> zenoh.Config:
    """A zenoh.Config from options: the file (if any), then the explicit settings on top."""
    cfg = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    mode = opts.mode or ("peer" if opts.config_file is None else None)
    if mode is not None:
        cfg.insert_json5("mode", json.dumps(mode))
    if opts.config_file is None:
        # multicast scouting is unreliable in containers and would reach beyond loopback
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(opts.multicast))
    if opts.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    if opts.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    elif opts.config_file is None and mode == "peer":
        # a peer listening on nothing still opens a default port on every interface; listen on
        # nothing explicitly so only the endpoints we name are used
        cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("transport/link/tx/lease", json.dumps(int(opts.lease_ms)))
    for path in ("transport/unicast/open_timeout", "transport/unicast/accept_timeout"):
        cfg.insert_json5(path, json.dumps(int(opts.handshake_timeout_ms)))
    for path, value in opts.extra.items():
        cfg.insert_json5(path, json.dumps(value))
    if opts.identity is not None:
        # TLS only, mutual, and the access rules, last: neither the file nor `extra` weakens them
        settings = {**tls_settings(opts.identity),
                    "access_control": access_control(opts.namespace)}
        if not opts.listen:   # not Zenoh's default listener (tcp, on every interface)
            settings["listen/endpoints"] = []
        for path, value in settings.items():
            cfg.insert_json5(path, json.dumps(value))
    return cfg


def effective_mode(opts: SessionOptions) -> str:
    """The mode a session opened with `opts` runs in (the flag, else the file's, else peer)."""
    if opts.mode is not None:
        return opts.mode
    if opts.config_file is not None:
        return json.loads(zenoh.Config.from_file(opts.config_file).get_json("mode") or '"peer"')
    return "peer"


def open_session(opts: SessionOptions | argparse.Namespace) -> zenoh.Session:
    """Open a session (a context manager: `with open_session(...) as s:` closes it)."""
    if isinstance(opts, argparse.Namespace):
        opts = SessionOptions.from_args(opts)
    return zenoh.open(build_config(opts))
