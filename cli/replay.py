"""`gmpcc replay FILE.mcap [--speed X] [--only KEY,...]`: republish a recording.

The recorded messages (every key, or the relative keys of --only, e.g.
peds/detections,mission/goal to drive a fresh launch with a real run's pedestrians and path)
go out under --ns with their recorded timing (faster or slower with --speed), their stamps moved
to now (record/replay.py). Plain placements only: on a secure one the access rules let no
single identity put every key (docs/view.md). Exit code 0; 2 for a file that is not a readable
gmpcc recording (the reason is printed) or bad arguments.
"""
from __future__ import annotations

import argparse
import sys

from cli.record import key_list
from cli.signals import stop_on_signals
from common.runtime.session import add_zenoh_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a recording (gmpcc record, gmpcc demo --record)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="replay X times as fast (default %(default)s)")
    p.add_argument("--only", default="", metavar="KEY,...",
                   help="replay only these relative keys (default: every recorded key)")
    add_zenoh_arguments(p)


def run(args: argparse.Namespace) -> int:
    from record.mcap_log import RecordingError, read_recording
    from record.replay import Replay

    if args.certs:
        print("gmpcc replay: plain placements only (no identity may put every key)",
              file=sys.stderr)
        return 2
    try:
        replay = Replay(read_recording(args.file), key_list(args.only) or None, args.speed)
    except (RecordingError, ValueError) as exc:
        print(f"gmpcc replay: {exc}", file=sys.stderr)
        return 2
    from common.runtime.client import Client

    stop, _restore = stop_on_signals()
    with Client(args, args.ns) as client:
        # what goes out before a link is up reaches nobody
        if not client.wait_linked(10.0):
            print("gmpcc replay: no link to " + ", ".join(
                ep for ep, who in client.links().items() if who is None), file=sys.stderr)
            return 2
        publishers: dict = {}

        def publish(rel, msg):
            if rel not in publishers:
                publishers[rel] = client.publisher(rel)
            publishers[rel](msg)
        print(f"gmpcc replay: {len(replay.items)} messages over {replay.duration_s:.1f} s "
              f"into {args.ns}", file=sys.stderr, flush=True)
        sent = replay.run(publish, stop)
    print(f"gmpcc replay: {sent} messages sent", file=sys.stderr)
    return 0
