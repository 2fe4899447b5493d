"""Guidance config file, layering, import hygiene and the bench command."""
import argparse
import dataclasses
import pathlib

import pytest

from common.config import ConfigError
from services.guidance.config import DEFAULT_CONFIG_PATH, GuidanceConfig, load_config


def test_default_yaml_matches_dataclass_defaults():
    assert load_config() == GuidanceConfig()
    assert load_config().horizon_s == pytest.approx(6.0)        # N_PRM 120 x 0.05 s (Table I)


def test_overrides_are_validated():
    cfg = load_config(propagation=False, max_samples=10)
    assert cfg.propagation is False and cfg.max_samples == 10
    with pytest.raises(ConfigError, match="max_samples"):
        load_config(max_samples=-1)
    with pytest.raises(ConfigError, match="sampling"):
        load_config(sampling="sphere")
    with pytest.raises(ConfigError, match="no_such_field"):
        load_config(no_such_field=1)


def test_guidance_imports_no_transport():
    root = pathlib.Path(DEFAULT_CONFIG_PATH).parent
    for f in root.glob("*.py"):
        text = f.read_text()
        for banned in ("import zenoh", "from zenoh", "import msgpack", "from msgpack", "sys.path"):
            assert banned not in text, f"{f.name}: {banned}"


def test_bench_guidance_runs(capsys):
    from cli import bench_guidance

    parser = argparse.ArgumentParser()
    bench_guidance.add_arguments(parser, "guidance")
    args = parser.parse_args(["--scenarios", "headon-2", "--runs", "1", "--steps", "6",
                              "--set", "max_samples=20"])
    assert bench_guidance.run(args, "guidance") == 0
    out = capsys.readouterr().out
    assert "headon-2" in out and "p50" in out
    r = bench_guidance.run_scenario("random-4", 1, 0, 5, 1, load_config(max_samples=20))
    assert r["iterations"] == 4 and r["compute_ms"]["p50"] > 0
    assert set(r["stage_ms_p50"]) >= {"prm", "smoothing", "selection", "total"}


def test_config_fields_have_bounds_or_choices():
    for f in dataclasses.fields(GuidanceConfig):
        if f.type in ("int", "float"):
            assert "lo" in f.metadata, f.name
