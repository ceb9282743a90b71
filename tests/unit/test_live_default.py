"""The live commands' embedded default: one flyable field, shipped in the package; offline keeps the paper."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.config import DEFAULT_CONFIG, check_envelope, load_config, load_live_config
from vehicles.core.config import LIVE_DEFAULT_CONFIG

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]


def test_the_live_default_flies_under_the_ceiling():
    cfg = load_live_config()
    check_envelope(cfg)  # raises ConfigError for the paper's 2048 m root
    assert (cfg.region.length, cfg.region.width) == (360.0, 360.0)
    assert cfg.mission.mavs == 3
    root = cfg.z0 * 2 ** (cfg.tree.depth - 1)
    assert root + (cfg.mission.mavs - 1) * cfg.gcs.vertical_spacing_m <= cfg.gcs.ceiling_m
    assert cfg.gcs.wait_timeout_s >= 60, "time to start the vehicles in a second terminal"


def test_it_is_package_data_and_config_demo_toml_is_the_same_file():
    assert LIVE_DEFAULT_CONFIG.parent == ROOT / "vehicles" / "core", (
        "beside the shared config schema, shipped with it"
    )
    demo = ROOT / "config" / "demo.toml"
    assert demo.read_bytes() == LIVE_DEFAULT_CONFIG.read_bytes(), (
        "config/demo.toml must be the embedded default vehicles/core/live.toml (it is a link to it): "
        "apply a change to vehicles/core/live.toml"
    )
    assert load_config(demo) == load_live_config()


def test_package_data_lists_both_defaults():
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    shipped = data["tool"]["setuptools"]["package-data"]
    assert DEFAULT_CONFIG.name in shipped["gcs"]
    assert f"core/{LIVE_DEFAULT_CONFIG.name}" in shipped["vehicles"]


def test_offline_commands_keep_the_papers_setup():
    cfg = load_config()
    assert (cfg.region.length, cfg.tree.depth, cfg.mission.steps) == (4096.0, 5, 1000)
    assert (ROOT / "config" / "paper.toml").read_bytes() == DEFAULT_CONFIG.read_bytes()


def test_flags_still_override_the_live_default():
    cfg = load_live_config(None, {"mission.steps": 2}, {"mission.steps": "--steps"})
    assert cfg.mission.steps == 2
