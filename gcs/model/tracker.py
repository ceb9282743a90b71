"""The ground station's belief about every target (paper, Section IV).

Each target has a constant-velocity Kalman filter over (x, xdot, y, ydot).  Every step the
filters are predicted with the tracker's process noise Q-bar = q I4 (larger than the true Q, as
the paper asks, because an unobserved target's estimate must grow uncertain), then updated with
the step's measurements (H picks the position, R = u I2).  A target that has never been detected
has no filter: it is believed to be at a uniformly random point of the part of the region that no
MAV currently sees, drawn afresh each step (the paper: "a random location in the unobserved part
of Omega").  Predicted means are reflected at the border exactly like the true targets, since the
ground station knows the region is closed.

Two equivalent implementations:

* :class:`FilterpyTracker` keeps one ``filterpy.kalman.KalmanFilter`` per target: the reference.
* :class:`BatchTracker` exploits the structure of the problem: with F, Q-bar, R block-diagonal and
  identical for the x and y axes and both axes measured together, each filter's 4x4 covariance
  stays block-diagonal with two identical 2x2 blocks, so three numbers (Ppp, Ppv, Pvv) per target
  hold it exactly.  It runs on (R, B) arrays: many runs side by side, no Python loop over targets.
  Tests prove it equal to the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import Measurements, covered
from vehicles.core.targets import reflect, reflect_states

if TYPE_CHECKING:  # the reference tracker only: filterpy is a test dependency, not one of the core
    from filterpy.kalman import KalmanFilter

PP, PV, VV = 0, 1, 2


@dataclass(frozen=True)
class TrackerModel:
    """The filter's constants.  ``process_noise`` is Q-bar per step of ``dt`` seconds."""

    process_noise: float = 1.0  # q of Q-bar = q I4, added once per step of dt seconds
    measurement_noise: float = 0.0  # u of R = u I2
    initial_position_var: float = 100.0
    initial_velocity_var: float = 25.0
    dt: float = 1.0


def cv_transition(dt: float) -> np.ndarray:
    """Phi for the state (x, xdot, y, ydot)."""
    f = np.eye(4)
    f[0, 1] = f[2, 3] = dt
    return f


H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


class BatchTracker:
    """Kalman filters of B targets in each of R runs, as arrays (see module docstring)."""

    def __init__(self, model: TrackerModel, runs: int, targets: int, length: float, width: float) -> None:
        self.model = model
        self.length, self.width = length, width
        self.mean = np.zeros((runs, targets, 4))
        self.cov = np.zeros((runs, targets, 3))
        self.seen = np.zeros((runs, targets), dtype=bool)

    def predict(self, elapsed: float | None = None) -> None:
        """Advance every filter by ``elapsed`` seconds (default: one step, ``model.dt``); reflect means.

        Q-bar is scaled with the elapsed time, q * elapsed / dt, as the world's noise scales with
        q dt: a live step lasts 2-30 s, and a Q-bar added once per step whatever its length would
        fall below the true Q over long steps, breaking the paper's Q-bar > Q.  Offline every
        step is exactly one ``dt``, so the default adds q itself (no scaling at all) and offline
        results do not change.
        """
        if elapsed is None:
            dt, q = self.model.dt, self.model.process_noise
        else:
            if not elapsed > 0.0:
                raise ValueError(f"elapsed = {elapsed!r}: a prediction needs a positive time in seconds")
            dt, q = float(elapsed), self.model.process_noise * (float(elapsed) / self.model.dt)
        c = self.cov
        # F P F' + Q-bar on the shared 2x2 block, in place (columns: Ppp, Ppv, Pvv).
        c[..., PP] += 2.0 * dt * c[..., PV] + dt * dt * c[..., VV] + q
        c[..., PV] += dt * c[..., VV]
        c[..., VV] += q
        m = self.mean
        m[..., 0] += dt * m[..., 1]
        m[..., 2] += dt * m[..., 3]
        self.mean = reflect_states(m, self.length, self.width)

    def update(self, meas: Measurements) -> None:
        """Fuse measurements in order; a (run, target) pair may repeat (sequential updates)."""
        if meas.run.size == 0:
            return
        m = self.model
        _fuse(
            self.mean,
            self.cov,
            self.seen,
            meas.run.astype(np.int64),
            meas.target.astype(np.int64),
            np.ascontiguousarray(meas.z, dtype=np.float64),
            float(m.measurement_noise),
            float(m.initial_position_var),
            float(m.initial_velocity_var),
        )

    def update_all(self, *batches: Measurements) -> None:
        """Fuse several measurement sets, in order (true detections, then false positives)."""
        for meas in batches:
            self.update(meas)

    def positions(self) -> np.ndarray:
        """Filter means' positions (R, B, 2); meaningless where ``seen`` is False."""
        return self.mean[..., [0, 2]]

    def beliefs(self, tree: QuadTree, occ: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """Believed positions (R, B, 2): filter means, or a guess in the unobserved part of the region.

        ``candidates`` (R, B, K, 2) are uniform draws in [0, 1)^2; an unseen target takes the first
        one outside every footprint, or the last one if all K fall inside (the region may be fully
        covered, e.g. by a MAV at the root, in which case no point is unobserved).
        """
        return guess_unseen(self.positions(), self.seen, tree, occ, candidates)

    def full_covariance(self, run: int, target: int) -> np.ndarray:
        """The 4x4 covariance of one filter, rebuilt from its block (for comparisons and logs)."""
        pp, pv, vv = self.cov[run, target]
        block = np.array([[pp, pv], [pv, vv]])
        full = np.zeros((4, 4))
        full[:2, :2] = full[2:, 2:] = block
        return full


@numba.njit(cache=True)
def _fuse(mean, cov, seen, run, target, z, u, p0, v0):  # pragma: no cover - compiled
    """Kalman update of filter (run[i], target[i]) with z[i], for each i in order.

    A first measurement starts the filter at z with zero velocity and variances (p0, v0).  With
    H = [I 0] per axis and R = u I: S = Ppp + u, K = (Ppp, Ppv) / S, and the shared 2x2 block
    becomes (Ppp u / S, Ppv u / S, Pvv - Ppv^2 / S).
    """
    for i in range(run.size):
        r, t = run[i], target[i]
        if not seen[r, t]:
            mean[r, t, 0], mean[r, t, 1], mean[r, t, 2], mean[r, t, 3] = z[i, 0], 0.0, z[i, 1], 0.0
            cov[r, t, 0], cov[r, t, 1], cov[r, t, 2] = p0, 0.0, v0
            seen[r, t] = True
        pp, pv, vv = cov[r, t, 0], cov[r, t, 1], cov[r, t, 2]
        s = pp + u
        kp, kv = pp / s, pv / s
        ex = z[i, 0] - mean[r, t, 0]
        ey = z[i, 1] - mean[r, t, 2]
        mean[r, t, 0] += kp * ex
        mean[r, t, 1] += kv * ex
        mean[r, t, 2] += kp * ey
        mean[r, t, 3] += kv * ey
        cov[r, t, 0], cov[r, t, 1], cov[r, t, 2] = pp * u / s, pv * u / s, vv - pv * pv / s


def guess_unseen(
    positions: np.ndarray, seen: np.ndarray, tree: QuadTree, occ: np.ndarray, candidates: np.ndarray
) -> np.ndarray:
    """Replace never-seen targets' positions with a point of the unobserved region (see beliefs())."""
    out = positions.copy()
    if seen.all():
        return out
    run, target = np.nonzero(~seen)
    pending = np.arange(run.size)
    k = candidates.shape[2]
    for j in range(k):  # try candidate j for the targets still without an unobserved guess
        cx = candidates[run[pending], target[pending], j, 0] * tree.length
        cy = candidates[run[pending], target[pending], j, 1] * tree.width
        ok = ~covered(tree, occ, cx, cy, run[pending]) if j < k - 1 else np.ones(pending.size, bool)
        out[run[pending[ok]], target[pending[ok]], 0] = cx[ok]
        out[run[pending[ok]], target[pending[ok]], 1] = cy[ok]
        pending = pending[~ok]
        if pending.size == 0:
            break
    return out


class FilterpyTracker:
    """Reference implementation: one filterpy KalmanFilter per target of a single run."""

    def __init__(self, model: TrackerModel, targets: int, length: float, width: float) -> None:
        self.model = model
        self.length, self.width = length, width
        self.filters: list[KalmanFilter | None] = [None] * targets

    def _new_filter(self, z: np.ndarray) -> KalmanFilter:
        from filterpy.kalman import KalmanFilter

        m = self.model
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = cv_transition(m.dt)
        kf.H = H.copy()
        kf.Q = m.process_noise * np.eye(4)
        kf.R = m.measurement_noise * np.eye(2)
        kf.x = np.array([z[0], 0.0, z[1], 0.0])
        kf.P = np.diag([m.initial_position_var, m.initial_velocity_var] * 2)
        return kf

    def predict(self) -> None:
        for kf in self.filters:
            if kf is None:
                continue
            kf.predict()
            x = np.asarray(kf.x).reshape(4)
            px, vx = reflect(np.array(x[0]), np.array(x[1]), self.length)
            py, vy = reflect(np.array(x[2]), np.array(x[3]), self.width)
            kf.x = np.array([float(px), float(vx), float(py), float(vy)])

    def update(self, target: int, z: np.ndarray) -> None:
        if self.filters[target] is None:
            self.filters[target] = self._new_filter(z)
        self.filters[target].update(np.asarray(z, dtype=float))

    @property
    def seen(self) -> np.ndarray:
        return np.array([kf is not None for kf in self.filters])

    def mean(self, target: int) -> np.ndarray:
        return np.asarray(self.filters[target].x, dtype=float).reshape(4)

    def covariance(self, target: int) -> np.ndarray:
        return np.asarray(self.filters[target].P, dtype=float)
