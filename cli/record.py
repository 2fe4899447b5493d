"""`gmpcc record FILE.mcap [--duration S] [--keys K,...]`: record what goes over Zenoh.

Every message under the namespace (or the relative key expressions of --keys, e.g.
peds/detections,diag/**) with its receive time and its payload bytes as received, every
liveliness change, and the Foxglove views (a scene per MPCC plan, timing per service), into one
MCAP file (docs/view.md). Runs until --duration passes or Ctrl-C; the file is finished either
way. Exit code 0, 2 for bad arguments or an unwritable file.
"""
from __future__ import annotations

import argparse
import sys
import time

from cli.signals import stop_on_signals
from common.runtime.session import add_zenoh_arguments


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the MCAP file to write")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: at Ctrl-C)")
    p.add_argument("--keys", default="", metavar="K,...",
                   help="relative key expressions to record (default: everything, with "
                        "liveliness)")
    add_zenoh_arguments(p)


def key_list(text: str) -> list[str]:
    return [k.strip().strip("/") for k in text.split(",") if k.strip()]


def run(args: argparse.Namespace) -> int:
    from common.runtime.client import Client
    from record.loop import RecordLoop
    from record.mcap_log import McapSink

    if args.duration is not None and not args.duration > 0:
        print("gmpcc record: --duration must be positive", file=sys.stderr)
        return 2
    wanted = key_list(args.keys)
    try:
        sink = McapSink(args.file, args.ns)
    except OSError as exc:
        print(f"gmpcc record: cannot write {args.file}: {exc.strerror}", file=sys.stderr)
        return 2
    stop, _restore = stop_on_signals()
    start = time.monotonic()
    with Client(args, args.ns) as client:
        loop = RecordLoop(client, [sink], wanted or None,
                          liveliness=not wanted or any(k.startswith("alive") for k in wanted))
        print(f"gmpcc record: recording {args.ns}/{','.join(wanted) or '**'} into {args.file}",
              file=sys.stderr, flush=True)
        try:
            loop.run(args.duration, stop)
        finally:
            sink.close()
    print(f"gmpcc record: {sink.messages} messages on {len(loop.counts)} keys in "
          f"{time.monotonic() - start:.1f} s, {loop.scene.scenes} scenes -> {args.file}",
          file=sys.stderr)
    return 0
