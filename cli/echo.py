"""`gmpcc echo KEY`: decode and print the messages published on a key.

KEY is a full key expression (gmpcc/peds/predictions, wildcards allowed: gmpcc/diag/**) or one
relative to --ns (peds/predictions). Each message is decoded with the type its key carries
(common.keys) and validated like a service would; a message that fails is reported on stderr
with the reason. With --json: one JSON object per line, the message's fields by name
(codec.to_plain) plus "key".
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from cli.signals import stop_on_signals
from common import codec, keys
from common.runtime.session import add_zenoh_arguments, open_session
from common.runtime.tap import Tap


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("key", help="key expression, e.g. gmpcc/peds/predictions or robot/state")
    p.add_argument("--count", "-n", type=int, default=0, metavar="N",
                   help="exit after N messages (0: until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="exit (code 1) if no message arrives for S seconds (0: wait forever)")
    add_zenoh_arguments(p)


def _is_relative(key: str) -> bool:
    return keys.type_for(key) is not None or key.split("/", 1)[0] in (keys.DIAG_PREFIX,
                                                                     keys.ALIVE_PREFIX)


def full_key(namespace: str, key: str) -> str:
    """KEY prefixed with the namespace if it is a relative key (robot/state, diag/mpcc), else
    as given (gmpcc/robot/state, other_ns/robot/state, gmpcc/diag/**)."""
    return keys.key(namespace, key) if _is_relative(key) else key


def relative_key(namespace: str, key: str) -> str:
    """The relative part of a received key: after the namespace, or after the first segment
    when KEY named another namespace."""
    if key.startswith(namespace + "/"):
        return keys.split(namespace, key)
    return key.split("/", 1)[1] if "/" in key else key


def summary(msg) -> str:
    """A short human-readable view: scalars in full, arrays as shape and a few values."""
    parts = [f"[{msg.TYPE_TAG}]"]
    for f in dataclasses.fields(msg):
        value = getattr(msg, f.name)
        if isinstance(value, np.ndarray):
            flat = value.ravel()
            head = np.array2string(flat[:4], precision=3, separator=", ")
            parts.append(f"  {f.name}: shape {list(value.shape)} {head}"
                         f"{' ...' if flat.size > 4 else ''}")
        else:
            parts.append(f"  {f.name}: {value}")
    return "\n".join(parts)


def decode_sample(namespace: str, key: str, payload: bytes):
    """Decode a sample with the type its key carries (None: any registered type)."""
    return codec.decode(payload, expected=keys.type_for(relative_key(namespace, key)))


def run(args: argparse.Namespace) -> int:
    stop, _restore = stop_on_signals()
    expr = full_key(args.ns, args.key)
    shown = 0
    with open_session(args) as session:
        tap = Tap(session, expr)
        try:
            last_t = time.monotonic()
            while not stop.is_set():
                items = tap.take(0.1)
                if items:
                    last_t = time.monotonic()
                elif args.timeout and time.monotonic() - last_t > args.timeout:
                    print(f"gmpcc echo: nothing on {expr} for {args.timeout} s", file=sys.stderr)
                    return 1
                for key, payload, _t in items:
                    try:
                        msg = decode_sample(args.ns, key, payload)
                    except codec.DecodeError as exc:
                        print(f"{key}: rejected: {exc}", file=sys.stderr, flush=True)
                        continue
                    if args.json:
                        print(json.dumps({"key": key, **codec.to_plain(msg)}), flush=True)
                    else:
                        print(f"--- {key}\n{summary(msg)}", flush=True)
                    shown += 1
                    if args.count and shown >= args.count:
                        return 0
            return 0
        except BrokenPipeError:  # `gmpcc echo ... | head`
            return 0
        finally:
            tap.close()
