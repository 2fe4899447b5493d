"""One dial per pair of peers. With both sides of a pair dialling each other, a process frozen
past its lease (SIGSTOP) took the other's new link into its stale session on resuming, and the
trajectories it published never reached the MPCC again while both sides reported the link up
(Zenoh issue #2806; docs/faults.md, "Guidance frozen"). Every deployed placement must dial each
pair of services from one side only."""
from itertools import combinations

from common.placement import DEPLOY_DIR, load_placement


def _dials(connect: dict[str, tuple], listen: dict[str, tuple]) -> dict[frozenset, int]:
    """For each pair of names: how many of the two dial the other."""
    return {frozenset((a, b)): int(bool(set(connect[a]) & set(listen[b])))
            + int(bool(set(connect[b]) & set(listen[a])))
            for a, b in combinations(connect, 2)}


def test_every_deployed_placement_pair_dials_each_pair_once():
    pairs = [("robot.yaml", "laptop.yaml"), ("tmpc-robot.yaml", "tmpc-laptop.yaml"),
             ("ros2-robot.yaml", "laptop.yaml"), ("secure/robot.yaml", "secure/laptop.yaml"),
             ("secure/tmpc-robot.yaml", "secure/tmpc-laptop.yaml"), ("local.yaml",),
             ("tmpc-local.yaml",), ("ros2.yaml",), ("secure/local.yaml",)]
    for files in pairs:
        places = [load_placement(DEPLOY_DIR / f) for f in files]
        connect = {n: p.connect_for(n) for p in places for n in p.services}
        listen = {n: tuple(s.listen) for p in places for n, s in p.services.items()}
        counts = _dials(connect, listen)
        twice_or_never = {tuple(k): v for k, v in counts.items() if v != 1}
        assert set(counts.values()) == {1}, (files, twice_or_never)
