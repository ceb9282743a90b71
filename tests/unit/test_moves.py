"""A move as a per-vehicle phase machine (gcs/mission/moves.py), on its own."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.config import load_config
from gcs.mission.moves import Move, Phase, regroup_points
from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.unit

START = np.array([[0.0, 0, 120.0], [10.0, 0, 120.0]])  # both at one altitude (the per-vehicle clip's case)
TARGET = np.array([[50.0, 0, 26.0], [50.0, 10, 30.0]])
LATTICES = [np.array([13.0, 26.0, 52.0, 104.0]), np.array([17.0, 30.0, 56.0, 108.0])]


def test_regroup_puts_everyone_on_its_own_lattice_in_its_own_column():
    r = regroup_points(START, LATTICES, tol=1.0)
    assert np.allclose(r[:, :2], START[:, :2])  # vertical only
    assert r[0, 2] == 104.0 and r[1, 2] == 108.0  # distinct altitudes, under the ceiling


def test_a_phase_advances_only_when_every_vehicle_has_arrived():
    m = Move([1, 2], START, TARGET, tol=1.0, phase_timeout=10.0, now=0.0, lattices=LATTICES)
    at = {1: m.waypoint(1).copy(), 2: START[1]}  # 1 arrived at its regroup point, 2 not yet
    tick = m.tick(1.0, at)
    assert tick.phase is Phase.REGROUP and not tick.done
    at[2] = m.waypoint(2).copy()
    tick = m.tick(2.0, at)
    assert tick.phase is Phase.CLIMB or tick.phase is Phase.ACROSS  # (nothing to climb: straight on)
    for phase in (Phase.ACROSS, Phase.DESCEND):
        at = {s: m.waypoint(s, phase).copy() for s in (1, 2)}
        tick = m.tick(3.0, at)
    assert tick.done and tick.phase is Phase.DONE


def test_the_horizontal_phase_runs_in_distinct_layers():
    m = Move([1, 2], START, TARGET, tol=1.0, phase_timeout=10.0, now=0.0, lattices=LATTICES)
    across = m.waypoints[Phase.ACROSS]
    assert across[0, 2] != across[1, 2]
    assert abs(across[0, 2] - across[1, 2]) >= 3.0


def test_a_vehicle_that_does_not_arrive_leaves_the_move_and_the_others_go_on():
    m = Move([1, 2], START, TARGET, tol=1.0, phase_timeout=5.0, now=0.0, lattices=LATTICES)
    at = {1: m.waypoint(1).copy(), 2: START[1]}
    assert m.tick(4.0, at).dropped == []
    tick = m.tick(6.0, at)
    assert [s for s, _ in tick.dropped] == [2] and "regroup" in tick.dropped[0][1]
    assert set(tick.desired) == {1} and not tick.done


def test_nan_positions_never_count_as_arrived():
    m = Move([1], START[:1], TARGET[:1], tol=1.0, phase_timeout=5.0, now=0.0, lattices=LATTICES[:1])
    assert not m.arrived(1, np.array([np.nan, 0, 0]))
    assert not m.arrived(1, None)


def test_demo_lattices_are_distinct_across_slots():
    cfg = load_config(CONFIG_DIR / "demo.toml")
    tree = cfg.tree_geometry()
    levels = np.unique(tree.altitude)
    lattices = [levels + i * cfg.gcs.vertical_spacing_m for i in range(cfg.mission.mavs)]
    allz = np.sort(np.concatenate(lattices))
    assert np.diff(allz).min() >= cfg.gcs.separation_m
