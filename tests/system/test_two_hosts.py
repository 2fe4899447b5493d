"""The robot/laptop split as two hosts: deploy/robot.yaml (robot bridge, MPCC) in one network
namespace, deploy/laptop.yaml (predictor, guidance) in another, joined by a veth pair that the
test creates itself (deploy/netns.sh, a unique prefix per run) and Zenoh over TCP between the
explicit endpoints 10.213.0.1 and 10.213.0.2. A headon-2 run must complete without collision,
with the MPCC following the guidance that crosses the link.

Needs root (ip netns); skipped otherwise. By hand, the same split:
    sudo deploy/netns.sh up
    sudo ip netns exec gmpcc-robot  gmpcc launch deploy/robot.yaml
    sudo ip netns exec gmpcc-laptop gmpcc launch deploy/laptop.yaml
"""
from __future__ import annotations

import os

import pytest

from tests.system.netns_run import SplitRun, have_netns

pytestmark = pytest.mark.skipif(not have_netns(), reason="needs root and ip netns")

# headon-2 run 1: Guidance-MPCC passes the pedestrians with 0.07 m to spare in the lockstep
# simulation (run 0: 0.014 m, too thin a margin to tell real-time jitter from a fault)
SEED = 1
RUN_TIMEOUT_S = 45.0   # the scenario's 30 s limit plus a loaded machine's slack


@pytest.fixture
def split_run(tmp_path):
    run = SplitRun(tmp_path, "headon-2", SEED)
    yield run
    run.close()      # every process by PID, then the namespaces, whatever the test did


def _netns_inode(name: str) -> int:
    return os.stat(f"/run/netns/{name}").st_ino


def test_headon_two_hosts_completes_without_collision(split_run):
    run = split_run
    t0 = run.start()

    # each service runs in its host's namespace (the PID we hold is the service: ip netns exec
    # execs), and nothing of it in the host's own namespace
    for name, proc in run.procs.items():
        side = "robot" if name in run.robot.services else "laptop"
        assert os.stat(f"/proc/{proc.pid}/ns/net").st_ino == _netns_inode(f"{run.net.prefix}-{side}"), name
    assert set(run.robot.services) == {"robot_bridge", "mpcc"}
    assert set(run.laptop.services) == {"predictor", "guidance"}

    run.wait(lambda: run.observer().done, RUN_TIMEOUT_S, "the end of the run")
    obs = run.observer()
    assert obs.outcome == "success", run.summary()
    assert obs.collision_checks == 0, f"collision at t={obs.first_collision_s}: {run.summary()}"

    # the laptop's output crossed the link and steered the robot: guidance and predictions reach
    # the robot's side, and the MPCC followed guidance for most of the run
    plans = run.log.after("plan", t0)
    guided = sum(p["m"] == "guidance" for p in plans)
    assert run.log.after("guid", t0) and run.log.after("pred", t0)
    # ... and the predictor said nothing before the mission's first detections at t0 (no
    # empty road claimed while nothing was known)
    assert all(p["t"] >= t0 for p in run.log["pred"])
    assert guided >= 0.8 * len(plans), run.summary()
    view = run.guidance_view()   # the reference for tests/system/test_shaped_link.py
    print(f"\ntwo hosts: {obs.outcome} in {obs.duration_s:.2f} s, min clearance "
          f"{obs.min_clearance_m:.3f} m, {guided}/{len(plans)} plans following guidance; "
          f"guidance age p50 {view['age_p50_s']:.3f} s, p95 {view['age_p95_s']:.3f} s, "
          f"{view['fallbacks']} fallbacks to LMPCC ({view['fallback_total_s']:.2f} s)")
