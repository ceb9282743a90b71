"""Targets (Eq. 2) and the sensor (Eq. 4-6)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import SensorDraws, SensorModel, coverage, detect, draw_sensor, occupancy
from vehicles.core.targets import TargetModel, initial_states, reflect, step_states

pytestmark = pytest.mark.unit


def test_initial_targets_move_at_the_configured_speed_inside_the_region():
    model = TargetModel(count=500, length=4096.0, width=1000.0, speed=5.0)
    s = initial_states(model, np.random.default_rng(0))
    assert np.allclose(np.hypot(s[:, 1], s[:, 3]), 5.0)
    assert (s[:, 0] >= 0).all() and (s[:, 0] <= 4096).all() and (s[:, 2] <= 1000).all()
    fixed = initial_states(
        TargetModel(count=3, length=10, width=10, heading_deg=90.0), np.random.default_rng(0)
    )
    assert np.allclose(fixed[:, 1], 0.0, atol=1e-12) and np.allclose(fixed[:, 3], 5.0)


@settings(max_examples=100, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(-50, 50), st.floats(1.0, 5000.0))
def test_reflection_keeps_positions_inside(pos, vel, size):
    p, v = reflect(np.array(pos), np.array(vel), size)
    assert 0.0 <= float(p) <= size
    assert abs(float(v)) == pytest.approx(abs(vel))
    if 0 <= pos <= size:
        assert float(p) == pytest.approx(pos) and float(v) == vel


def test_targets_stay_in_the_region_and_follow_constant_velocity_without_noise():
    model = TargetModel(count=200, length=300.0, width=200.0, speed=7.0, process_noise=0.0)
    s = initial_states(model, np.random.default_rng(1))
    for _ in range(400):
        s = step_states(s, np.zeros_like(s), model)
        assert (
            (s[:, 0] >= 0).all()
            and (s[:, 0] <= 300).all()
            and (s[:, 2] >= 0).all()
            and (s[:, 2] <= 200).all()
        )
    assert np.allclose(np.hypot(s[:, 1], s[:, 3]), 7.0)
    one = np.array([[10.0, 2.0, 20.0, -1.0]])
    assert np.allclose(step_states(one, np.zeros((1, 4)), model, dt=2.0), [[14.0, 2.0, 18.0, -1.0]])


def test_process_noise_has_variance_q_dt():
    model = TargetModel(count=1, length=1e9, width=1e9, process_noise=0.1)
    s = np.tile([[5e8, 0.0, 5e8, 0.0]], (20000, 1))
    noise = np.random.default_rng(2).standard_normal(s.shape)
    out = step_states(s, noise, model, dt=0.5)
    assert np.var(out[:, 1]) == pytest.approx(0.05, rel=0.05)


def brute_force(tree, nodes, pos):
    r, b = pos.shape[:2]
    best = np.zeros((r, b), int)
    viewers = np.zeros((r, b), int)
    for i in range(r):
        for j in range(b):
            for k in nodes[i]:
                if tree.contains(int(k), pos[i, j, 0], pos[i, j, 1]):
                    viewers[i, j] += 1
                    best[i, j] = max(best[i, j], tree.coords(int(k))[0])
    return best, viewers


def test_coverage_equals_brute_force_pairwise_test():
    rng = np.random.default_rng(4)
    tree = QuadTree(eps=4, length=800.0, width=400.0)
    nodes = rng.integers(0, tree.kappa, size=(5, 4))
    nodes[0] = [0, 0, 1, 30]  # shared nodes and nested footprints
    pos = rng.uniform(0, 1, (5, 40, 2)) * [800.0, 400.0]
    cov = coverage(tree, occupancy(tree, nodes), pos[..., 0], pos[..., 1])
    best, viewers = brute_force(tree, nodes, pos)
    assert (cov.best_depth == best).all() and (cov.viewers == viewers).all()


def test_detections_have_noise_r_and_misses_follow_the_viewer_count():
    rng = np.random.default_rng(5)
    tree = QuadTree(eps=2, length=100.0, width=100.0)
    b = 20000
    pos = rng.uniform(0, 100, (1, b, 2))
    nodes = np.array([[0, 0]])  # two MAVs at the root: every target seen twice
    cov = coverage(tree, occupancy(tree, nodes), pos[..., 0], pos[..., 1])
    model = SensorModel(noise=4.0, miss_probability=0.5)
    draws = SensorDraws.at(draw_sensor(rng, model, 1, b, 2), 0)
    draws = SensorDraws(noise=draws.noise[None], miss=draws.miss[None])
    true, false = detect(tree, model, cov, pos, nodes, draws)
    assert true.run.size / b == pytest.approx(0.75, abs=0.02)  # 1 - 0.5**2
    err = true.z - pos[0, true.target]
    assert np.var(err) == pytest.approx(4.0, rel=0.05)
    assert false.run.size == 0


def test_false_positives_fall_in_the_footprint_of_their_mav():
    rng = np.random.default_rng(6)
    tree = QuadTree(eps=4, length=100.0, width=100.0)
    nodes = rng.integers(0, tree.kappa, size=(50, 3))
    pos = rng.uniform(0, 100, (50, 5, 2))
    cov = coverage(tree, occupancy(tree, nodes), pos[..., 0], pos[..., 1])
    draws = SensorDraws(
        fp_occurs=rng.uniform(size=(50, 3)),
        fp_target=rng.uniform(size=(50, 3)),
        fp_where=rng.uniform(size=(50, 3, 2)),
    )
    _, false = detect(tree, SensorModel(false_positive_rate=0.3), cov, pos, nodes, draws)
    assert 0.2 < false.run.size / 150 < 0.4
    assert ((false.target >= 0) & (false.target < 5)).all()
    # each false positive lies in the footprint of one of its run's MAVs
    for r, z in zip(false.run, false.z):
        assert any(tree.contains(int(k), z[0], z[1]) for k in nodes[r])
