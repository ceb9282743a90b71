"""Cells deconfliction (gcs/mission/deconflict.py, ``gcs.deconfliction = "cells"``): property tests.

For random fleets and random plans (any node of the tree, several vehicles at one node), the
hover points are pairwise ``separation_m`` apart, under the ceiling and inside the fence, and every
stage of a transition keeps every pair of legs ``separation_m`` apart -- the definition of
:mod:`gcs.safety.geometry` (straight legs, closest points: safe whatever the speeds and timing
inside a stage, and stages run in lockstep).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.config import check_envelope, load_config
from gcs.config_gcs import column_pitch
from gcs.mission.deconflict import (
    assign_columns,
    cell_grid,
    column_points,
    deal_nearest,
    min_clearance,
    waved_transition,
)
from gcs.safety import Envelope, leg_distances
from vehicles.core.config import CONFIG_DIR, ConfigError

pytestmark = pytest.mark.unit

FIELD = {  # the bench's field (bench/bench_serve.py): the demo's 360 m square, depth 3, under 120 m
    "tree.depth": 3,
    "gcs.deconfliction": "cells",
    "gcs.separation_m": 1.2,
    "gcs.arrive_tolerance_m": 0.3,
    "gcs.vertical_spacing_m": 2.5,
    "gcs.transit_layers": 6,
}
MAX_FLEET = 500


def config(mavs: int, **extra):
    return load_config(CONFIG_DIR / "demo.toml", overrides={**FIELD, "mission.mavs": mavs, **extra})


CFG = config(MAX_FLEET)
TREE = CFG.tree_geometry()
G = CFG.gcs
ENV = Envelope.of(CFG.region.length, CFG.region.width, G.geofence_margin_m, G.min_altitude_m, G.ceiling_m)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def plans(n_max: int = 60, moves: int = 3):
    """(fleet size, [nodes per plan]): random nodes of the whole tree, with many vehicles at one node."""
    kappa = len(TREE.altitude)
    return st.integers(2, n_max).flatmap(
        lambda n: st.tuples(
            st.just(n),
            st.lists(
                st.lists(st.integers(0, kappa - 1) | st.sampled_from([0, kappa - 1]), min_size=n, max_size=n),
                min_size=2,
                max_size=moves + 1,
            ),
        )
    )


def takeoff(n: int) -> np.ndarray:
    """The take-off points: the bench's spawn block (rows of 25, 3 m apart) at the take-off altitude."""
    i = np.arange(n)
    return np.stack(
        [120.0 + 3.0 * (i % 25), 120.0 + 3.0 * (i // 25), np.full(n, G.takeoff_altitude_m)], axis=1
    )


def fly(n: int, plan_nodes: list[list[int]]):
    """Yield (start, stages, ordered, hover points) for the take-off and every plan in turn."""
    grid = cell_grid(n, column_pitch(G))
    nodes = np.full(n, -1)
    columns = np.full(n, -1)
    here = takeoff(n)
    for p in plan_nodes:
        new = np.asarray(p)
        cols = assign_columns(new, nodes, columns, len(grid))
        cols = deal_nearest(TREE, new, cols, grid, here, (nodes != new) & (cols != columns))
        target = column_points(TREE, new, cols, grid)
        stages, ordered = waved_transition(
            here, target, G.transit_layers, G.vertical_spacing_m, G.separation_m
        )
        yield here, stages, ordered, target
        nodes, columns, here = new, cols, target


def assert_transition_safe(start: np.ndarray, stages) -> None:
    prev = start
    for name, pts in stages:
        d = leg_distances(prev, pts)
        assert d.min() >= G.separation_m - 1e-9, (
            f"{name}: legs {np.unravel_index(d.argmin(), d.shape)} {d.min():.3f} m apart"
        )
        assert np.all(ENV.contains(pts)), f"{name}: a waypoint outside the envelope"
        prev = pts
    assert np.allclose(stages[-1][1], prev)


@SETTINGS
@given(plans())
def test_hover_points_are_separated_inside_the_fence_and_under_the_ceiling(fleet):
    n, plan_nodes = fleet
    for _, _, _, target in fly(n, plan_nodes):
        assert min_clearance(target) >= G.separation_m - 1e-9
        assert np.all(ENV.contains(target))
        assert target[:, 2].max() <= G.ceiling_m


@SETTINGS
@given(plans())
def test_transitions_never_bring_two_vehicles_closer_than_the_separation(fleet):
    n, plan_nodes = fleet
    for start, stages, ordered, target in fly(n, plan_nodes):
        assert ordered
        assert np.allclose(stages[-1][1], target)
        assert_transition_safe(start, stages)


@settings(max_examples=2, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_fleet_of_500_flies_random_plans_safely(seed):
    rng = np.random.default_rng(seed)
    kappa = len(TREE.altitude)
    plan_nodes = [rng.integers(0, kappa, MAX_FLEET).tolist() for _ in range(2)]
    for start, stages, ordered, _ in fly(MAX_FLEET, plan_nodes):
        assert ordered
        assert_transition_safe(start, stages)


def test_stayers_keep_their_column_and_arrivals_avoid_the_columns_being_left():
    cols = assign_columns(np.array([5, 5, 7]), np.array([5, 7, 5]), np.array([0, 0, 1]), capacity=4)
    assert cols[0] == 0  # stayed at node 5
    assert cols[1] not in (0, 1)  # arrives at 5: column 0 is taken, column 1 is being left
    assert cols[2] == 1  # arrives at 7 and keeps its index (free there)


def test_the_bench_field_fits_500_vehicles_and_a_denser_fleet_is_refused_saying_why():
    check_envelope(CFG)
    with pytest.raises(ConfigError, match="mission.mavs = 1000"):
        check_envelope(config(1000))
    with pytest.raises(ConfigError, match="gcs.transit_layers"):
        check_envelope(config(50, **{"gcs.transit_layers": 12}))


def test_the_demo_keeps_its_layers_by_default():
    assert load_config(CONFIG_DIR / "demo.toml").gcs.deconfliction == "layers"
