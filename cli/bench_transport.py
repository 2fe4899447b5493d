"""`gmpcc bench transport` and `gmpcc bench codec` (micro-benchmarks, not tests).

transport: one-hop Zenoh latency between two processes on loopback (ping-pong with a spawned
    pong process; one hop = half the round trip), for a 1 KiB payload and encoded messages
    (robot.state, peds.predictions with 16 pedestrians x 121 steps). Target: p50 < 200 us.
codec: encode and decode time of messages, foremost a 16-pedestrian predictions message of
    121 steps (positions and covariances).
Both print medians (and p99) and, with --json PATH, write the figures there.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np

from common import codec
from common import messages as m
from common.runtime.stats import percentiles_us


def add_arguments(parser: argparse.ArgumentParser, kind: str) -> None:
    parser.add_argument("--samples", type=int, default=2000 if kind == "transport" else 3000,
                        help="measured repetitions per payload")
    parser.add_argument("--peds", type=int, default=16, help="pedestrians in the predictions")
    parser.add_argument("--steps", type=int, default=121, help="prediction steps (k)")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the results here")
    if kind == "transport":
        parser.add_argument("--secure", action="store_true",
                            help="also one hop over TLS under the access rules (certificates "
                                 "made in a temporary folder), beside TCP in the same run")


def predictions(peds: int, steps: int, seed: int = 0) -> m.PedestrianPredictions:
    """A realistic predictions message: `peds` pedestrians, `steps` steps of 0.05 s."""
    rng = np.random.default_rng(seed)
    pos0 = rng.uniform([0, -3], [30, 3], size=(peds, 2))
    vel = rng.normal(0, 1, size=(peds, 2))
    t = np.arange(steps) * 0.05
    positions = pos0[:, None, :] + vel[:, None, :] * t[None, :, None]
    cov = np.zeros((peds, steps, 2, 2))
    cov[..., 0, 0] = cov[..., 1, 1] = 0.01 + 0.1 * t[None, :]
    return m.PedestrianPredictions(stamp_s=time.time(), dt_s=0.05, radius_m=0.3,
                                   ids=np.arange(peds, dtype=np.int64), positions_m=positions,
                                   velocities_mps=vel, covariances_m2=cov)


def robot_state() -> m.RobotState:
    return m.RobotState(stamp_s=time.time(), x_m=1.0, y_m=0.5, heading_rad=0.1, v_mps=1.2,
                        omega_radps=0.05, applied_accel_mps2=0.3, applied_omega_radps=0.05)


def run_codec(args) -> dict:
    results = {}
    for label, msg in ((f"peds.predictions {args.peds}x{args.steps}",
                        predictions(args.peds, args.steps)), ("robot.state", robot_state())):
        payload = codec.encode(msg)
        enc, dec = [], []
        for _ in range(args.samples):
            t0 = time.perf_counter()
            payload = codec.encode(msg)
            t1 = time.perf_counter()
            codec.decode(payload, expected=type(msg))
            t2 = time.perf_counter()
            enc.append(t1 - t0)
            dec.append(t2 - t1)
        total = np.asarray(enc) + np.asarray(dec)
        results[label] = {"bytes": len(payload), "encode": percentiles_us(enc), "decode": percentiles_us(dec),
                          "encode_decode": percentiles_us(total)}
        print(f"{label:<28} {len(payload):>7} B  encode p50 {results[label]['encode']['p50_us']:7.1f} us"
              f"  decode p50 {results[label]['decode']['p50_us']:7.1f} us"
              f"  both p50 {results[label]['encode_decode']['p50_us']:7.1f} us"
              f"  p99 {results[label]['encode_decode']['p99_us']:7.1f} us")
    return results


def run_transport(args) -> dict:
    from common.runtime.pingpong import PingPong  # zenoh only when measuring transport

    payloads = {"1 KiB": bytes(1024), "robot.state": codec.encode(robot_state()),
                f"peds.predictions {args.peds}x{args.steps}":
                    codec.encode(predictions(args.peds, args.steps))}
    results = {}
    with tempfile.TemporaryDirectory(prefix="gmpcc-bench-certs-") as tmp:
        certs = None
        if getattr(args, "secure", False):
            from common.certs import make_certs
            from common.security import IDENTITIES

            certs = f"{tmp}/certs"
            make_certs(certs, IDENTITIES, days=1)
        pps = {"tcp": PingPong()}
        try:
            if certs is not None:
                pps["tls"] = PingPong(certs=certs)
            for label, payload in payloads.items():
                # TCP and TLS in turns of a few hundred, so a drift of the machine's speed
                # reaches both alike
                rtts = {link: [] for link in pps}
                chunk = max(1, min(250, args.samples))
                while len(rtts["tcp"]) < args.samples:
                    n = min(chunk, args.samples - len(rtts["tcp"]))
                    for link, pp in pps.items():
                        rtts[link] += pp.round_trips(payload, n, warmup=10 if rtts[link] else 100)
                results[label] = _hop_figures(label, payload, rtts)
        finally:
            for pp in pps.values():
                pp.close()
    ok = results["1 KiB"]["one_hop"]["p50_us"] < 200.0
    print(f"target one-hop p50 < 200 us for 1 KiB: {'met' if ok else 'NOT met'}")
    return results


def _hop_figures(label: str, payload: bytes, rtts: dict[str, list[float]]) -> dict:
    """One payload's figures (TCP's at the top level, TLS's under "tls" with the ratios)."""
    out: dict = {"bytes": len(payload)}
    for link, samples in rtts.items():
        rtt = np.asarray(samples)
        fig = {"one_hop": percentiles_us(rtt / 2), "round_trip": percentiles_us(rtt)}
        if link == "tcp":
            out.update(fig)
        else:
            fig["ratio_p50"] = round(fig["one_hop"]["p50_us"] / out["one_hop"]["p50_us"], 3)
            fig["ratio_p99"] = round(fig["one_hop"]["p99_us"] / out["one_hop"]["p99_us"], 3)
            out[link] = fig
        hop = fig["one_hop"]
        ratio = (f"  x{fig['ratio_p50']:.2f} / x{fig['ratio_p99']:.2f} of TCP"
                 if link != "tcp" else "")
        print(f"{label:<28} {len(payload):>7} B  {link.upper()} one hop p50 {hop['p50_us']:7.1f} us"
              f"  p99 {hop['p99_us']:7.1f} us  (round trip p50 "
              f"{fig['round_trip']['p50_us']:.1f} us){ratio}")
    return out


def run(args, kind: str) -> int:
    results = run_transport(args) if kind == "transport" else run_codec(args)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"kind": kind, "samples": args.samples, "results": results}, f, indent=2)
    return 0
