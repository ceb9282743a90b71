"""The batched tracker is the filterpy reference, to rounding; never-seen targets are guessed unobserved."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.tracker import BatchTracker, FilterpyTracker, TrackerModel
from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import Measurements, covered, occupancy

pytestmark = pytest.mark.unit

L, W = 1000.0, 800.0


def run_both(model: TrackerModel, steps: int, b: int, seed: int, p_obs: float):
    rng = np.random.default_rng(seed)
    batch = BatchTracker(model, 1, b, L, W)
    ref = FilterpyTracker(model, b, L, W)
    truth = np.column_stack(
        [rng.uniform(0, L, b), rng.normal(0, 5, b), rng.uniform(0, W, b), rng.normal(0, 5, b)]
    )
    for t in range(steps):
        if t:
            batch.predict()
            ref.predict()
        truth[:, 0] = np.clip(truth[:, 0] + truth[:, 1], 0, L)
        truth[:, 2] = np.clip(truth[:, 2] + truth[:, 3], 0, W)
        seen_now = np.nonzero(rng.uniform(size=b) < p_obs)[0]
        z = truth[seen_now][:, [0, 2]] + rng.normal(
            0, np.sqrt(model.measurement_noise) + 1e-9, (seen_now.size, 2)
        )
        batch.update_all(Measurements(np.zeros(seen_now.size, np.int64), seen_now, z))
        for j, zj in zip(seen_now, z):
            ref.update(int(j), zj)
    return batch, ref


@settings(max_examples=40, deadline=None)
@given(
    q=st.sampled_from([0.1, 1.0, 10.0]),
    u=st.sampled_from([0.0, 1.0, 100.0, 10000.0]),
    p_obs=st.sampled_from([0.1, 0.5, 1.0]),
    seed=st.integers(0, 10_000),
)
def test_batch_tracker_equals_filterpy(q, u, p_obs, seed):
    model = TrackerModel(
        process_noise=q, measurement_noise=u, initial_position_var=50.0, initial_velocity_var=25.0
    )
    batch, ref = run_both(model, steps=30, b=6, seed=seed, p_obs=p_obs)
    assert (batch.seen[0] == ref.seen).all()
    for j in np.nonzero(ref.seen)[0]:
        np.testing.assert_allclose(batch.mean[0, j], ref.mean(j), rtol=1e-7, atol=1e-6)
        np.testing.assert_allclose(batch.full_covariance(0, j), ref.covariance(j), rtol=1e-7, atol=1e-6)


def test_prediction_reflects_at_the_border_like_the_targets():
    model = TrackerModel(process_noise=1.0, measurement_noise=1.0)
    t = BatchTracker(model, 1, 1, L, W)
    t.update(Measurements(np.array([0]), np.array([0]), np.array([[995.0, 400.0]])))
    t.mean[0, 0, 1] = 10.0  # moving east at 10 m/s
    t.predict()
    assert t.mean[0, 0, 0] == pytest.approx(995.0)  # 1005 reflected to 995
    assert t.mean[0, 0, 1] == pytest.approx(-10.0)


def test_never_seen_targets_are_believed_in_the_unobserved_region():
    tree = QuadTree(eps=3, length=L, width=W)
    model = TrackerModel()
    t = BatchTracker(model, 2, 50, L, W)
    nodes = np.array([[tree.index(2, 0, 0), tree.index(2, 1, 1)], [tree.index(3, 2, 2), tree.index(3, 2, 2)]])
    occ = occupancy(tree, nodes)
    cand = np.random.default_rng(1).uniform(size=(2, 50, 8, 2))
    beliefs = t.beliefs(tree, occ, cand)
    assert not covered(tree, occ, beliefs[..., 0], beliefs[..., 1]).any()
    assert (
        (beliefs[..., 0] >= 0) & (beliefs[..., 0] <= L) & (beliefs[..., 1] >= 0) & (beliefs[..., 1] <= W)
    ).all()
    # A fully observed region leaves no unobserved part: the guess is still a point of the region.
    occ_root = occupancy(tree, np.zeros((2, 1), np.int64))
    guess = t.beliefs(tree, occ_root, cand)
    assert np.isfinite(guess).all()


def test_repeated_measurements_of_one_target_are_fused_in_order_like_filterpy():
    model = TrackerModel(process_noise=1.0, measurement_noise=4.0)
    batch = BatchTracker(model, 1, 2, L, W)
    ref = FilterpyTracker(model, 2, L, W)
    zs = np.array([[10.0, 20.0], [12.0, 19.0], [400.0, 300.0], [11.0, 21.0]])
    targets = np.array([0, 0, 1, 0])
    batch.update_all(Measurements(np.zeros(4, np.int64), targets, zs))
    for j, z in zip(targets, zs):
        ref.update(int(j), z)
    for j in (0, 1):
        np.testing.assert_allclose(batch.mean[0, j], ref.mean(j), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(batch.full_covariance(0, j), ref.covariance(j), rtol=1e-9, atol=1e-9)
