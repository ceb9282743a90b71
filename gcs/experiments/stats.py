"""Summaries over Monte Carlo runs: mean +- std, and paired differences with confidence intervals.

Run i under seed s sees the same target tracks and sensor noise whatever the planner, the noise
level u or the start (common random numbers), so two settings are best compared run by run: the
paired difference d_i = x_i - y_i removes the variance the runs share.  Its 95% confidence interval
uses Student's t with n - 1 degrees of freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

CONFIDENCE = 0.95


def mean_std(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, dtype=np.float64)
    return float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0


def pm(x: np.ndarray, digits: int = 4) -> str:
    """``mean ± std`` of runs, for tables."""
    m, s = mean_std(x)
    return f"{m:.{digits}f} ± {s:.{digits}f}"


@dataclass(frozen=True)
class Paired:
    """The paired difference x - y over n runs."""

    n: int
    mean: float
    std: float
    low: float  # 95% confidence interval of the mean difference
    high: float
    wins: int  # runs with x > y
    ties: int
    losses: int

    @property
    def above_zero(self) -> bool:
        """x is larger than y beyond chance: the whole confidence interval is above 0."""
        return self.low > 0.0

    @property
    def below_zero(self) -> bool:
        return self.high < 0.0

    def within(self, margin: float) -> bool:
        """Equivalence: the whole confidence interval lies inside (-margin, +margin)."""
        return -margin < self.low and self.high < margin

    def text(self, digits: int = 4) -> str:
        return f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"


def paired(x: np.ndarray, y: np.ndarray) -> Paired:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"paired difference needs the same runs, got shapes {x.shape} and {y.shape}")
    d = x - y
    n = d.size
    mean = float(np.mean(d)) if n else math.nan
    std = float(np.std(d, ddof=1)) if n > 1 else 0.0
    if n > 1:
        half = float(sps.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * std / math.sqrt(n)
    else:
        half = math.inf
    return Paired(
        n=n,
        mean=mean,
        std=std,
        low=mean - half,
        high=mean + half,
        wins=int(np.sum(d > 0)),
        ties=int(np.sum(d == 0)),
        losses=int(np.sum(d < 0)),
    )


def slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y on x (trend of a mean curve)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.size < 2:
        return 0.0
    xc = x - x.mean()
    return float(np.sum(xc * (y - y.mean())) / np.sum(xc * xc))
