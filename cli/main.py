"""`gmpcc` command line: one sub-command per module in `cli`.

Each command module defines `add_arguments(parser)` and `run(args) -> int` (the exit code);
modules are imported only when their command runs, so `gmpcc echo` does not load CasADi.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from common.config import ConfigError

COMMANDS = {
    "certs": ("cli.certs", "make a private CA and a certificate per identity (docs/security.md)"),
    "demo": ("cli.demo", "run the whole planner as four processes on one scenario"),
    "launch": ("cli.launch", "start the services a placement puts on this host"),
    "go": ("cli.go", "give the robot a mission: a goal (--to X,Y) or a path (--path FILE)"),
    "cancel": ("cli.cancel", "cancel the robot's mission: it brakes to rest and holds"),
    "status": ("cli.status", "the robot's mission status and position"),
    "service": ("cli.service", "run one service in this process"),
    "router": ("cli.router", "run a Zenoh router (a Python session in router mode)"),
    "inject": ("cli.inject", "simulate a scenario's pedestrians, publish detections"),
    "monitor": ("cli.monitor", "live table of every service's health and timing"),
    "echo": ("cli.echo", "decode and print the messages on a key"),
    "hz": ("cli.hz", "print the message rate on a key"),
    "bench": ("cli.bench", "benchmarks: lockstep runs (default), transport, solver"),
    "plot": ("cli.plot", "draw recorded runs and the guidance state-time view"),
    "record": ("cli.record", "record what goes over Zenoh into an MCAP file"),
    "replay": ("cli.replay", "republish a recording's messages with their timing"),
    "view": ("cli.view", "a Foxglove WebSocket server with the live scene and timing"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gmpcc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = sys.argv[1] if len(sys.argv) > 1 else None
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:  # only the command that runs is imported
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:])
    if not args.command:
        parser.print_help()
        return 2
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except ConfigError as exc:   # e.g. a certificate refused when a tool opens its session
        print(f"gmpcc {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
