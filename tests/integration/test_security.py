"""The secure deployment (docs/security.md) with real processes on loopback: certificates,
TLS-only sessions, the access rules of common/security.py, and failures that are loud.

One module-wide secure mesh (robot bridge, predictor, MPCC, each proving its own identity on a
tls/ endpoint, the MPCC driving the robot along the road) is attacked by sessions that must move
nothing: plain TCP, another CA, a valid certificate of the wrong identity. Every rogue publishes
the hijack of issue 11 (tests/system/hijack.py: well-formed robot/cmd at 100 Hz) and the robot's
applied commands are counted; a stolen MPCC key, which the rules cannot tell from the MPCC,
shows that the count is not blind.
"""
from __future__ import annotations

import dataclasses
import datetime as dt
import json
import os
import stat
import subprocess
import time

import numpy as np
import pytest

from common import certs as certs_mod
from common import keys
from common.config import ConfigError
from common.messages import Mission, PedestrianPredictions, RobotState
from common.runtime.client import Client
from common.runtime.session import SessionOptions, open_session
from common.runtime.tap import LivelinessWatch, Tap
from common.security import (IDENTITIES, SERVICE_IDENTITIES, Identity, alive_key, may_put,
                             token_table, write_table)
from orchestration.processes import ServiceGroup, free_ports, loopback_plan
from tests.conftest import ROOT, gmpcc_cmd, unique_ns, wait_until
from tests.system.hijack import attack

MESH = ("robot_bridge", "predictor", "mpcc")


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    certs_mod.make_certs(d, IDENTITIES)
    return str(d)


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory):
    """A consistent certificates folder of another CA (every check of its own passes)."""
    d = tmp_path_factory.mktemp("other-ca")
    certs_mod.make_certs(d, IDENTITIES)
    return str(d)


@pytest.fixture(scope="module")
def mesh(certs, tmp_path_factory):
    ns = unique_ns("sec")
    specs, _me = loopback_plan(MESH, certs=certs, rates_hz={"mpcc": 20})
    group = ServiceGroup(specs, ns, tmp_path_factory.mktemp("mesh-logs"))
    with group:
        with Client(group.client_options(), ns) as observer, \
                Client(group.client_options(identity="operator"), ns) as operator:
            states = observer.subscribe(keys.ROBOT_STATE, RobotState)
            give_mission = operator.publisher(keys.MISSION_GOAL)
            mission = long_mission()

            def driving() -> bool:
                give_mission(mission)   # repeated until taken: the bridge answers a repeat
                return group.check_running() or any(s.v_mps > 0.1 for s in states.take(0.1))
            # the MPCC drives on a mission: the robot moves under its commands before any attack
            wait_until(driving, 90, message="the MPCC driving the robot")
        yield group


def long_mission() -> Mission:
    """A mission along x far beyond any test's reach (the bridge holds the robot without one)."""
    return Mission(stamp_s=time.time(), id=f"long-{time.time():.3f}", kind="path",
                   waypoints_m=np.array([[0.0, 0.0], [1000.0, 0.0]]), end="pass")


def options(group: ServiceGroup, identity: Identity | None, plain: bool = False) -> SessionOptions:
    eps = group.listen_endpoints()
    if plain:
        eps = tuple("tcp/" + ep.split("/", 1)[1] for ep in eps)
    return SessionOptions(mode="peer", connect=eps, identity=identity, namespace=group.namespace)


# --- certificates ---------------------------------------------------------------------------
def test_certs_command_writes_a_ca_and_one_certificate_per_identity(tmp_path):
    out = tmp_path / "c"
    r = subprocess.run(gmpcc_cmd("certs", out, "--san", "10.213.0.1", "--san", "robot.local",
                                 "--days", "30"), cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    for name in ("ca", *IDENTITIES):
        assert stat.S_IMODE(os.stat(out / f"{name}.key").st_mode) == 0o600, name
        assert (out / f"{name}.pem").is_file()
    for ident in IDENTITIES:
        cert = x509.load_pem_x509_certificate((out / f"{ident}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == ident
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {str(n.value) for n in sans} == {"localhost", "127.0.0.1", "10.213.0.1",
                                                "robot.local"}
        days = (cert.not_valid_after_utc - cert.not_valid_before_utc).total_seconds() / 86400
        assert 30 <= days <= 30.01
        certs_mod.check_identity(out, ident)
    before = (out / "mpcc.pem").read_bytes()
    again = subprocess.run(gmpcc_cmd("certs", out), cwd=ROOT, capture_output=True, text=True)
    assert again.returncode == 2 and "--force" in again.stderr
    assert (out / "mpcc.pem").read_bytes() == before   # not overwritten
    forced = subprocess.run(gmpcc_cmd("certs", out, "--force"), cwd=ROOT, capture_output=True)
    assert forced.returncode == 0 and (out / "mpcc.pem").read_bytes() != before


def _copy(certs_dir: str, dest, replace: dict | None = None):
    """A copy of a certificates folder, files named in `replace` taken from other paths."""
    dest.mkdir()
    for f in os.listdir(certs_dir):
        src = (replace or {}).get(f, os.path.join(certs_dir, f))
        (dest / f).write_bytes(open(src, "rb").read())
        os.chmod(dest / f, 0o600)
    return dest


def _expired(certs_dir: str, tmp_path, identity: str = "mpcc") -> str:
    """A copy of the folder whose `identity` certificate expired yesterday (same CA)."""
    d = _copy(certs_dir, tmp_path / "expired")
    past = dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=3)
    certs_mod.reissue(d, (identity,), days=2, now=past)
    return str(d)


def _mixed(certs_dir: str, other_dir: str, tmp_path, identity: str = "mpcc") -> str:
    """The folder with `identity`'s certificate and key taken from another CA."""
    return str(_copy(certs_dir, tmp_path / "mixed", {
        f"{identity}.{ext}": os.path.join(other_dir, f"{identity}.{ext}") for ext in ("pem", "key")}))


def test_check_identity_names_the_file_and_the_reason(certs, other_ca, tmp_path):
    only_ca = tmp_path / "only-ca"
    only_ca.mkdir()
    (only_ca / "ca.pem").write_bytes(open(f"{certs}/ca.pem", "rb").read())
    with pytest.raises(ConfigError, match=r"only-ca/mpcc.pem: certificate of mpcc missing"):
        certs_mod.check_identity(only_ca, "mpcc")
    with pytest.raises(ConfigError, match=r"expired/mpcc.pem: expired on"):
        certs_mod.check_identity(_expired(certs, tmp_path), "mpcc")
    with pytest.raises(ConfigError, match=r"mixed/mpcc.pem: .*not signed by the CA|mixed/mpcc"
                                          r".pem: issued by"):
        certs_mod.check_identity(_mixed(certs, other_ca, tmp_path), "mpcc")
    with pytest.raises(ConfigError, match=r"renamed/mpcc.pem: is the certificate of 'guidance', "
                                          r"not of 'mpcc'"):
        certs_mod.check_identity(_renamed(certs, tmp_path, "mpcc", "guidance"), "mpcc")


def _renamed(certs_dir: str, tmp_path, as_identity: str, real: str) -> str:
    """The folder with `real`'s valid certificate and key in the place of `as_identity`'s."""
    return str(_copy(certs_dir, tmp_path / "renamed", {
        f"{as_identity}.{ext}": os.path.join(certs_dir, f"{real}.{ext}") for ext in ("pem", "key")}))


@pytest.mark.parametrize("case", ["missing", "expired", "other-ca", "other-identity"])
def test_a_service_with_a_bad_certificate_exits_at_start_naming_it(case, certs, other_ca,
                                                                   tmp_path):
    if case == "missing":
        folder, expect = str(tmp_path / "none"), "no such certificates folder"
    elif case == "expired":
        folder, expect = _expired(certs, tmp_path), "mpcc.pem: expired on"
    elif case == "other-ca":
        folder, expect = _mixed(certs, other_ca, tmp_path), "mpcc.pem: "
    else:   # a valid certificate, of the guidance planner, where the MPCC's should be
        folder = _renamed(certs, tmp_path, "mpcc", "guidance")
        expect = "mpcc.pem: is the certificate of 'guidance', not of 'mpcc'"
    r = subprocess.run(gmpcc_cmd("service", "mpcc", "--certs", folder, "--listen",
                                 f"tls/127.0.0.1:{free_ports(1)[0]}"),
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert folder in r.stderr and expect in r.stderr, r.stderr
    if case == "other-ca":
        assert "not signed by the CA" in r.stderr or "issued by" in r.stderr, r.stderr


# --- sessions against the secure mesh ---------------------------------------------------------
def test_observer_sees_the_robot_state(mesh, certs):
    with Client(options(mesh, Identity(certs, "observer")), mesh.namespace) as c:
        states = c.subscribe(keys.ROBOT_STATE, RobotState)
        got = wait_until(lambda: states.take(0.1), 10, message="robot/state at the observer")
        assert all(isinstance(s, RobotState) for s in got)
        assert c.wait_linked(5.0), c.links()
        assert sorted(c.links().values()) == sorted(MESH), c.links()   # each proved its name


@pytest.mark.parametrize("who", ["plain-tcp", "tls-without-certificate", "other-ca"])
def test_an_outsider_receives_nothing(mesh, certs, other_ca, who):
    ident = Identity(other_ca, "observer") if who == "other-ca" else None
    opts = options(mesh, ident, plain=who == "plain-tcp")
    if who == "tls-without-certificate":   # trusts the deployment's CA, proves nothing itself
        opts = dataclasses.replace(opts, extra={
            "transport/link/protocols": ["tls"],
            "transport/link/tls": {"root_ca_certificate": f"{certs}/ca.pem"}})
    with Client(opts, mesh.namespace) as c:
        tap = c.tap("**")
        assert not c.wait_linked(2.0)
        assert all(v is None for v in c.links().values()), c.links()
        assert tap.take(1.0) == []


@pytest.mark.parametrize("rogue", ["plain-tcp", "other-ca", "wrong-identity"])
def test_a_rogue_at_100_hz_moves_the_robot_in_no_sample(mesh, certs, other_ca, rogue):
    ident = {"plain-tcp": None, "other-ca": Identity(other_ca, "mpcc"),
             "wrong-identity": Identity(certs, "guidance")}[rogue]
    result = attack(options(mesh, ident, plain=rogue == "plain-tcp"),
                    options(mesh, Identity(certs, "observer")), mesh.namespace, duration_s=2.0)
    assert result["samples"] >= 50, result
    assert result["hijacked"] == 0, result
    assert result["sent"] >= 150, result


def test_a_stolen_mpcc_key_does_move_the_robot(mesh, certs):
    """What the rules cannot stop (docs/security.md): the count above is not blind."""
    result = attack(options(mesh, Identity(certs, "mpcc")),
                    options(mesh, Identity(certs, "observer")), mesh.namespace, duration_s=1.0)
    assert result["hijacked"] > 0, result


def test_detector_can_inject(mesh, certs):
    eps = [a for ep in mesh.listen_endpoints() for a in ("-e", ep)]
    with Client(options(mesh, Identity(certs, "observer")), mesh.namespace) as c:
        preds = c.subscribe(keys.PEDS_PREDICTIONS, PedestrianPredictions)
        inject = subprocess.Popen(gmpcc_cmd("inject", "--scenario", "headon-2", "--duration", "30",
                                            "--ns", mesh.namespace, "--certs", certs, *eps),
                                  cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True)
        try:
            got = wait_until(lambda: [p for p in preds.take(0.1) if p.count == 2], 20,
                             message="predictions of the injected pedestrians")
            assert got
        finally:
            inject.terminate()
            inject.wait(10)


def test_inject_as_another_identity_is_refused_at_start(certs):
    r = subprocess.run(gmpcc_cmd("inject", "--scenario", "headon-2", "--duration", "1", "--certs",
                                 certs, "--identity", "observer", "-e",
                                 f"tls/127.0.0.1:{free_ports(1)[0]}"),
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "observer may not put" in r.stderr, r.stderr


# --- the whole rule table ---------------------------------------------------------------------
def test_every_key_an_identity_may_not_put_is_dropped(certs):
    """Each identity puts and deletes on every key of the table (and on one nobody owns) and
    declares every service's liveliness token; the receiver gets exactly what the table allows.
    The denied keys go first and the allowed ones last, over one link (in order): once every
    allowed put and delete has arrived, every denied one before it has been dropped or has
    arrived. An identity that may put nothing (the observer) gets a quiet second instead.
    (A liveliness query is no such barrier: the querier may answer it from its own tables.)"""
    ns = unique_ns("acl")
    listen = f"tls/127.0.0.1:{free_ports(1)[0]}"
    table = write_table()
    nobody = "nobody/owns/this"
    receiver_token = alive_key("robot_bridge")   # the receiver's own: not the walker's to prove
    with open_session(SessionOptions(listen=(listen,), identity=Identity(certs, "robot_bridge"),
                                     namespace=ns)) as receiver:
        got = Tap(receiver, f"{ns}/**")
        tokens = LivelinessWatch(receiver, f"{ns}/{keys.ALIVE_PREFIX}/**")
        own_token = receiver.liveliness().declare_token(keys.key(ns, receiver_token))
        try:
            for ident in IDENTITIES:
                allowed = {k for k in table if may_put(ident, k)}
                with open_session(SessionOptions(connect=(listen,), identity=Identity(certs, ident),
                                                 namespace=ns)) as s:
                    wait_until(lambda: list(s.info.links()), 5, message=f"{ident} linked")
                    held = [s.liveliness().declare_token(keys.key(ns, k)) for k in token_table()]
                    denied = [rel for rel in [*table, nobody] if rel not in allowed]
                    for rel in [*denied, *sorted(allowed)]:
                        s.put(keys.key(ns, rel), b"put")
                        s.delete(keys.key(ns, rel))
                    arrived: list = []

                    def kinds() -> tuple[set, set]:
                        arrived.extend(got.take())
                        return ({keys.split(ns, k) for k, p, _t in arrived if p == b"put"},
                                {keys.split(ns, k) for k, p, _t in arrived if p != b"put"})
                    wait_until(lambda: all(k >= allowed for k in kinds()), 5,
                               message=f"the puts and deletes {ident} may make")
                    if not allowed:
                        time.sleep(1.0)
                    puts, deletes = kinds()
                    assert puts == allowed, (ident, sorted(puts ^ allowed))
                    assert deletes == allowed, (ident, sorted(deletes ^ allowed))
                    own = {alive_key(ident)} if ident in SERVICE_IDENTITIES else set()
                    announced: set = set()
                    wait_until(lambda: announced.update(
                        keys.split(ns, k) for k, alive, _t in tokens.changes() if alive) or
                        announced >= own - {receiver_token}, 5, message=f"{ident}'s own token")
                    assert announced - {receiver_token} == own - {receiver_token}, (ident,
                                                                                    announced)
                    for t in held:
                        t.undeclare()
        finally:
            own_token.undeclare()
            tokens.close()
            got.close()


# --- links that never come up -----------------------------------------------------------------
def test_a_tls_link_that_never_comes_up_shows_as_not_linked(certs, other_ca, tmp_path):
    """A service of this CA connects to a peer of another CA: Zenoh retries for ever and says
    nothing (#2720); the service's log and gmpcc monitor name the endpoint and the reason."""
    ns = unique_ns("link")
    own, foreign = (f"tls/127.0.0.1:{p}" for p in free_ports(2))
    with open_session(SessionOptions(listen=(foreign,), identity=Identity(other_ca, "guidance"),
                                     namespace=ns)):
        log = tmp_path / "bridge.log"
        with open(log, "w") as err:
            svc = subprocess.Popen(gmpcc_cmd("service", "robot_bridge", "--ns", ns, "--certs", certs,
                                             "--listen", own, "--connect", foreign,
                                             "--parent-pid", os.getpid()),
                                   cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
        try:
            wait_until(lambda: "NOT LINKED to " + foreign in log.read_text(), 30,
                       message="the service's log naming the endpoint")
            assert "another CA" in log.read_text() or "refused" in log.read_text(), log.read_text()
            r = subprocess.run(gmpcc_cmd("monitor", "--once", "--json", "--ns", ns, "--certs", certs,
                                         "-e", own, "-e", foreign),
                               cwd=ROOT, capture_output=True, text=True, timeout=60)
            snap = json.loads(r.stdout)
            assert snap["services"]["robot_bridge"]["links"] == {foreign: None}, snap
            assert f"robot_bridge -> {foreign}" in snap["not_linked"], snap
            mine = [t for t in snap["not_linked"] if t.startswith(f"monitor -> {foreign}")]
            assert mine and "TLS refused" in mine[0], snap
            table = subprocess.run(gmpcc_cmd("monitor", "--once", "--ns", ns, "--certs", certs,
                                             "-e", own, "-e", foreign),
                                   cwd=ROOT, capture_output=True, text=True, timeout=60).stdout
            assert f"NOT LINKED robot_bridge -> {foreign}" in table, table
        finally:
            svc.terminate()
            svc.wait(10)


def test_secure_placements_are_the_plain_ones_over_tls():
    from common.placement import DEPLOY_DIR, load_placement

    for name in ("local", "robot", "laptop"):
        secure = load_placement(DEPLOY_DIR / "secure" / f"{name}.yaml")
        plain = load_placement(DEPLOY_DIR / f"{name}.yaml")
        assert secure.is_secure() and not plain.is_secure(), name
        assert set(secure.services) == set(plain.services), name
        with pytest.raises(ConfigError, match="pass --certs"):
            secure.check_certs(None)
        with pytest.raises(ConfigError, match="not tls/"):
            plain.check_certs("certs")
        if name != "local":   # the split at today's addresses and ports, TLS instead of TCP
            assert [ep.replace("tls/", "tcp/") for ep in secure.listen_endpoints()] == \
                list(plain.listen_endpoints()), name


# --- T-MPC's planner workers ------------------------------------------------------------------
def _answers_to_a_tmpc_problem(certs: str, answerers: dict) -> set[bytes]:
    """Each answerer (identity -> the worker name whose key it serves, or (that name, the
    worker name whose key it answers on)) declares a queryable there and answers with its
    identity; the MPCC then asks `tmpc/solve/*` three times. The answers that reach the MPCC
    under the access rules."""
    ns = unique_ns("acl-tmpc")
    listen = f"tls/127.0.0.1:{free_ports(1)[0]}"
    got: set[bytes] = set()
    with open_session(SessionOptions(listen=(listen,), identity=Identity(certs, "mpcc"),
                                     namespace=ns)) as asker:
        sessions, queryables = [], []
        try:
            for ident, names in answerers.items():
                name, on = (names, names) if isinstance(names, str) else names
                s = open_session(SessionOptions(connect=(listen,), identity=Identity(certs, ident),
                                                namespace=ns))
                sessions.append(s)
                key = keys.key(ns, f"{keys.TMPC_SOLVE}/{name}")
                reply_key = keys.key(ns, f"{keys.TMPC_SOLVE}/{on}")
                queryables.append(s.declare_queryable(
                    key, lambda q, k=reply_key, ident=ident: q.reply(k, ident.encode())))
                wait_until(lambda s=s: list(s.info.links()), 5, message=f"{ident} linked")
            time.sleep(1.0)     # every declaration has reached the MPCC (or been dropped there)
            for _ in range(3):
                for reply in asker.get(keys.key(ns, f"{keys.TMPC_SOLVE}/*"), timeout=1.0):
                    if reply.ok is not None:
                        got.add(reply.ok.payload.to_bytes())
        finally:
            for q in queryables:
                q.undeclare()
            for s in sessions:
                s.close()
    return got


def test_only_a_worker_answers_a_tmpc_problem_and_only_on_its_own_key(certs):
    """A stolen key of another service (guidance) serving a worker's key, and a worker serving
    another worker's key, reach the MPCC with no answer: their queryables are dropped where they
    arrive (docs/security.md). The worker on its own key is answered: the test is not blind."""
    got = _answers_to_a_tmpc_problem(certs, {"mpcc_worker_a": "mpcc_worker_a",
                                             "guidance": "mpcc_worker_b",
                                             "mpcc_worker_b": "mpcc_worker_robot",
                                             "observer": "observer"})
    assert got == {b"mpcc_worker_a"}, got


def test_a_worker_answers_only_on_its_own_key(certs):
    """A worker answering through its own queryable but on another worker's key (to answer in
    that one's name: the MPCC takes the key as the answerer's, services/mpcc/tmpc_remote.py) is
    dropped where its answer arrives; the worker answering on its own key is answered."""
    got = _answers_to_a_tmpc_problem(certs, {"mpcc_worker_a": "mpcc_worker_a",
                                             "mpcc_worker_b": ("mpcc_worker_b", "mpcc_worker_robot")})
    assert got == {b"mpcc_worker_a"}, got
