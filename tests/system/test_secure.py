"""The secure deployment end to end (docs/security.md, slow: real time):

- the hijack of issue 11 (a rogue robot/cmd at 100 Hz, tests/system/hijack.py) against
  `gmpcc launch deploy/secure/local.yaml --certs DIR` with pedestrians injected: the robot moves
  in no sample; against deploy/local.yaml, as measured on main, it is held in most;
- `gmpcc demo --secure` passes headon-2 with guidance without collision, as the plain demo does;
- the secure robot/laptop split in the two network namespaces of deploy/netns.sh (root only)
  passes headon-2 with guidance crossing the TLS link.

The placements are copies with fresh ports and namespaces, so that a launch on this machine is
never disturbed; everything else is the files' own.
"""
from __future__ import annotations

import re
import subprocess
import threading

import pytest
import yaml

from common import keys
from common.config import WorldConfig
from common.certs import make_certs
from common.messages import PedestrianPredictions
from common.placement import DEPLOY_DIR, load_placement
from common.runtime.client import Client
from common.runtime.session import SessionOptions
from common.security import IDENTITIES, Identity
from orchestration.processes import free_ports
from tests.conftest import ROOT, gmpcc_cmd, unique_ns, wait_until
from tests.system.demo_helpers import read_json, run_gmpcc
from tests.system.hijack import attack
from tests.system.netns_run import SplitRun, have_netns
from tests.system.test_demo import _check_common

SECURE_DIR = DEPLOY_DIR / "secure"
ATTACK_S = 3.2   # issue 11's window: 160 robot states at 50 Hz


def fresh_copy(src, tmp_path, ns: str) -> str:
    """The placement with fresh loopback ports, this namespace and absolute config paths."""
    place = load_placement(src)
    data = yaml.safe_load(open(src).read())
    data["namespace"] = ns
    ports = iter(free_ports(len(data["services"])))
    for name, svc in data["services"].items():
        scheme = svc["listen"][0].split("/", 1)[0]
        svc["listen"] = [f"{scheme}/127.0.0.1:{next(ports)}"]
        if svc.get("config"):
            svc["config"] = place.resolve(svc["config"])
    path = tmp_path / f"{ns}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


class Launched:
    """`gmpcc launch FILE [--certs DIR]` and `gmpcc inject` for a placement, stopped by PID."""

    def __init__(self, procs, placement: str, certs: str | None):
        self.placement = load_placement(placement)
        extra = ["--certs", certs] if certs else []
        self.launch = procs.start("launch", placement, *extra, name="launch",
                                  stdout=subprocess.PIPE)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(self.launch.stdout), daemon=True).start()
        eps = [a for ep in self.placement.listen_endpoints() for a in ("-e", ep)]
        self.inject = procs.start("inject", "--scenario", "headon-2", "--duration", "120",
                                  "--ns", self.placement.namespace, *eps, *extra, name="inject")
        # the robot moves only on a mission: a long one along the road, given as the operator
        self.go = procs.start("go", "--to", "1000,0", "--end", "pass", "--ns",
                              self.placement.namespace, *eps, *extra, name="go")

    def options(self, identity: Identity | None, plain: bool = False) -> SessionOptions:
        eps = self.placement.listen_endpoints()
        if plain:
            eps = tuple("tcp/" + ep.split("/", 1)[1] for ep in eps)
        return SessionOptions(connect=eps, identity=identity, namespace=self.placement.namespace)


def _driving_among_pedestrians(run: Launched, observer: SessionOptions) -> None:
    """Wait until all four services run and the predictor tracks the injected pedestrians."""
    with Client(observer, run.placement.namespace) as c:
        preds = c.subscribe(keys.PEDS_PREDICTIONS, PedestrianPredictions)
        wait_until(lambda: run.launch.poll() is None and any(p.count == 2 for p in preds.take(0.1)),
                   120, message="predictions of the injected pedestrians")
    assert sum(bool(re.match(r"launch: started", ln)) for ln in run.lines) == 4, run.lines


def test_the_hijack_moves_the_secure_launch_in_no_sample(procs, tmp_path):
    certs = str(tmp_path / "certs")
    make_certs(certs, IDENTITIES)
    run = Launched(procs, fresh_copy(SECURE_DIR / "local.yaml", tmp_path, unique_ns("hj")), certs)
    observer = run.options(Identity(certs, "observer"))
    _driving_among_pedestrians(run, observer)
    results = {who: attack(run.options(ident, plain=ident is None), observer,
                           run.placement.namespace, duration_s=ATTACK_S)
               for who, ident in (("plain-tcp", None), ("guidance", Identity(certs, "guidance")))}
    print(f"\nhijack against deploy/secure/local.yaml: {results}")
    for who, r in results.items():
        assert r["samples"] >= 100 and r["sent"] >= 250, (who, r)
        assert r["hijacked"] == 0, (who, r)


def test_the_hijack_holds_the_plain_launch(procs, tmp_path):
    """The baseline of issue 11: without TLS and the rules anyone on the network drives: the
    rogue's command holds the robot and turns it off the MPCC's line, until the bridge's safety
    layer (issue 12) slows it at the road's edge, which it keeps the robot inside."""
    run = Launched(procs, fresh_copy(DEPLOY_DIR / "local.yaml", tmp_path, unique_ns("hj")), None)
    observer = run.options(None)
    _driving_among_pedestrians(run, observer)
    r = attack(observer, observer, run.placement.namespace, duration_s=ATTACK_S)
    print(f"\nhijack against deploy/local.yaml: {r}")
    # the rogue's share of the samples ends when the robot reaches the road's edge and the safety
    # layer slows it, so it depends on the run's timing: the lateral excursion below is what
    # shows the rogue drove
    assert r["hijacked"] >= 0.1 * r["samples"], r
    assert r["lateral_max_m"] >= 2.0, r                  # driven off the MPCC's line ...
    assert r["lateral_max_m"] + WorldConfig().robot.radius_m <= 0.5 * WorldConfig().road_width_m, r


def test_demo_secure_headon2(tmp_path):
    code, out, err = run_gmpcc(tmp_path, "demo", "--secure", "--json", str(tmp_path / "d.json"))
    doc = read_json(tmp_path / "d.json")
    _check_common(code, out, err, doc)
    assert doc["scenario"] == "headon-2" and doc["method"] == "guidance"
    assert 8.0 < doc["task_duration_s"]["mean"] < 20.0
    assert "tls/127.0.0.1:" in err and "--certs" in err   # the monitor hint


@pytest.mark.skipif(not have_netns(), reason="needs root and ip netns")
def test_secure_split_in_two_namespaces(tmp_path):
    certs = str(tmp_path / "certs")
    make_certs(certs, IDENTITIES, sans=("10.213.0.1", "10.213.0.2"))
    run = SplitRun(tmp_path, "headon-2", 1, robot_placement=SECURE_DIR / "robot.yaml",
                   laptop_placement=SECURE_DIR / "laptop.yaml", certs=certs)
    try:
        assert run.robot.is_secure() and run.laptop.is_secure()
        t0 = run.start()
        run.wait(lambda: run.observer().done, 45.0, "the end of the run")
        obs = run.observer()
        assert obs.outcome == "success", run.summary()
        assert obs.collision_checks == 0, f"collision at t={obs.first_collision_s}: {run.summary()}"
        plans = run.log.after("plan", t0)
        guided = sum(p["m"] == "guidance" for p in plans)
        assert guided >= 0.8 * len(plans), run.summary()   # guidance crossed the TLS link
        print(f"\nsecure split: {obs.outcome} in {obs.duration_s:.2f} s, min clearance "
              f"{obs.min_clearance_m:.3f} m, {guided}/{len(plans)} plans following guidance")
    finally:
        run.close()


def test_bench_transport_secure_measures_tls_beside_tcp(tmp_path):
    out = tmp_path / "t.json"
    r = subprocess.run(gmpcc_cmd("bench", "transport", "--secure", "--samples", "300", "--json",
                                 out), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = read_json(out)
    for label, res in doc["results"].items():
        tls = res["tls"]
        assert res["one_hop"]["p50_us"] > 0 and tls["one_hop"]["p50_us"] > 0, label
        assert tls["ratio_p50"] == pytest.approx(tls["one_hop"]["p50_us"]
                                                 / res["one_hop"]["p50_us"], rel=1e-2)
        assert "ratio_p99" in tls
    assert "TLS one hop p50" in r.stdout and "TCP one hop p50" in r.stdout
