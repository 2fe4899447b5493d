"""`gmpcc view [--port 8765]`: a Foxglove WebSocket server beside a running launch.

Listens to everything under --ns (as `gmpcc record` does) and serves the live scene (/scene: road,
robot, pedestrians and their predictions, guidance candidates with the selected one highlighted,
the MPCC plan) and timing per service (/timing/<service>) to Foxglove (docs/view.md). Needs the
`view` extra (foxglove-sdk). Runs until --duration passes or Ctrl-C; exit code 0, 2 without
the SDK or for a port in use.
"""
from __future__ import annotations

import argparse
import sys

from cli.signals import stop_on_signals
from common.runtime.session import add_zenoh_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=8765,
                   help="WebSocket port (0: a free one; default %(default)s)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default %(default)s; 0.0.0.0 for another host)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: at Ctrl-C)")
    add_zenoh_arguments(p)


def run(args: argparse.Namespace) -> int:
    from record.live import FoxgloveSink
    from record.loop import RecordLoop

    try:
        sink = FoxgloveSink(args.port, args.host)
    except Exception as exc:  # noqa: BLE001 - the SDK missing, or its server refusing the port
        print(f"gmpcc view: {exc}", file=sys.stderr)
        return 2
    from common.runtime.client import Client

    stop, _restore = stop_on_signals()
    try:
        with Client(args, args.ns) as client:
            loop = RecordLoop(client, [sink], liveliness=False)
            print(f"gmpcc view: serving {args.ns} on ws://{args.host}:{sink.port} "
                  "(open it in Foxglove: docs/view.md)", file=sys.stderr, flush=True)
            loop.run(args.duration, stop)
    finally:
        sink.close()
    print(f"gmpcc view: {sink.messages} messages served", file=sys.stderr)
    return 0
