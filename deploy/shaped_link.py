"""A lossy, slow link between the robot and laptop namespaces of deploy/netns.sh, in user space,
for kernels without the `netem` qdisc; and a ping to measure any link. Standard library only, no
project imports: it relays Ethernet frames, it knows nothing of Zenoh or of the planner.

  shaped_link.py relay --ports A B --delay-ms D --jitter-ms J --loss-pct L [--pidfile F]
      forward every frame arriving on interface A out of B and back, each after its own delay
      D + uniform(-J, J) ms (never below 0), dropping each with probability L % (per frame, per
      direction, independently), like `tc qdisc add dev X root netem delay Dms Jms loss L%` on
      both interfaces. Runs until SIGTERM/SIGINT; writes F (its PID) once it forwards.
  shaped_link.py ping HOST [--count N] [--interval-ms I] [--wait-s W]
      ICMP echo to HOST, N requests I ms apart, then W s for late replies; prints one JSON line
      {"sent", "received", "loss", "rtt_ms": {"min", "p5", "p50", "p95", "max", "mean"}}.

Why frames and not a TCP proxy: the robot and the laptop keep their addresses and their own
kernels' TCP, and a dropped frame is really lost, so TCP's retransmissions, timeouts and
congestion control act as on a real link; a proxy would have to imitate them. Why relaying both
ways in one process: each frame is delayed independently, so, as with netem, jitter can reorder
frames (by up to 2 J).

deploy/netns.sh starts the relay in the link namespace (`shape`), after taking both interfaces
out of the bridge that otherwise joins them, and stops it by its PID (`shape off`, `down`). Both
need root (raw sockets).
"""
from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import select
import signal
import socket
import statistics
import struct
import sys
import time

ETH_P_ALL = 0x0003
SOL_PACKET = 263
PACKET_VNET_HDR = 15          # frames carry a virtio_net_hdr: checksum and segmentation state
PACKET_IGNORE_OUTGOING = 23   # do not read back the frames this relay sends
PACKET_OUTGOING = 4
FRAME_BYTES_MAX = 65536 + 64  # a segmentation-offload frame and its virtio_net_hdr
SOCKET_BUFFER_BYTES = 4 << 20
# a real-time priority above every service's, which the link should not wait for: a frame is due
# at its delay, not when a loaded machine next runs this process (it sleeps in select between)
RT_PRIORITY = 10


class Stop(Exception):
    """SIGTERM or SIGINT."""


def _stop(*_):
    raise Stop


def realtime() -> bool:
    """SCHED_FIFO for this process, if allowed; whether it got it."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        return True
    except (AttributeError, OSError):
        return False


def open_port(ifname: str) -> socket.socket:
    # protocol 0 until bound: no frame of another interface is read before the bind
    s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, 0)
    # the virtio_net_hdr passes each frame's pending checksum (and any segmentation) on to the
    # other side; without it, frames of the sender's checksum offload arrive with bad sums
    s.setsockopt(SOL_PACKET, PACKET_VNET_HDR, 1)
    try:
        s.setsockopt(SOL_PACKET, PACKET_IGNORE_OUTGOING, 1)
    except OSError:   # kernels before 4.20: outgoing frames are skipped by their type instead
        pass
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER_BYTES)
    s.bind((ifname, ETH_P_ALL))
    s.setblocking(False)
    return s


class Relay:
    """Frames between two interfaces, each delayed and maybe dropped (see the module docstring)."""

    def __init__(self, port_a: str, port_b: str, delay_ms: float, jitter_ms: float,
                 loss_pct: float, seed: int | None = None):
        self.delay_s = delay_ms / 1e3
        self.jitter_s = jitter_ms / 1e3
        self.loss = loss_pct / 100.0
        self.rng = random.Random(seed)
        self.names = (port_a, port_b)
        self.socks = (open_port(port_a), open_port(port_b))
        self.queue: list[tuple[float, int, int, bytes]] = []   # (due, order, out index, frame)
        self.order = 0
        # per ingress port; `late_ms_max`: how far behind its due time a frame left at worst
        self.counts = {name: {"in": 0, "dropped": 0, "out": 0, "send_errors": 0, "late_ms_max": 0.0}
                       for name in self.names}

    def _receive(self, i: int, now_s: float) -> None:
        sock, counts = self.socks[i], self.counts[self.names[i]]
        while True:
            try:
                frame, addr = sock.recvfrom(FRAME_BYTES_MAX)
            except BlockingIOError:
                return
            except OSError:   # the interface went down (netns.sh cut): read again once it is up
                return
            if addr[2] == PACKET_OUTGOING:
                continue
            counts["in"] += 1
            if self.rng.random() < self.loss:
                counts["dropped"] += 1
                continue
            delay_s = max(0.0, self.delay_s + self.rng.uniform(-self.jitter_s, self.jitter_s))
            self.order += 1
            heapq.heappush(self.queue, (now_s + delay_s, self.order, 1 - i, frame))

    def _send_due(self, now_s: float) -> None:
        while self.queue and self.queue[0][0] <= now_s:
            due_s, _, out, frame = heapq.heappop(self.queue)
            counts = self.counts[self.names[1 - out]]
            try:
                self.socks[out].send(frame)
                counts["out"] += 1
                counts["late_ms_max"] = max(counts["late_ms_max"], (now_s - due_s) * 1e3)
            except OSError:   # interface down or its queue full: the frame is lost, as on a link
                counts["send_errors"] += 1

    def run(self) -> None:
        while True:
            now_s = time.monotonic()
            self._send_due(now_s)
            timeout_s = max(0.0, self.queue[0][0] - time.monotonic()) if self.queue else None
            readable, _, _ = select.select(self.socks, [], [], timeout_s)
            now_s = time.monotonic()
            for sock in readable:
                self._receive(self.socks.index(sock), now_s)

    def close(self) -> None:
        for s in self.socks:
            s.close()


def _write_pidfile(path: str) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(f"{os.getpid()}\n")
    os.replace(tmp, path)   # whole or absent: netns.sh waits for it


def relay_main(args) -> int:
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _stop)
    relay = Relay(args.ports[0], args.ports[1], args.delay_ms, args.jitter_ms, args.loss_pct,
                  args.seed)
    rt = "real-time" if realtime() else "normal priority"
    print(f"relay {relay.names[0]} <-> {relay.names[1]}: {args.delay_ms} ms +- {args.jitter_ms} ms, "
          f"{args.loss_pct} % loss, pid {os.getpid()}, {rt}", file=sys.stderr, flush=True)
    try:
        if args.pidfile:
            _write_pidfile(args.pidfile)
        relay.run()
    except Stop:
        pass
    finally:
        relay.close()
        if args.pidfile and os.path.exists(args.pidfile):
            os.unlink(args.pidfile)
        print(f"relay stopped: {json.dumps(relay.counts)}", file=sys.stderr, flush=True)
    return 0


# --- ping -----------------------------------------------------------------------------------------
ICMP_ECHO_REQUEST = 8
ICMP_ECHO_REPLY = 0


def _checksum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = sum(struct.unpack(f"!{len(data) // 2}H", data))
    total = (total >> 16) + (total & 0xFFFF)
    total += total >> 16
    return ~total & 0xFFFF


def _echo_request(ident: int, seq: int) -> bytes:
    payload = b"gmpcc-link-ping!"
    header = struct.pack("!BBHHH", ICMP_ECHO_REQUEST, 0, 0, ident, seq)
    return struct.pack("!BBHHH", ICMP_ECHO_REQUEST, 0, _checksum(header + payload), ident,
                       seq) + payload


def _quantiles(values: list[float]) -> dict:
    if not values:
        return {}
    cuts = statistics.quantiles(values, n=20, method="inclusive") if len(values) > 1 else [values[0]] * 19
    return {"min": min(values), "p5": cuts[0], "p50": cuts[9], "p95": cuts[18], "max": max(values),
            "mean": statistics.fmean(values)}


WARM_UP_TRIES = 5
WARM_UP_SEQ = 0xF000   # above any measured echo's sequence number


def _echoes(s: socket.socket, host: str, ident: int, seqs: range, interval_s: float,
            wait_s: float) -> tuple[int, dict[int, float]]:
    """Send one echo per `seqs` interval_s apart, then wait_s for late replies (or until all
    are back); how many went out, and the round trip of each answered one [s]."""
    sent: dict[int, float] = {}
    rtt_s: dict[int, float] = {}
    start = time.monotonic()
    end = start + (len(seqs) - 1) * interval_s + wait_s
    todo = iter(enumerate(seqs))
    pending = next(todo, None)
    while True:
        now = time.monotonic()
        if pending is not None and now >= start + pending[0] * interval_s:
            s.sendto(_echo_request(ident, pending[1]), (host, 0))
            sent[pending[1]] = time.monotonic()
            pending = next(todo, None)
            continue
        if now >= end or (pending is None and len(rtt_s) == len(seqs)):
            return len(sent), rtt_s
        next_s = start + pending[0] * interval_s if pending is not None else end
        readable, _, _ = select.select([s], [], [], max(0.0, next_s - now))
        if not readable:
            continue
        packet = s.recv(2048)
        now = time.monotonic()
        ihl = (packet[0] & 0x0F) * 4
        kind, _, _, rid, rseq = struct.unpack("!BBHHH", packet[ihl:ihl + 8])
        if kind == ICMP_ECHO_REPLY and rid == ident and rseq in sent and rseq not in rtt_s:
            rtt_s[rseq] = now - sent[rseq]


def ping(host: str, count: int, interval_s: float, wait_s: float) -> dict:
    """Round trip times of `count` ICMP echoes to `host` (a raw socket: root)."""
    ident = os.getpid() & 0xFFFF
    with socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_ICMP) as s:
        s.setblocking(False)
        # an answered echo first: the neighbour's address is resolved across the link too (ARP),
        # and echoes sent meanwhile would wait for it and count its round trip as their own
        for k in range(WARM_UP_TRIES):
            if _echoes(s, host, ident, range(WARM_UP_SEQ + k, WARM_UP_SEQ + k + 1), 0.0, wait_s)[1]:
                break
        sent, rtt_s = _echoes(s, host, ident, range(count), interval_s, wait_s)
    rtts_ms = [v * 1e3 for v in rtt_s.values()]
    return {"host": host, "sent": sent, "received": len(rtts_ms),
            "loss": 1.0 - len(rtts_ms) / sent if sent else 0.0, "rtt_ms": _quantiles(rtts_ms)}


def ping_main(args) -> int:
    realtime()   # its stamps, like the relay's deadlines, should not wait for a loaded machine
    print(json.dumps(ping(args.host, args.count, args.interval_ms / 1e3, args.wait_s)))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("relay", help="forward frames between two interfaces with delay and loss")
    r.add_argument("--ports", nargs=2, required=True, metavar=("A", "B"))
    r.add_argument("--delay-ms", type=float, required=True)
    r.add_argument("--jitter-ms", type=float, default=0.0)
    r.add_argument("--loss-pct", type=float, default=0.0)
    r.add_argument("--seed", type=int, default=None)
    r.add_argument("--pidfile", default=None)
    r.set_defaults(run=relay_main)
    q = sub.add_parser("ping", help="ICMP round trip times to a host")
    q.add_argument("host")
    q.add_argument("--count", type=int, default=100)
    q.add_argument("--interval-ms", type=float, default=10.0)
    q.add_argument("--wait-s", type=float, default=1.0)
    q.set_defaults(run=ping_main)
    args = p.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
