"""`gmpcc router`: a Zenoh router (a Python session in router mode: there is no zenohd on PyPI).

Not needed for deploy/local.yaml (peers on loopback reach each other directly); useful when
services or tools run in client mode (deploy/zenoh/client.json5), or to join networks.
Default listen endpoint tcp/127.0.0.1:7447 (loopback only; pass --listen to open it wider).
"""
from __future__ import annotations

import argparse
import sys

from cli.signals import stop_on_signals
from common.runtime.session import SessionOptions, add_zenoh_arguments, open_session

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(p)


def run(args: argparse.Namespace) -> int:
    stop, _restore = stop_on_signals()
    listen = tuple(args.listen or ()) or (() if args.zenoh_config else (DEFAULT_ROUTER_ENDPOINT,))
    opts = SessionOptions(mode="router", connect=tuple(args.connect or ()), listen=listen,
                          config_file=args.zenoh_config,
                          # a router is not a service: nobody watches its liveliness
                          lease_ms=args.lease_ms or 10_000)
    with open_session(opts) as session:
        print(f"router {session.zid()} listening on {', '.join(listen) or '(config file)'}",
              flush=True)
        while not stop.wait(1.0):
            pass
    print("router stopped", file=sys.stderr)
    return 0
