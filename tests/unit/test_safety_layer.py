"""The safety layer on its own: hypothesis property tests of every guarantee, and for each a
scenario that breaks it when the layer is bypassed (a per-vehicle clip)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gcs.safety import Envelope, SeparationMonitor, guard, leg_distances, segment_distance, stack_clamp
from gcs.safety.geometry import column, obstacle_distances

pytestmark = pytest.mark.unit

SEP = 3.0
ENV = Envelope.of(200.0, 200.0, 0.0, 5.0, 120.0)
coord = st.floats(-50.0, 250.0, allow_nan=False, allow_infinity=False)
alt = st.floats(-10.0, 160.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord, alt).map(np.array)
# examples per property: 600 in `make test` (six times hypothesis's default); SAFETY_EXAMPLES=20000 for a long hunt
EXAMPLES = int(os.environ.get("SAFETY_EXAMPLES", "600"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def fleets(n_min: int = 2, n_max: int = 6):
    return (
        st.integers(n_min, n_max)
        .flatmap(
            lambda n: st.tuples(
                st.lists(point, min_size=n, max_size=n), st.lists(point, min_size=n, max_size=n)
            )
        )
        .map(lambda t: (np.array(t[0]), np.array(t[1])))
    )


def _sampled_min(p1, q1, p2, q2, k: int = 101) -> float:
    s = np.linspace(0, 1, k)
    a = p1 + (q1 - p1) * s[:, None]
    b = p2 + (q2 - p2) * s[:, None]
    return float(np.linalg.norm(a[:, None] - b[None], axis=-1).min())


@SETTINGS
@given(point, point, point, point)
def test_segment_distance_is_the_true_minimum(p1, q1, p2, q2):
    d = float(segment_distance(p1, q1, p2, q2))
    sampled = _sampled_min(p1, q1, p2, q2)
    step = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 100
    rounding = 1e-6 * (1 + np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2))  # nearly parallel legs
    assert d <= sampled + rounding  # never more than a distance that is actually reached (to a micrometre)
    assert d >= sampled - step - 1e-6  # and no less than the sampled minimum allows


def test_segment_distance_degenerate_cases():
    o = np.zeros(3)
    assert segment_distance(o, o, np.array([3.0, 4, 0]), np.array([3.0, 4, 0])) == pytest.approx(5)
    assert segment_distance(
        o, np.array([10.0, 0, 0]), np.array([5.0, 2, 0]), np.array([5.0, 2, 0])
    ) == pytest.approx(2)
    parallel = segment_distance(o, np.array([10.0, 0, 0]), np.array([0, 0, 4.0]), np.array([10.0, 0, 4]))
    assert parallel == pytest.approx(4)


def _apart(measured: np.ndarray) -> bool:
    """The precondition: the vehicles are ``SEP`` apart now (else no command can make it so)."""
    return bool(leg_distances(measured, measured).min() >= SEP)


@SETTINGS
@given(fleets())
def test_guarded_points_are_finite_and_inside_the_envelope_unless_frozen_to_keep_apart(fleet):
    measured, proposed = fleet
    out = guard(measured, proposed, SEP, ENV)
    assert np.all(np.isfinite(out.points))
    inside = ENV.contains(out.points)
    assert np.all(inside | out.frozen)
    assert np.allclose(out.points[out.frozen], measured[out.frozen])  # frozen means: exactly where it is


@SETTINGS
@given(fleets())
def test_guarded_legs_keep_the_separation_whenever_holding_would(fleet):
    measured, proposed = fleet
    assume(_apart(measured))
    out = guard(measured, proposed, SEP, ENV)
    assert not out.unresolved
    assert leg_distances(measured, out.points).min() >= SEP - 1e-9
    assert leg_distances(out.points, out.points).min() >= SEP - 1e-9  # commanded points too (legs' ends)


@SETTINGS
@given(fleets(), st.lists(point, min_size=1, max_size=3))
def test_legs_keep_off_obstacle_columns(fleet, others):
    measured, proposed = fleet
    obstacles = np.array([column(p, 0.0, 130.0) for p in others])
    assume(_apart(measured) and obstacle_distances(measured, measured, obstacles).min() >= SEP)
    out = guard(measured, proposed, SEP, ENV, obstacles=obstacles)
    assert not out.unresolved
    assert obstacle_distances(measured, out.points, obstacles).min() >= SEP - 1e-9


@SETTINGS
@given(
    st.integers(2, 6),
    st.floats(60.0, 150.0),
    st.floats(3.0, 8.0),
    st.floats(0.0, 200.0),
    st.floats(0.0, 200.0),
)
def test_a_clamp_never_merges_layers(n, base, spacing, x, y):
    """Layers ``spacing`` apart stay ``spacing`` apart through the clamp (they move as one stack)."""
    proposed = np.array([[x, y, base + i * spacing] for i in range(n)])
    assume(proposed[-1, 2] - proposed[0, 2] <= ENV.hi[2] - ENV.lo[2])
    out = stack_clamp(proposed, ENV)
    assert np.allclose(np.diff(out[:, 2]), spacing)
    assert ENV.contains(out).all()


@SETTINGS
@given(
    fleets(),
    st.lists(st.booleans(), min_size=6, max_size=6),
    st.lists(st.sampled_from([np.nan, np.inf, -np.inf, 1.0]), min_size=3, max_size=3),
)
def test_non_finite_proposals_hold_and_never_reach_the_link(fleet, which, poison):
    measured, proposed = fleet
    bad = np.array(which[: len(proposed)])
    proposed[bad] = poison
    out = guard(measured, proposed, SEP, ENV)
    assert np.all(np.isfinite(out.points))
    bad_rows = ~np.all(np.isfinite(proposed), axis=1)
    assert out.held[bad_rows].all()


def test_a_vehicle_already_holding_keeps_its_hold_point():
    measured = np.array([[0.0, 0, 50], [100.0, 0, 50]])
    hold_at = np.array([[1.0, 0, 50], [np.nan] * 3])
    out = guard(measured, measured, SEP, ENV, hold_at=hold_at, force_hold=np.array([True, False]))
    assert np.allclose(out.points[0], [1.0, 0, 50])
    assert out.held[0] and not out.held[1]


# ------------------------------------------------- each invariant, broken when the layer is bypassed


def test_bypassed_the_old_clip_merges_layers_and_the_layer_does_not():
    """The flight that breaks a per-vehicle clip: an overshoot above the 120 m ceiling, each setpoint
    clipped on its own."""
    measured = np.array([[50.0, 50, 121.0], [56.0, 50, 125.0], [62.0, 50, 129.0]])
    targets = np.array([[62.0, 50, 121.0], [56.0, 60, 125.0], [50.0, 50, 129.0]])  # 0 and 2 swap, each level
    bypass = np.clip(targets, ENV.lo, ENV.hi)
    assert np.ptp(bypass[:, 2]) == 0.0  # all three at 120 m ...
    assert leg_distances(np.clip(measured, ENV.lo, ENV.hi), bypass).min() < SEP  # ... and 0 and 2 meet
    out = guard(measured, targets, SEP, ENV)
    assert ENV.contains(out.points).all()
    assert np.allclose(np.diff(out.points[~out.held, 2]), 4.0) or out.held.sum() >= 2
    assert leg_distances(measured, out.points).min() >= SEP
    clamped = stack_clamp(targets, ENV)
    assert np.allclose(np.diff(clamped[:, 2]), 4.0)  # the stack clamp keeps the layers


def test_bypassed_an_overrun_phase_cuts_through_a_layer_and_the_layer_holds():
    """Vehicle 0 is still climbing through vehicle 1's layer when the horizontal phase goes out."""
    measured = np.array([[50.0, 50, 40.0], [52.0, 50, 44.0]])  # 0 lags 8 m below its climb point
    proposed = np.array([[52.0, 80, 48.0], [50.0, 80, 44.0]])  # the horizontal phase, back to back
    assert leg_distances(measured, proposed).min() < SEP  # bypassed: the legs cross
    out = guard(measured, proposed, SEP, ENV)
    assert out.held.any() and not out.unresolved
    assert leg_distances(measured, out.points).min() >= SEP


def test_bypassed_a_point_outside_the_fence_goes_out_and_the_layer_keeps_it_in():
    measured = np.array([[190.0, 100, 50.0]])
    proposed = np.array([[260.0, 100, 50.0]])
    assert not ENV.contains(proposed).all()
    out = guard(measured, proposed, SEP, ENV)
    assert ENV.contains(out.points).all()


def test_bypassed_a_leg_through_a_failsafe_column_and_the_layer_holds():
    rtl = np.array([column(np.array([100.0, 100, 60]), 0.0, 130.0)])
    measured = np.array([[80.0, 100, 60.0]])
    proposed = np.array([[120.0, 100, 60.0]])
    assert obstacle_distances(measured, proposed, rtl).min() < SEP
    out = guard(measured, proposed, SEP, ENV, obstacles=rtl)
    assert out.held[0] and obstacle_distances(measured, out.points, rtl).min() >= SEP


# ------------------------------------------------------------------------------- monitor


def test_monitor_keeps_the_minimum_and_the_time_below():
    m = SeparationMonitor(SEP)
    far = np.array([[0.0, 0, 10], [10.0, 0, 10]])
    near = np.array([[0.0, 0, 10], [2.0, 0, 10]])
    assert m.observe(0.0, [1, 2], far) == []
    new = m.observe(1.0, [1, 2], near)
    assert [(a, b) for a, b, _ in new] == [(1, 2)]
    assert m.observe(1.5, [1, 2], near) == []  # the same event, not a new one
    m.observe(2.5, [1, 2], far)
    assert m.time_below_s == pytest.approx(1.5)
    assert m.min_separation == pytest.approx(2.0)
    assert m.summary()["separation_events"] == 1


@SETTINGS
@given(arrays(float, (4, 3), elements=st.floats(-100, 100) | st.just(np.nan)))
def test_monitor_ignores_non_finite_positions(p):
    m = SeparationMonitor(SEP)
    m.observe(0.0, [1, 2, 3, 4], p)
    finite = p[np.all(np.isfinite(p), axis=1)]
    if len(finite) >= 2:
        assert m.min_separation == pytest.approx(leg_distances(finite, finite).min())
    else:
        assert m.min_separation == np.inf


@pytest.mark.parametrize("n", [5, 40, 300])
def test_monitor_small_and_large_fleets_find_the_same_pairs(n):
    """Up to SMALL_FLEET vehicles the monitor computes all distances, above it a k-d tree: both give the
    brute-force minimum and exactly the pairs closer than the separation."""
    rng = np.random.default_rng(n)
    p = rng.uniform(
        0, 3 * n ** (1 / 3), size=(n, 3)
    )  # dense enough for close pairs, sparse enough for far ones
    ids = list(range(100, 100 + n))
    m = SeparationMonitor(SEP)
    new = m.observe(0.0, ids, p)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = {(ids[i], ids[j]) for i, j in zip(*np.nonzero(np.triu(d < SEP, 1)))}
    assert expected, "the draw should hold some close pairs"
    assert {(a, b) for a, b, _ in new} == expected == m.below
    assert m.min_separation == pytest.approx(d.min())
