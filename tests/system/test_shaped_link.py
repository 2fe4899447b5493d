"""The robot/laptop split over a Wi-Fi-like link: every packet between the two namespaces waits
a delay with jitter and may be lost (`deploy/netns.sh shape DELAY JITTER LOSS`: netem where the
kernel has it, else the user-space relay deploy/shaped_link.py). headon-2 and random-8 must
still complete with guidance and without collision; each run first pings across the link, so
that a shaping that is silently off (or only one way) fails here, and prints what the MPCC saw
of the guidance (its age at every plan, its fallbacks to LMPCC). docs/faults.md holds the
figures; reproduce them with

    GMPCC_FAULTS_REPORT=/tmp/link.jsonl python -m pytest -s tests/system/test_shaped_link.py

(each run prints a LINK line and, with GMPCC_FAULTS_REPORT set, appends it as JSON).
Needs root (ip netns); skipped otherwise.
"""
from __future__ import annotations

import json
import math
import os
import uuid

import pytest

from tests.system.netns_run import LinkShape, NetnsPair, SplitRun, have_netns, report

pytestmark = pytest.mark.skipif(not have_netns(), reason="needs root and ip netns")

# each link, and the share of plans that must follow guidance over it: as on the clean split
# (tests/system/test_two_hosts.py) at 40 ms; at 100 ms a lost packet of a guidance message often
# holds it back, in TCP's retransmission, past the MPCC's age limit, and the MPCC drives LMPCC
# until the next one arrives (docs/faults.md), so only half of the plans
LINKS = {"40ms-2pct": (LinkShape(40.0, 20.0, 2.0), 0.8),
         "100ms-5pct": (LinkShape(100.0, 50.0, 5.0), 0.5)}
# headon-2 run 1 as tests/system/test_two_hosts.py; random-8 run 1 as the demo's (docs/demo.md)
RUNS = {"headon-2": 1, "random-8": 1}
UP_TIMEOUT_S = 60.0     # four fresh interpreters on a loaded 2-core machine, handshakes delayed
RUN_TIMEOUT_S = 60.0
# a round trip waits both ways: its median is two delays, and none is shorter than two of the
# least delays. A loaded machine only adds time, hence the wider upper bounds; a direction left
# unshaped halves the median
RTT_FLOOR_SLACK_MS = 1.0
RTT_P50_RANGE = (0.9, 1.25)
RTT_SLACK_MS = 5.0
# two uniform delays of +-J add up to a triangle on +-2J, whose 5 %..95 % range is 2.74 J
RTT_SPREAD_PER_JITTER = 4.0 * (1.0 - math.sqrt(0.1))
SPREAD_RANGE = (0.6, 1.6)
# a round trip is lost if either way is; the ping's 400 echoes leave few losses in the 2 % case,
# so the bounds are wide (below a quarter of the expected loss has a chance of about 1e-4)
LOSS_RANGE = (0.25, 2.5)
PLAIN_RTT_MAX_MS = 5.0  # a bridge between namespaces: far below any shaped delay


def check_link(ping: dict, link: LinkShape) -> None:
    """The ping across the link shows the delay, jitter and loss asked for, both ways."""
    rtt = ping["rtt_ms"]
    said = f"{link}: {json.dumps(ping)}"
    assert rtt["min"] >= 2.0 * (link.delay_ms - link.jitter_ms) - RTT_FLOOR_SLACK_MS, said
    want_ms = 2.0 * link.delay_ms
    assert RTT_P50_RANGE[0] * want_ms <= rtt["p50"] <= RTT_P50_RANGE[1] * want_ms + RTT_SLACK_MS, said
    want_spread_ms = RTT_SPREAD_PER_JITTER * link.jitter_ms
    assert (SPREAD_RANGE[0] * want_spread_ms <= rtt["p95"] - rtt["p5"]
            <= SPREAD_RANGE[1] * want_spread_ms), said
    want_loss = 1.0 - (1.0 - link.loss_pct / 100.0) ** 2
    assert LOSS_RANGE[0] * want_loss <= ping["loss"] <= LOSS_RANGE[1] * want_loss, said


@pytest.fixture
def split_run(tmp_path):
    runs = []

    def make(scenario: str, link: LinkShape) -> SplitRun:
        run = SplitRun(tmp_path, scenario, RUNS[scenario], link=link)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.close()     # every process by PID (the relay by netns.sh), then the namespaces


@pytest.mark.parametrize("scenario", RUNS)
@pytest.mark.parametrize("link,guided_min", LINKS.values(), ids=LINKS.keys())
def test_split_over_a_shaped_link_completes_with_guidance(split_run, scenario, link, guided_min):
    run = split_run(scenario, link)
    t0 = run.start(UP_TIMEOUT_S)
    check_link(run.link_ping, link)

    run.wait(lambda: run.observer().done, RUN_TIMEOUT_S, "the end of the run")
    obs = run.observer()
    view = run.guidance_view()
    rtt = run.link_ping["rtt_ms"]
    report("LINK", scenario=scenario, seed=RUNS[scenario], link=str(link), shaped_by=run.link_method,
            rtt_p5_ms=rtt["p5"], rtt_p50_ms=rtt["p50"], rtt_p95_ms=rtt["p95"],
            ping_loss=run.link_ping["loss"], outcome=obs.outcome, duration_s=obs.duration_s,
            min_clearance_m=float(obs.min_clearance_m), **view)
    assert obs.outcome == "success", run.summary()
    assert obs.collision_checks == 0, f"collision at t={obs.first_collision_s}: {run.summary()}"
    assert run.log.after("guid", t0), "no guidance crossed the link"
    assert view["guided"] >= guided_min * view["plans"], (view, run.summary())
    # the guidance itself crossed the shaped link: mostly older than its shortest delay
    assert view["age_p50_s"] * 1e3 >= link.delay_ms - link.jitter_ms, view


def test_shape_off_gives_the_plain_link_back(tmp_path):
    net = NetnsPair(f"gm{uuid.uuid4().hex[:8]}")
    try:
        net.up()
        link = LinkShape(40.0, 20.0, 0.0)
        net.shape(link)
        relay_pid = net.relay_pid
        assert net.ping(count=50)["rtt_ms"]["min"] >= 2.0 * (link.delay_ms - link.jitter_ms) - RTT_FLOOR_SLACK_MS
        net.shape_off()
        if relay_pid is not None:   # the relay stopped by its PID
            assert not os.path.exists(f"/proc/{relay_pid}")
        plain = net.ping(count=50)
        assert plain["loss"] == 0.0 and plain["rtt_ms"]["p50"] < PLAIN_RTT_MAX_MS, plain
    finally:
        net.down()
