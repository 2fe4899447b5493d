"""The ORCA baseline (optional pyrvo): deterministic, avoids a head-on pair, clear error if absent."""
import pytest

from sim.lockstep import LockstepSim, run_once
from sim.scenarios import load_scenario


def test_orca_deterministic_and_avoids_headon():
    pytest.importorskip("pyrvo")
    sim = LockstepSim(load_scenario("headon-2"), "orca")
    a = sim.run(0).record
    LockstepSim(load_scenario("random-16"), "orca", planners=sim.planners).run(1)
    b = sim.run(0).record
    assert (a.duration_s, a.min_clearance_m) == (b.duration_s, b.min_clearance_m)
    assert a.outcome == "success" and not a.collided


def test_orca_missing_package_is_a_clear_error(monkeypatch):
    import builtins

    from common.registry import MethodUnavailable
    real_import = builtins.__import__

    def no_pyrvo(name, *args, **kwargs):
        if name == "pyrvo":
            raise ImportError("no pyrvo")
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_pyrvo)
    monkeypatch.delitem(__import__("sys").modules, "pyrvo", raising=False)
    with pytest.raises(MethodUnavailable, match="pip install --no-deps pyrvo"):
        run_once(load_scenario("random-4"), "orca", 0)
