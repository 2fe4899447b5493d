"""The mission process of the two-host and fault tests: the world and the recorder of one run.

It runs on the robot's side (inside the robot's network namespace, as the robot's sensors
would), because the test process itself sits in the host's namespace and cannot reach the two
"hosts". The time base is `orchestration`'s (as `gmpcc demo`):

- it waits until every service of --wait-for holds its liveliness token and the links are
  proven: robot/state reaches it, the predictor's diagnostics reach it (across the
  veth link: the predictor publishes predictions only once detections flow, from t0), and the
  guidance planner's and the MPCC's diagnostics show robot state received (across the link);
- then t0 = now: it publishes the scenario as a mission (`Scenario.mission`, end 'pass') at t0
  and every --path-period-s (the same id: the bridge answers a repeat and changes nothing; the
  bridge republishes the path, so a restarted planner gets it again), and from t0 the
  scenario's pedestrians as detections (`PedestrianSet.detect(t - t0)`, ids given) at
  --detect-rate-hz. Before each detection the pedestrians are stepped to t - t0 with the robot's
  last received state (`peds.step`, as `orchestration.mission` does for `gmpcc demo`): the
  social-force pedestrians of the corridors react to the robot; constant-velocity ones ignore
  it. The robot bridge holds the robot at rest until the mission arrives, so the
  robot cannot drive before the pedestrians walk;
- it records one JSON object per line on stdout, with this process's receive time `rx` (wall
  clock: on one machine the same clock every service stamps with):
  {"k": "alive", "svc", "alive"}     liveliness of <ns>/alive/<svc>
  {"k": "t0", "t0"}                  the mission start
  {"k": "state", "t", "x", "y", "h", "v", "w", "wd"}  robot/state (h heading, w omega,
                                     wd watchdog braking)
  {"k": "cmd", "t", "v", "a", "st", "seq"}   robot/cmd
  {"k": "plan", "t", "m", "st", "vend", "gid", "gs"}  mpcc/plan (m: method; vend: planned
                                     speed at the horizon's end; gs: stamp of the guidance held)
  {"k": "guid", "t", "n", "sel"}     guidance/trajectories (count, selected index)
  {"k": "pred", "t", "n"}            peds/predictions (count)
  {"k": "peds", "t", "xy"}           the true pedestrian positions [m] at run time t (each
                                     detection slot): what the test's judge checks against
  {"k": "diag", "svc", "t", "pid", "extra", "inputs"}  diag/<svc>

Stops on SIGTERM/SIGINT or after --duration-s, closing its sessions.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import numpy as np

from common import keys
from common import messages as m
from common.config import WorldConfig
from common.runtime.client import harness_client
from common.runtime.session import SessionOptions, add_zenoh_arguments
from common.security import HARNESS_IDENTITIES
from sim.scenarios import load_scenario

LOOP_PERIOD_S = 0.01   # the recorder's poll period: well below the 20 ms of robot/state
# inputs whose traffic proves the links before t0 (as orchestration.mission.READY_INPUTS: not predictions,
# which need detections)
READY_INPUTS = {"guidance": ("state",), "mpcc": ("state",)}


def _args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="headon-2")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--wait-for", default="robot_bridge,predictor,guidance,mpcc",
                   help="services that must be up before t0 (comma separated)")
    p.add_argument("--detect-rate-hz", type=float, default=20.0)
    p.add_argument("--path-period-s", type=float, default=0.5)
    p.add_argument("--duration-s", type=float, default=150.0, help="hard limit of this process")
    add_zenoh_arguments(p)
    return p.parse_args(argv)


def _record(out, kind: str, rx: float, **fields) -> None:
    fields.update(k=kind, rx=round(rx, 6))
    out.write(json.dumps(fields) + "\n")


def main(argv=None) -> int:
    args = _args(argv)
    world = WorldConfig()
    scenario = load_scenario(args.scenario)
    peds = scenario.instantiate(args.seed)
    ids = np.arange(peds.count, dtype=np.int64)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    wanted = [s for s in args.wait_for.split(",") if s]
    out = sys.stdout
    started = time.monotonic()
    alive_prefix = keys.key(args.ns, keys.ALIVE_PREFIX) + "/"
    # the world publishes detections and the mission's path (as HARNESS_IDENTITIES with --certs)
    with harness_client(SessionOptions.from_args(args, default_connect=False), args.ns,
                        HARNESS_IDENTITIES) as link:
        watch = link.liveliness()
        inboxes = {kind: link.subscribe(key) for kind, key in (
            ("state", keys.ROBOT_STATE), ("cmd", keys.ROBOT_CMD), ("plan", keys.MPCC_PLAN),
            ("guid", keys.GUIDANCE_TRAJECTORIES), ("pred", keys.PEDS_PREDICTIONS))}
        diag = link.subscribe(f"{keys.DIAG_PREFIX}/*", m.ServiceDiagnostics)
        publish_det = link.publisher(keys.PEDS_DETECTIONS)
        publish_mission = link.publisher(keys.MISSION_GOAL)
        alive: set[str] = set()
        seen: set[str] = set()                 # kinds of message received before t0
        diag_from: set[str] = set()            # services whose diagnostics reached us
        inputs_ok: dict[str, bool] = {}
        t0 = next_det = next_path = None
        robot_xy = robot_vel = None            # the last robot/state, for reacting pedestrians
        while not stop.is_set() and time.monotonic() - started < args.duration_s:
            now = time.time()
            for msg in inboxes["state"].take():
                _record(out, "state", now, t=msg.stamp_s, x=msg.x_m, y=msg.y_m,
                        h=msg.heading_rad, v=msg.v_mps, w=msg.omega_radps,
                        wd=msg.watchdog_braking)
                seen.add("state")
                robot_xy = np.array([msg.x_m, msg.y_m])
                robot_vel = msg.v_mps * np.array([np.cos(msg.heading_rad),
                                                  np.sin(msg.heading_rad)])
            for key, is_alive, rx in watch.changes():
                svc = key[len(alive_prefix):] if key.startswith(alive_prefix) else key
                (alive.add if is_alive else alive.discard)(svc)
                _record(out, "alive", rx, svc=svc, alive=is_alive)
            if (t0 is None and all(s in alive for s in wanted)
                    and "state" in seen
                    and ("predictor" in diag_from or "predictor" not in wanted)
                    and all(inputs_ok.get(s, s not in wanted) for s in READY_INPUTS)):
                t0 = next_det = next_path = now
                mission = scenario.mission(world.v_ref_mps, t0, f"{scenario.name}-{t0:.3f}")
                _record(out, "t0", now, t0=t0)
            if next_det is not None and now >= next_det:
                peds.step(now - t0, robot_xy, robot_vel)
                _record(out, "peds", now, t=now - t0,
                        xy=np.round(peds.positions(now - t0), 6).tolist())
                publish_det(m.PedestrianDetections(stamp_s=now, ids=ids,
                                                   positions_m=peds.detect(now - t0)))
                next_det = max(next_det + 1.0 / args.detect_rate_hz, now)
            if next_path is not None and now >= next_path:
                publish_mission(mission)
                next_path = max(next_path + args.path_period_s, now)
            for msg in inboxes["cmd"].take():
                _record(out, "cmd", now, t=msg.stamp_s, v=msg.v_mps, a=msg.accel_mps2,
                        st=msg.status, seq=msg.seq)
            for msg in inboxes["plan"].take():
                vend = float(msg.states[-1, 3]) if msg.states.shape[0] and msg.states.shape[1] > 3 else None
                _record(out, "plan", now, t=msg.stamp_s, m=msg.method, st=msg.status,
                        vend=vend, gid=msg.guidance_id, gs=msg.guidance_stamp_s)
                seen.add("plan")
            for msg in inboxes["guid"].take():
                _record(out, "guid", now, t=msg.stamp_s, n=msg.count, sel=msg.selected)
            for msg in inboxes["pred"].take():
                _record(out, "pred", now, t=msg.stamp_s, n=msg.count)
                seen.add("pred")
            for msg in diag.take():
                _record(out, "diag", now, svc=msg.service, t=msg.stamp_s, pid=msg.pid,
                        extra=msg.extra, inputs=msg.inputs)
                diag_from.add(msg.service)
                if msg.service in READY_INPUTS:
                    inputs_ok[msg.service] = all(
                        (msg.inputs.get(i) or {}).get("received", 0) > 0
                        for i in READY_INPUTS[msg.service])
            out.flush()
            stop.wait(LOOP_PERIOD_S)
    return 0


if __name__ == "__main__":
    sys.exit(main())
