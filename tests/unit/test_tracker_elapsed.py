"""The tracker's Q-bar grows with the time a prediction spans .

Offline every prediction spans one step and must add Q-bar itself, so results do not move; a live
step of k step-lengths must add k Q-bar, as the world's noise (q dt) does, so the filter's
Q-bar > Q holds whatever a live step lasts.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from gcs.model.tracker import BatchTracker, H, TrackerModel, cv_transition
from vehicles.core.sensor import Measurements

pytestmark = pytest.mark.unit

L, W = 1000.0, 800.0
MODEL = TrackerModel(
    process_noise=1.5, measurement_noise=4.0, initial_position_var=50.0, initial_velocity_var=9.0, dt=2.0
)


def tracked(z: tuple[float, float] = (400.0, 300.0), v: tuple[float, float] = (3.0, -2.0)) -> BatchTracker:
    t = BatchTracker(MODEL, 1, 1, L, W)
    t.update(Measurements(np.array([0]), np.array([0]), np.array([z])))
    t.mean[0, 0, 1], t.mean[0, 0, 3] = v
    return t


def test_one_step_of_elapsed_time_is_the_default_bit_for_bit():
    a, b = tracked(), tracked()
    for _ in range(5):
        a.predict()
        b.predict(elapsed=MODEL.dt)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)


@pytest.mark.parametrize("elapsed", [0.5, 2.0, 7.0, 30.0])
def test_a_prediction_over_elapsed_seconds_is_the_kalman_filter_with_q_bar_scaled(elapsed):
    t = tracked()
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = t.mean[0, 0].copy()
    kf.P = t.full_covariance(0, 0)
    kf.F = cv_transition(elapsed)
    kf.H = H.copy()
    kf.Q = MODEL.process_noise * (elapsed / MODEL.dt) * np.eye(4)
    t.predict(elapsed=elapsed)
    kf.predict()
    np.testing.assert_allclose(t.mean[0, 0], np.asarray(kf.x).reshape(4), rtol=1e-12)
    np.testing.assert_allclose(t.full_covariance(0, 0), kf.P, rtol=1e-12)


def test_the_position_variance_added_grows_with_the_elapsed_time():
    """With a zero-velocity-variance filter, Ppp grows by exactly Q-bar * elapsed / dt."""
    short, long = tracked(), tracked()
    for t in (short, long):
        t.cov[0, 0] = (10.0, 0.0, 0.0)
    short.predict(elapsed=MODEL.dt)
    long.predict(elapsed=10 * MODEL.dt)
    assert short.cov[0, 0, 0] - 10.0 == pytest.approx(MODEL.process_noise)
    assert long.cov[0, 0, 0] - 10.0 == pytest.approx(10 * MODEL.process_noise)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_a_non_positive_elapsed_time_is_refused_with_the_value(bad):
    with pytest.raises(ValueError, match="elapsed"):
        tracked().predict(elapsed=bad)
