"""The paper's scores (Section III, Eq. 7, 9-11, 15-17), accumulated step by step over R runs.

Conventions the paper leaves open:

* A mission of Gamma steps has Gamma observation instants t = 0..Gamma-1 (the MAVs observe, then
  move), so g = (alpha Upsilon + (1 - alpha) Psi) / (B Gamma) lies in [0, 1] exactly as Eq. 11 says.
* Resolutions are the normalised r = 1 / 2**(eps - d) (Eq. 13) and a target seen by several MAVs
  counts once, at the best resolution (Eq. 5, 9).
* Eq. 15 is printed with products over MAVs; a product of O_ij is 1 only when *every* MAV sees the
  target, which contradicts Eq. 5 and 9.  We use the maximum (the instantaneous form of Eq. 11).
* The movement cost is Eq. 16-17 as printed: c_i^t = eps - d_i^t summed over MAVs and steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def resolution_of_depth(best_depth: np.ndarray, eps: int) -> np.ndarray:
    """r-hat per target from the depth of the deepest MAV seeing it (0 where unobserved)."""
    return np.where(best_depth > 0, 1.0 / 2.0 ** (eps - np.maximum(best_depth, 1)), 0.0)


def g_score(upsilon: np.ndarray, psi: np.ndarray, alpha: float, targets: int, steps: int) -> np.ndarray:
    """Eq. 11."""
    return (alpha * upsilon + (1.0 - alpha) * psi) / (targets * steps)


def instantaneous_g(best_depth: np.ndarray, eps: int, alpha: float) -> np.ndarray:
    """Eq. 15 (with max): (R, B) best depths -> (R,) g_t."""
    observed = (best_depth > 0).astype(np.float64)
    return (alpha * observed + (1.0 - alpha) * resolution_of_depth(best_depth, eps)).mean(axis=-1)


@dataclass
class MetricsAccumulator:
    """Running sums of Upsilon, Psi, cost and per-depth observation counts for R runs."""

    runs: int
    eps: int
    alpha: float
    targets: int
    keep_trace: bool = False
    steps: int = 0
    upsilon: np.ndarray = field(init=False)
    psi: np.ndarray = field(init=False)
    cost: np.ndarray = field(init=False)
    depth_counts: np.ndarray = field(init=False)
    trace: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.upsilon = np.zeros(self.runs)
        self.psi = np.zeros(self.runs)
        self.cost = np.zeros(self.runs)
        self.depth_counts = np.zeros((self.runs, self.eps), dtype=np.int64)

    def add(self, best_depth: np.ndarray, mav_depth: np.ndarray) -> None:
        """One observation instant: (R, B) deepest viewer per target, (R, A) depth of each MAV."""
        observed = best_depth > 0
        self.upsilon += observed.sum(axis=1)
        self.psi += resolution_of_depth(best_depth, self.eps).sum(axis=1)
        self.cost += (self.eps - mav_depth).sum(axis=1)
        flat = (np.arange(self.runs)[:, None] * (self.eps + 1) + best_depth).ravel()
        per_depth = np.bincount(flat, minlength=self.runs * (self.eps + 1)).reshape(self.runs, self.eps + 1)
        self.depth_counts += per_depth[:, 1:]
        if self.keep_trace:
            self.trace.append(instantaneous_g(best_depth, self.eps, self.alpha))
        self.steps += 1

    def count_step(self, best_depth: np.ndarray) -> None:
        """One observation instant whose sums were already added in place (``fused.step_runs``)."""
        if self.keep_trace:
            self.trace.append(instantaneous_g(best_depth, self.eps, self.alpha))
        self.steps += 1

    @property
    def g(self) -> np.ndarray:
        return g_score(self.upsilon, self.psi, self.alpha, self.targets, max(self.steps, 1))

    @property
    def a_metric(self) -> np.ndarray:
        """The CMOMMT A-metric normalised to [0, 1]: Upsilon / (B Gamma)."""
        return self.upsilon / (self.targets * max(self.steps, 1))

    def depth_share(self) -> np.ndarray:
        """Share of observed target-steps at each depth, pooled over runs (index d - 1)."""
        total = self.depth_counts.sum()
        return self.depth_counts.sum(axis=0) / total if total else np.zeros(self.eps)

    def g_trace(self) -> np.ndarray:
        """(R, steps) g_t, when ``keep_trace`` was set."""
        return np.stack(self.trace, axis=1) if self.trace else np.zeros((self.runs, 0))
