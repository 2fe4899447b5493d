"""`gmpcc launch deploy/FILE.yaml [--host NAME]`: start the services a placement puts on this
host, each as its own OS process (`python -m cli service NAME --placement FILE`: a fresh
interpreter, never a fork), and stop them all by PID on Ctrl-C / SIGTERM.

Each child is told the launcher's PID and stops by itself if the launcher disappears (even by
SIGKILL), so no service outlives its launch. A child that exits on its own is reported; the
others keep running. Exit code: 0 after a requested stop, 1 if every child died on its own.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from cli.signals import stop_on_signals
from common.config import ConfigError
from common.placement import load_placement
from orchestration.processes import stop_processes


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("placement", help="placement file, e.g. deploy/local.yaml")
    p.add_argument("--host", default=None,
                   help="host whose services to start (default: the only host, or this machine's name)")
    p.add_argument("--only", default=None, metavar="A,B", help="start only these services")
    p.add_argument("--ns", default=None, help="override the placement's namespace")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="write each service's log to DIR/NAME.log (default: this terminal)")
    p.add_argument("--certs", default=None, metavar="DIR",
                   help="certificates of a secure placement (deploy/secure/*.yaml): each service "
                        "proves its own identity, DIR/<service>.pem (docs/security.md)")
    p.add_argument("--stop-timeout", type=float, default=5.0, metavar="S",
                   help="time a service gets to stop after SIGTERM before SIGKILL, s")


def service_command(placement_path: str, name: str, namespace: str | None,
                    certs: str | None = None) -> list[str]:
    """The command line that runs one placed service (the placement supplies everything)."""
    cmd = [sys.executable, "-m", "cli", "service", name, "--placement", placement_path,
           "--parent-pid", str(os.getpid())]
    if namespace is not None:
        cmd += ["--ns", namespace]
    if certs is not None:
        cmd += ["--certs", certs]
    return cmd


def check_certificates(placement, names, certs: str | None) -> None:
    """A secure placement needs --certs and every service's certificate valid before any
    starts (ConfigError names the file and the reason)."""
    from common.security import Identity

    placement.check_certs(certs)
    for name in names if certs is not None else ():
        Identity(certs, name).check()


def run(args: argparse.Namespace) -> int:
    try:
        placement = load_placement(args.placement)
        host = placement.pick_host(args.host)
        check_certificates(placement, placement.on_host(host), args.certs)
    except ConfigError as exc:
        print(f"gmpcc launch: {exc}", file=sys.stderr)
        return 2
    names = list(placement.on_host(host))
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in wanted if n not in names]
        if unknown:
            print(f"gmpcc launch: not placed on {host}: {', '.join(unknown)}", file=sys.stderr)
            return 2
        names = wanted
    stop, _restore = stop_on_signals()
    log_dir = Path(args.log_dir) if args.log_dir else None
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
    ns = args.ns or placement.namespace
    children: dict[str, subprocess.Popen] = {}
    try:
        for name in names:
            log = open(log_dir / f"{name}.log", "w") if log_dir is not None else None
            # own process group: a Ctrl-C in the terminal reaches the launcher only, and the
            # launcher stops each service by PID in order
            proc = subprocess.Popen(service_command(args.placement, name, args.ns, args.certs),
                                    stdout=log, stderr=log, start_new_session=True)
            if log is not None:
                log.close()
            children[name] = proc
            print(f"launch: started {name} pid {proc.pid}", flush=True)
        svc = placement.services
        print(f"launch: {len(children)} service(s) on host {host}, namespace {ns}; "
              f"endpoints {', '.join(ep for n in names for ep in svc[n].listen) or '-'}; "
              f"watch with: gmpcc monitor --ns {ns}"
              + (f" --certs {args.certs}" if args.certs else ""), flush=True)
        reported: set[str] = set()
        while not stop.is_set():
            for name, proc in children.items():
                if name not in reported and proc.poll() is not None:
                    reported.add(name)
                    print(f"launch: {name} (pid {proc.pid}) exited with code {proc.returncode}",
                          file=sys.stderr, flush=True)
            if len(reported) == len(children):
                return 1
            stop.wait(0.2)
        return 0
    finally:
        stop_processes(children, args.stop_timeout, on_kill=lambda name, pid: print(
            f"launch: {name} (pid {pid}) ignored SIGTERM, killing", file=sys.stderr))
        for name, proc in children.items():
            print(f"launch: stopped {name} pid {proc.pid} (code {proc.returncode})", flush=True)
