"""`gmpcc service NAME`: run one service in this process until Ctrl-C / SIGTERM.

NAME is a registered service (robot_bridge, predictor, guidance, mpcc) or a factory
"package.module:function". Its rate, config, options and endpoints come from a placement
(`--placement`, default deploy/local.yaml when NAME is placed there and no endpoint flag is
given); flags override the placement.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import sys

from common import keys, registry
from common.config import ConfigError, WorldConfig, load_yaml, parse_pairs
from common.placement import LOCAL_PLACEMENT, Placement, load_placement
from common.runtime.session import (CONNECT_RETRY, SessionOptions, add_zenoh_arguments,
                                    identity_from_args)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help="service name (robot_bridge, predictor, guidance, mpcc) or "
                                "'package.module:function'")
    p.add_argument("--placement", default=None, metavar="FILE",
                   help="placement to take rate, config, options and endpoints from "
                        "(default deploy/local.yaml if NAME is placed there)")
    p.add_argument("--config", default=None, metavar="FILE", help="service config YAML")
    p.add_argument("--world", default=None, metavar="FILE", help="WorldConfig YAML")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="tick rate, Hz")
    p.add_argument("--name", dest="service_name", default=None,
                   help="service name on the wire (diag/<name>, alive/<name>); default NAME "
                        "or the node's own")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="keyword override passed to build_node (VALUE read as YAML); repeatable")
    p.add_argument("--log-level", default="INFO")
    p.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)  # by launch
    add_zenoh_arguments(p)


def resolve(args: argparse.Namespace) -> dict:
    """Everything needed to build and run the service: factory, kwargs, session options, ..."""
    placement: Placement | None = None
    explicit_endpoints = bool(args.connect or args.listen or args.zenoh_config)
    if args.placement is not None:
        placement = load_placement(args.placement)
        if args.name not in placement.services:
            raise ConfigError("services", f"{args.name!r} is not placed in {args.placement}")
    elif not explicit_endpoints and LOCAL_PLACEMENT.is_file():
        local = load_placement(LOCAL_PLACEMENT)
        if args.name in local.services:
            placement = local
    svc = placement.services[args.name] if placement is not None else None
    spec = (svc.module if svc is not None and svc.module else args.name)
    kwargs = dict(svc.options) if svc is not None else {}
    kwargs.update(parse_pairs(args.overrides, "--set", yaml_values=True))
    config_path = args.config or (placement.resolve(svc.config) if svc is not None else None)
    world_path = args.world or (placement.resolve(placement.world) if placement else None)
    world = load_yaml(WorldConfig, world_path) if world_path else None
    namespace = args.ns
    if placement is not None and args.ns == keys.DEFAULT_NAMESPACE:
        namespace = placement.namespace
    name = args.service_name or (args.name if ":" not in args.name else None)
    # a service proves its own name (robot_bridge.pem) unless told otherwise
    identity = identity_from_args(args, default=name)
    if placement is not None:
        placement.check_certs(args.certs)
        zenoh_file = args.zenoh_config or placement.resolve(placement.zenoh_config)
        opts = SessionOptions(
            mode=args.mode or placement.mode,
            connect=tuple(args.connect or placement.connect_for(args.name)),
            listen=tuple(args.listen or svc.listen),
            config_file=zenoh_file,
            lease_ms=args.lease_ms or placement.lease_for(args.name),
            identity=identity, namespace=namespace,
            # a placement's services dial one way (Placement.connect_for), so one started
            # before the one it dials links when its retry comes round: every 0.25-0.5 s, as
            # deploy/zenoh/split-peer.json5 (Zenoh's default grows to 4 s)
            extra={} if zenoh_file else {"connect/retry": CONNECT_RETRY})
    else:
        opts = dataclasses.replace(SessionOptions.from_args(args), identity=identity)
    if identity is not None:
        identity.check()   # before the node is built: a bad certificate fails at once, named
    rate_hz = args.rate or (svc.rate_hz if svc is not None else None)
    return {"spec": spec, "config_path": config_path, "world": world, "kwargs": kwargs,
            "opts": opts, "namespace": namespace, "rate_hz": rate_hz, "name": name}


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    try:
        r = resolve(args)
        build_node = registry.factory(r["spec"])
        node = build_node(config_path=r["config_path"], world=r["world"], **r["kwargs"])
    except (ConfigError, KeyError, ImportError) as exc:
        print(f"gmpcc service: {exc}", file=sys.stderr)
        return 2
    if r["rate_hz"]:
        node.rate_hz = float(r["rate_hz"])  # one rate: the node and the runner agree
    from common.runtime.zenoh_runner import run_service  # zenoh only once the node is built
    return run_service(node, r["opts"], r["namespace"], rate_hz=r["rate_hz"], name=r["name"],
                       parent_pid=args.parent_pid)
