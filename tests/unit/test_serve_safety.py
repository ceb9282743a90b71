"""Deconfliction and the flight envelope, as pure functions (the end-to-end tests check the real flight)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.config import check_envelope, load_config
from gcs.mission.deconflict import hover_points, min_clearance, slot_offsets, transition
from vehicles.core.config import CONFIG_DIR, ConfigError

pytestmark = pytest.mark.unit

DEMO = CONFIG_DIR / "demo.toml"


def _phase_positions(start: np.ndarray, end: np.ndarray, progress: np.ndarray) -> np.ndarray:
    """Each vehicle somewhere on its straight leg, at its own progress (vehicles are not in lockstep)."""
    return start + (end - start) * progress[:, None]


def test_demo_config_passes_the_envelope_and_paper_config_does_not():
    check_envelope(load_config(DEMO))
    with pytest.raises(ConfigError, match="ceiling"):
        check_envelope(load_config())  # the paper's 4 km field has its root at 2048 m


@pytest.mark.parametrize(
    "override,match",
    [
        ({"gcs.ceiling_m": 100.0}, "ceiling"),
        ({"gcs.min_altitude_m": 20.0}, "minimum"),
        ({"gcs.vertical_spacing_m": 7.0}, "interleave"),
        ({"gcs.separation_m": 5.0}, "separation"),
        ({"gcs.spread_m": 1.0}, "spread"),
        ({"gcs.setpoint_expiry_s": 0.3}, "expire"),
    ],
)
def test_unsafe_configs_are_refused_with_the_field_named(override, match):
    cfg = load_config(DEMO, override)
    with pytest.raises(ConfigError, match=match):
        check_envelope(cfg)


def test_setpoint_rate_below_4_hz_is_refused_at_load():
    with pytest.raises(ConfigError, match="gcs.setpoint_hz"):
        load_config(DEMO, {"gcs.setpoint_hz": 2.0})


def test_no_two_slots_share_an_altitude_or_a_point():
    cfg = load_config(DEMO)
    tree = cfg.tree_geometry()
    a = cfg.mission.mavs
    off = slot_offsets(a, cfg.gcs.spread_m, cfg.gcs.vertical_spacing_m)
    altitudes = [tree.altitude[k] + off[i, 2] for k in (0, 1, 5, 21) for i in range(a)]  # one node per level
    assert len(set(np.round(altitudes, 6))) == len(altitudes)
    same_node = hover_points(tree, [0] * a, range(a), off)
    assert min_clearance(same_node) >= cfg.gcs.separation_m


@pytest.mark.parametrize("seed", range(20))
def test_phased_transitions_keep_separation_whatever_the_speeds(seed):
    """Random plans (the planner may put everyone on one node), random per-vehicle progress."""
    cfg = load_config(DEMO)
    tree = cfg.tree_geometry()
    rng = np.random.default_rng(seed)
    a = cfg.mission.mavs
    off = slot_offsets(a, cfg.gcs.spread_m, cfg.gcs.vertical_spacing_m)
    nodes = rng.integers(0, tree.kappa, size=a)
    current = hover_points(tree, nodes, range(a), off)
    worst = np.inf
    for _ in range(10):
        options = tree.option_table[nodes]
        pick = rng.integers(0, tree.option_count[nodes])
        if rng.uniform() < 0.3:  # everyone to the same node
            pick[:] = 0
            options[:, 0] = options[0, 0]
        nodes = options[np.arange(a), pick]
        target = hover_points(tree, nodes, range(a), off)
        start = current
        for waypoint in transition(current, target):
            for _ in range(30):
                worst = min(worst, min_clearance(_phase_positions(start, waypoint, rng.uniform(size=a))))
            start = waypoint
        current = target
    assert worst >= cfg.gcs.separation_m - 1e-9


def test_straight_line_moves_would_collide_which_is_why_phases_exist():
    """The counter-example: two vehicles swapping nodes of one level fly level with each other."""
    cfg = load_config(DEMO)
    tree = cfg.tree_geometry()
    off = np.zeros((2, 3))  # no slots: what the paper's plan alone would command
    a, b = 1, 2  # two neighbours at depth 2
    start = hover_points(tree, [a, b], [0, 1], off)
    end = hover_points(tree, [b, a], [0, 1], off)
    mid = _phase_positions(start, end, np.array([0.5, 0.5]))
    assert min_clearance(mid) < cfg.gcs.separation_m


def test_transition_phases_climb_first_and_descend_last():
    current = np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 40.0]])
    target = np.array([[20.0, 0.0, 40.0], [60.0, 0.0, 10.0]])
    climb, across, descend = transition(current, target)
    assert np.allclose(climb, [[0, 0, 40], [50, 0, 40]])  # only the first climbs, in place
    assert np.allclose(across, [[20, 0, 40], [60, 0, 40]])  # horizontal at the higher altitude
    assert np.allclose(descend, target)


def test_demo_file_is_one_file_for_both_sides():
    text = Path(DEMO).read_text()
    for section in ("[origin]", "[emulator]", "[gcs]", "[region]", "[targets]"):
        assert section in text
