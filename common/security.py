"""Who may publish what: the identities of a secure deployment and the one table of their rights,
turned into Zenoh's TLS and access-control settings (plain dicts; common/runtime/session.py puts
them into a zenoh.Config). No zenoh here.

Topology (docs/security.md): a mesh of peers with no router, where every session, each service
and each tool, enforces the whole table on what it receives (the `ingress` flow), matched on
the common name of the certificate that the other end of the link proved (mutual TLS). A
message reaches a service only over a link to that service, so nothing can go around the rules:
there is no router whose rules a peer that connects directly could bypass.

The table: `WRITERS` maps each relative key to the identities that may put (or delete) on it;
`SERVICE_KEYS` adds diag/<service> and alive/<service> (liveliness token) for each service, held
by that service alone. Any identity of the deployment may subscribe to and query anything under
the namespace (reading is protected from outsiders by TLS, not between identities). Everything
else is denied (default_permission: deny). A new key is one line in `WRITERS`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common import keys

# the services (each its own identity) and the identities of the tools
# (ros2_gateway: the ROS 2 gateway, pedestrians and goals from ROS 2; README "On a ROS 2 robot")
# T-MPC's planner workers (docs/tmpc.md), by the service names the placements give them: each
# may answer the MPCC's problems on tmpc/solve/<its name> only
WORKER_IDENTITIES = ("mpcc_worker", "mpcc_worker_a", "mpcc_worker_b", "mpcc_worker_robot",
                     "mpcc_worker_laptop")
SERVICE_IDENTITIES = ("robot_bridge", "predictor", "guidance", "mpcc", "ros2_gateway",
                      *WORKER_IDENTITIES)
DETECTOR = "detector"      # whoever publishes detections (a perception node, gmpcc inject)
OPERATOR = "operator"      # whoever gives missions (gmpcc go, gmpcc cancel)
OBSERVER = "observer"      # read-only tools (monitor, echo, hz, status)
IDENTITIES = (*SERVICE_IDENTITIES, DETECTOR, OPERATOR, OBSERVER)
# what the world of a demo or a test publishes as: the detections, and the mission it gives
HARNESS_IDENTITIES = (DETECTOR, OPERATOR)

# mission keys: given (and cancelled) by the operator, the status by the bridge
MISSION_GOAL = keys.MISSION_GOAL
MISSION_STATUS = keys.MISSION_STATUS

# relative key -> the identities that may put or delete on it (nobody else may)
WRITERS: dict[str, tuple[str, ...]] = {
    keys.ROBOT_CMD: ("mpcc",),
    keys.MPCC_PLAN: ("mpcc",),
    keys.ROBOT_STATE: ("robot_bridge",),
    keys.PATH_REFERENCE: ("robot_bridge",),
    keys.PEDS_PREDICTIONS: ("predictor",),
    keys.PEDS_DETECTIONS: (DETECTOR, "ros2_gateway"),
    keys.GUIDANCE_TRAJECTORIES: ("guidance",),
    MISSION_GOAL: (OPERATOR, "ros2_gateway"),
    MISSION_STATUS: ("robot_bridge",),
}

# Zenoh's access-control message kinds (1.10)
WRITE_MESSAGES = ("put", "delete")
TOKEN_MESSAGES = ("liveliness_token",)
# a reply is allowed only where its key says who answers: a token's on its holder's alive key,
# a planner worker's on its own tmpc/solve/<name> (so no worker answers in another's name)
READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query",
                 "query")
ALL_MESSAGES = (*WRITE_MESSAGES, *TOKEN_MESSAGES, *READ_MESSAGES, "declare_queryable", "reply")


def diag_key(service: str) -> str:
    return f"{keys.DIAG_PREFIX}/{service}"


def alive_key(service: str) -> str:
    return f"{keys.ALIVE_PREFIX}/{service}"


def write_table() -> dict[str, tuple[str, ...]]:
    """Every relative key an identity may put on, with its writers: `WRITERS` and each
    service's diag/<service>."""
    table = dict(WRITERS)
    for service in SERVICE_IDENTITIES:
        table[diag_key(service)] = (service,)
    return table


def token_table() -> dict[str, tuple[str, ...]]:
    """Liveliness tokens: alive/<service> only by that service."""
    return {alive_key(s): (s,) for s in SERVICE_IDENTITIES}


def writers(relative_key: str) -> tuple[str, ...]:
    """The identities the table lets put on `relative_key`."""
    return write_table().get(relative_key, ())


def may_put(identity: str, relative_key: str) -> bool:
    """True if the table lets `identity` put on `relative_key`."""
    return identity in writers(relative_key)


def access_control(namespace: str) -> dict:
    """Zenoh `access_control` settings enforcing the table under `namespace` (default deny)."""
    ns = namespace.rstrip("/")
    rules, policies = [], []
    by_writers: dict[tuple[str, ...], list[str]] = {}
    for rel, writers in write_table().items():
        by_writers.setdefault(tuple(writers), []).append(keys.key(ns, rel))
    for i, (writers, exprs) in enumerate(sorted(by_writers.items())):
        rule_id = f"put-{i}"
        rules.append({"id": rule_id, "permission": "allow", "flows": ["ingress"],
                      "messages": list(WRITE_MESSAGES), "key_exprs": sorted(exprs)})
        policies.append({"rules": [rule_id], "subjects": list(writers)})
    for rel, holders in token_table().items():
        rule_id = f"token-{rel.rsplit('/', 1)[1]}"
        # a token is also announced in the replies to liveliness queries
        rules.append({"id": rule_id, "permission": "allow", "flows": ["ingress"],
                      "messages": [*TOKEN_MESSAGES, "reply"], "key_exprs": [keys.key(ns, rel)]})
        policies.append({"rules": [rule_id], "subjects": list(holders)})
    for worker in WORKER_IDENTITIES:
        # a worker's queryable and its answers, on its own key
        rule_id = f"answer-{worker}"
        rules.append({"id": rule_id, "permission": "allow", "flows": ["ingress"],
                      "messages": ["declare_queryable", "reply"],
                      "key_exprs": [keys.key(ns, f"{keys.TMPC_SOLVE}/{worker}")]})
        policies.append({"rules": [rule_id], "subjects": [worker]})
    rules.append({"id": "read", "permission": "allow", "flows": ["ingress"],
                  "messages": list(READ_MESSAGES), "key_exprs": [f"{ns}/**"]})
    # what this session sends: its own messages, checked where they arrive
    rules.append({"id": "send", "permission": "allow", "flows": ["egress"],
                  "messages": list(ALL_MESSAGES), "key_exprs": [f"{ns}/**"]})
    policies.append({"rules": ["read", "send"], "subjects": list(IDENTITIES)})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": ident, "cert_common_names": [ident]} for ident in IDENTITIES],
            "policies": policies}


@dataclass(frozen=True)
class Identity:
    """The certificates folder and the identity a session proves itself with."""

    certs_dir: str
    name: str

    def check(self):
        """The identity's files, checked (CertificateError names the file and the reason)."""
        from common.certs import check_identity   # cryptography only for secure sessions

        return check_identity(self.certs_dir, self.name)


def tls_settings(identity: Identity) -> dict:
    """Zenoh settings of a TLS-only session proving `identity`: mutual TLS against the
    deployment's CA, the peer's name checked against its certificate, no plain links, no
    scouting (every endpoint is explicit), links closed when a certificate expires."""
    files = identity.check()
    cert, key, ca = (str(Path(p).resolve()) for p in (files.cert, files.key, files.ca))
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": {
            "root_ca_certificate": ca,
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key,
            "enable_mtls": True, "verify_name_on_connect": True,
            "close_link_on_expiration": True,
        },
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }
