"""Placements: which service runs on which host, at what rate, with which config, on which
endpoints. A placement is a YAML file in deploy/ (local.yaml, robot.yaml, laptop.yaml), loaded
into typed dataclasses by `common.config` (a bad file is refused naming the field).

    namespace: gmpcc            # key namespace of every service
    mode: peer                  # Zenoh session mode of the services
    lease_ms: 1000              # liveliness lease each service announces (ms)
    zenoh_config: null          # optional Zenoh JSON5 file (relative to this file)
    world: null                 # optional WorldConfig YAML handed to every build_node
    connect: []                 # endpoints on other machines every service connects to
    services:
      robot_bridge:
        host: local             # `gmpcc launch FILE --host local` starts it
        rate_hz: 50             # tick rate (default: the node's own)
        listen: [tcp/127.0.0.1:7451]
        config: null            # service config YAML (relative to this file)
        options: {}             # keyword overrides passed to build_node
        module: null            # factory "package.module:function" (default: the registry's)

Every service connects to the listen endpoints of the services listed before it in the file
plus `connect`, so peers on loopback form a full mesh with no router, each pair linked by one
side's dial (`connect_for`). Of two placements that link up (robot and laptop), only one lists
the other's endpoints in `connect`: deploy/robot.yaml does, deploy/laptop.yaml does not. No
zenoh here: launch and the tools read placements without opening a session.
"""
from __future__ import annotations

import re
import socket
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from common import registry
from common.config import ConfigError, bounded, choice, load_yaml

# deploy/ sits next to the packages in the source tree (the package is installed editable)
DEPLOY_DIR = Path(__file__).resolve().parent.parent / "deploy"
LOCAL_PLACEMENT = DEPLOY_DIR / "local.yaml"
SECURE_LOCAL_PLACEMENT = DEPLOY_DIR / "secure" / "local.yaml"   # TLS only (docs/security.md)

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")


def _check_endpoints(path: str, endpoints: list[str]) -> None:
    for i, ep in enumerate(endpoints):
        if not _ENDPOINT.match(ep):
            raise ConfigError(f"{path}[{i}]", f"{ep!r} is not an endpoint like tcp/127.0.0.1:7451")


@dataclass(frozen=True)
class ServicePlacement:
    """One service of a placement (see the module docstring for the fields)."""

    host: str = "local"
    rate_hz: float | None = bounded(None, 0.1, 1000.0)
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    config: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    module: str | None = None
    lease_ms: int | None = bounded(None, 100, 600_000)

    def validate(self, prefix: str) -> None:
        _check_endpoints(f"{prefix}.listen", self.listen)
        _check_endpoints(f"{prefix}.connect", self.connect)
        if self.module is not None and ":" not in self.module:
            raise ConfigError(f"{prefix}.module", "expected 'package.module:function'")


@dataclass(frozen=True)
class Placement:
    """A deployment: services by name, and the settings they share."""

    namespace: str = "gmpcc"
    mode: str = choice("peer", ("peer", "client", "router"))
    lease_ms: int = bounded(1000, 100, 600_000)
    zenoh_config: str | None = None
    world: str | None = None
    connect: list[str] = field(default_factory=list)
    services: dict[str, ServicePlacement] = field(default_factory=dict)
    source: str = ""   # the file it came from (set by `load_placement`, not written in YAML)

    def validate(self, prefix: str) -> None:
        _check_endpoints("connect", self.connect)
        if not self.services:
            raise ConfigError("services", "no services placed")
        for name, svc in self.services.items():
            if svc.module is None and name not in registry.SERVICES:
                raise ConfigError(f"services.{name}", "unknown service (known: "
                                  f"{', '.join(registry.SERVICES)}); or give a module")
        if not re.fullmatch(r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*", self.namespace):
            raise ConfigError("namespace", f"{self.namespace!r} is not a key-expression prefix")

    # --- derived views ------------------------------------------------------------------------
    def hosts(self) -> list[str]:
        return sorted({svc.host for svc in self.services.values()})

    def on_host(self, host: str) -> dict[str, ServicePlacement]:
        return {name: svc for name, svc in self.services.items() if svc.host == host}

    def listen_endpoints(self) -> tuple[str, ...]:
        """Every listen endpoint of the placement (what a tool connects to), plus `connect`."""
        eps = [ep for svc in self.services.values() for ep in svc.listen] + list(self.connect)
        return tuple(dict.fromkeys(eps))

    def connect_for(self, name: str) -> tuple[str, ...]:
        """Endpoints service `name` connects to: the first listen endpoint of every service
        listed before it in the file, and `connect`. Each pair of services is dialled from one
        side only: with both sides dialling, a process frozen past its lease (SIGSTOP, a stalled
        host) could take the other's new link into its stale session, and data stopped flowing
        one way between the two with the link up (Zenoh issue #2806; docs/faults.md)."""
        own = set(self.services[name].listen)
        before = list(self.services)[:list(self.services).index(name)]
        eps = [self.services[other].listen[0] for other in before if self.services[other].listen]
        eps += list(self.connect) + list(self.services[name].connect)
        return tuple(ep for ep in dict.fromkeys(eps) if ep not in own)

    def is_secure(self) -> bool:
        """True if every endpoint is TLS (a secure placement: run it with --certs)."""
        eps = self.listen_endpoints() + tuple(ep for s in self.services.values() for ep in s.connect)
        return bool(eps) and all(ep.startswith("tls/") for ep in eps)

    def check_certs(self, certs: str | None) -> None:
        """Refuse a secure placement without certificates and a plain one with them."""
        if self.is_secure() and certs is None:
            raise ConfigError("--certs", "this placement's endpoints are tls/: pass --certs DIR "
                                         "(make one with gmpcc certs DIR)", self.source)
        plain = [ep for ep in self.listen_endpoints() if not ep.startswith("tls/")]
        if certs is not None and plain:
            raise ConfigError("--certs", f"a secure session speaks TLS only, and {plain[0]} is "
                                         "not tls/: use a placement of deploy/secure/", self.source)

    def lease_for(self, name: str) -> int:
        return self.services[name].lease_ms or self.lease_ms

    def resolve(self, relative: str | None) -> str | None:
        """A path named in the file, relative to the file's folder."""
        if relative is None:
            return None
        p = Path(relative)
        if not p.is_absolute() and self.source:
            p = (Path(self.source).parent / p).resolve()
        return str(p)

    def pick_host(self, host: str | None) -> str:
        """The host to launch: the one asked, the only one, or the one named like this machine."""
        hosts = self.hosts()
        if host is not None:
            if host not in hosts:
                raise ConfigError("services.*.host", f"no service on host {host!r} "
                                  f"(hosts: {', '.join(hosts)})", self.source)
            return host
        if len(hosts) == 1:
            return hosts[0]
        me = socket.gethostname()
        if me in hosts:
            return me
        raise ConfigError("services.*.host", f"several hosts ({', '.join(hosts)}) and none is "
                          f"this machine ({me}): pass --host", self.source)


def load_placement(path: str | Path) -> Placement:
    """Load and validate a placement file (ConfigError names the bad field and the file)."""
    placement = load_yaml(Placement, path)
    placement = replace(placement, source=str(Path(path)))
    for name, svc in placement.services.items():
        if svc.config is not None and not Path(placement.resolve(svc.config)).is_file():
            raise ConfigError(f"services.{name}.config", f"no such file {svc.config!r}",
                              str(path))
    return placement


def default_endpoints(secure: bool = False) -> tuple[str, ...]:
    """Where tools connect by default: the listen endpoints of deploy/local.yaml (of
    deploy/secure/local.yaml for a secure session)."""
    path = SECURE_LOCAL_PLACEMENT if secure else LOCAL_PLACEMENT
    if not path.is_file():
        return ()
    return load_placement(path).listen_endpoints()
