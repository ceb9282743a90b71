"""The fused offline step is the numpy modules' step, bit for bit, and its helpers are what they replace.

``gcs.model.fused.step_runs`` replaces, in ``gcs.offline_mission``, a sequence of numpy calls (coverage,
metrics, detection, tracker predict/update, beliefs with guesses, target motion).  Here both are run
on the same random states -- several runs side by side, targets near and beyond the border (so
both reflections happen), never-seen targets (so guesses are drawn), every sensor option -- and
every output array must be *equal*, not close.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.fused import StepConstants, step_runs
from gcs.model.metrics import MetricsAccumulator
from gcs.model.planners.counts import clear_counts, fill_counts, needed_depths, target_counts
from gcs.model.tracker import BatchTracker, TrackerModel
from vehicles.core.quadtree import QuadTree
from vehicles.core.randomness import fill_standard_normal, fill_uniform
from vehicles.core.sensor import SensorDraws, SensorModel, coverage, detect, draw_sensor, occupancy
from vehicles.core.targets import TargetModel, step_states

pytestmark = pytest.mark.unit

GUESSES = 4


def numpy_step(tree, sensor, tmodel, world_model, dt, targets, nodes, tracker, metrics, draws, predict):
    """The step as gcs.offline_mission did it before the fused kernel (the reference)."""
    occ = occupancy(tree, nodes)
    pos = targets[..., [0, 2]]
    cov = coverage(tree, occ, pos[..., 0], pos[..., 1])
    metrics.add(cov.best_depth, tree.node_depth[nodes])
    sensor_draws = SensorDraws(
        **{k: draws[k][:, 0] for k in ("noise", "miss", "fp_occurs", "fp_target", "fp_where") if k in draws}
    )
    true, false = detect(tree, sensor, cov, pos, nodes, sensor_draws)
    if predict:
        tracker.predict()
    tracker.update_all(true, false)
    beliefs = tracker.beliefs(tree, occ, draws["guesses"][:, 0])
    moved = step_states(targets, draws["world"][:, 0], world_model, dt)
    return cov.best_depth, beliefs, moved


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    runs=st.integers(1, 3),
    b=st.integers(1, 40),
    a=st.integers(1, 6),
    eps=st.integers(1, 6),
    noise=st.sampled_from([0.0, 4.0]),
    miss=st.sampled_from([0.0, 0.4]),
    fp=st.sampled_from([0.0, 0.5]),
    u=st.sampled_from([0.0, 2.0]),
    steps=st.integers(1, 4),
)
def test_fused_step_equals_the_numpy_modules(seed, runs, b, a, eps, noise, miss, fp, u, steps):
    if fp > 0.0 and u == 0.0:
        u = 2.0  # a false positive on a target just measured exactly is S = 0 (ZeroDivisionError in both)
    rng = np.random.default_rng(seed)
    length, width, dt = 1000.0, 600.0, 1.5
    tree = QuadTree(eps=eps, length=length, width=width)
    sensor = SensorModel(noise=noise, miss_probability=miss, false_positive_rate=fp)
    tmodel = TrackerModel(
        process_noise=2.0, measurement_noise=u, initial_position_var=50.0, initial_velocity_var=9.0, dt=dt
    )
    world_model = TargetModel(count=b, length=length, width=width, process_noise=3.0)
    constants = StepConstants.build(
        tree,
        sensor,
        a,
        world_model.process_noise,
        dt,
        dt,
        tmodel.process_noise,
        u,
        tmodel.initial_position_var,
        tmodel.initial_velocity_var,
    )
    # Targets anywhere in the region, fast enough to cross a wall in one step.
    targets = np.stack(
        [
            rng.uniform(0, length, (runs, b)),
            rng.normal(0, 60, (runs, b)),
            rng.uniform(0, width, (runs, b)),
            rng.normal(0, 60, (runs, b)),
        ],
        axis=-1,
    )
    ref_targets = targets.copy()
    ours_tracker = BatchTracker(tmodel, runs, b, length, width)
    ref_tracker = BatchTracker(tmodel, runs, b, length, width)
    ours_metrics = MetricsAccumulator(runs, eps, 0.3, b)
    ref_metrics = MetricsAccumulator(runs, eps, 0.3, b)
    best = np.zeros((runs, b), dtype=np.int64)
    for t in range(steps):
        nodes = rng.integers(0, tree.kappa, size=(runs, a))
        per_run = [draw_sensor(rng, sensor, 1, b, a) for _ in range(runs)]
        draws = {k: np.stack([d[k] for d in per_run]) for k in per_run[0]}
        draws["world"] = rng.standard_normal((runs, 1, b, 4))
        draws["guesses"] = rng.uniform(size=(runs, 1, b, GUESSES, 2))
        ref_best, ref_beliefs, ref_targets = numpy_step(
            tree, sensor, tmodel, world_model, dt, ref_targets, nodes, ref_tracker, ref_metrics, draws, t > 0
        )
        beliefs = np.empty((runs, b, 2))
        leaves = np.empty((2, runs, b), dtype=np.int64)
        step_runs(
            constants,
            targets,
            nodes,
            ours_tracker.mean,
            ours_tracker.cov,
            ours_tracker.seen,
            t > 0,
            draws,
            0,
            ours_metrics.upsilon,
            ours_metrics.psi,
            ours_metrics.cost,
            ours_metrics.depth_counts,
            best,
            beliefs,
            leaves,
        )
        assert np.array_equal(best, ref_best)
        assert np.array_equal(beliefs, ref_beliefs)
        ix, iy = tree.leaf_xy(ref_beliefs[..., 0], ref_beliefs[..., 1])
        assert np.array_equal(leaves[0], ix) and np.array_equal(leaves[1], iy)
        assert np.array_equal(targets, ref_targets)
        assert np.array_equal(ours_tracker.seen, ref_tracker.seen)
        assert np.array_equal(ours_tracker.mean, ref_tracker.mean)
        assert np.array_equal(ours_tracker.cov, ref_tracker.cov)
        for name in ("upsilon", "psi", "cost", "depth_counts"):
            assert np.array_equal(getattr(ours_metrics, name), getattr(ref_metrics, name)), name


def test_the_reference_sees_the_cases_the_kernel_must_match():
    """Guard for the property test: at its sizes, reflections, guesses and detections all happen."""
    rng = np.random.default_rng(1)
    tree = QuadTree(eps=3, length=1000.0, width=600.0)
    model = TargetModel(count=40, length=1000.0, width=600.0, process_noise=3.0)
    targets = np.stack(
        [
            rng.uniform(0, 1000, (1, 40)),
            rng.normal(0, 60, (1, 40)),
            rng.uniform(0, 600, (1, 40)),
            rng.normal(0, 60, (1, 40)),
        ],
        axis=-1,
    )
    moved = step_states(targets, rng.standard_normal((1, 40, 4)), model, 1.5)
    flipped = np.sign(moved[..., 1]) != np.sign(targets[..., 1])
    assert flipped.any(), "no target crossed a wall"
    occ = occupancy(tree, np.array([[5]]))
    cov = coverage(tree, occ, targets[..., 0], targets[..., 2])
    assert cov.observed.any() and not cov.observed.all()


@pytest.mark.parametrize("shape", [(7,), (3, 50, 4), (2, 5, 4, 2), (50, 1024, 4), (3, 50, 64, 4, 2)])
def test_compiled_fills_draw_exactly_what_numpy_draws(shape):
    for fill, draw in (
        (fill_standard_normal, lambda g: g.standard_normal(shape)),
        (fill_uniform, lambda g: g.uniform(size=shape)),
    ):
        ours, theirs = np.random.default_rng(42), np.random.default_rng(42)
        out = np.empty(shape)
        for _ in range(3):  # and the generator is left where numpy leaves it
            fill(ours, out)
            assert np.array_equal(out, draw(theirs))
        assert ours.random() == theirs.random()


def test_many_normals_including_the_ziggurat_tails():
    ours, theirs = np.random.default_rng(7), np.random.default_rng(7)
    out = np.empty(2_000_000)
    fill_standard_normal(ours, out)
    want = theirs.standard_normal(out.size)
    assert np.abs(want).max() > 4.5  # the tail path was taken
    assert np.array_equal(out, want)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31), eps=st.integers(1, 7), b=st.integers(0, 300), a=st.integers(1, 8))
def test_counts_at_the_needed_depths_are_the_full_table(seed, eps, b, a):
    rng = np.random.default_rng(seed)
    tree = QuadTree(eps=eps, length=500.0, width=300.0)
    beliefs = rng.uniform(0, 1, (1, b, 2)) * np.array([500.0, 300.0])
    ix, iy = tree.leaf_xy(beliefs[..., 0], beliefs[..., 1])
    nodes = rng.integers(0, tree.kappa, size=a)
    depths = needed_depths(nodes, tree.node_depth, eps)
    want = target_counts(tree, beliefs)[0]
    counts = np.zeros(tree.kappa)
    fill_counts(counts, ix[0], iy[0], eps, depths)
    at = np.isin(tree.node_depth, depths)
    assert np.array_equal(counts[at], want[at])
    for k in nodes:  # every option the planner will score is at a filled depth
        opts = tree.options(int(k))
        assert at[opts].all()
    clear_counts(counts, ix[0], iy[0], eps, depths)
    assert not counts.any()
