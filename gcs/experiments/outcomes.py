"""Per-run outcomes of an experiment's settings, and the derived quantities the figures need.

Everything here is computed from ``BatchResult`` (g, Upsilon, Psi, cost, the per-depth observation
counts and, for fig9, g_t): nothing is re-simulated and the core metrics are untouched.

The fixed-z0 reading of fig8 rescales Psi from the per-depth counts: a target observed at depth d
has resolution r = 2**(d - eps_ref) when all trees share the altitudes of the deepest one
(eps_ref levels, lowest altitude z0), instead of Eq. 13's r = 2**(d - eps) of its own tree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.experiments.grids import Experiment, GridPoint
from gcs.model.spec import MissionSpec
from gcs.offline_mission import BatchResult

FIRST_STEPS = 50  # fig9: "notice first 50 time steps"


@dataclass(frozen=True)
class SettingOutcome:
    """One setting of an experiment and its runs."""

    point: GridPoint
    spec: MissionSpec
    result: BatchResult

    @property
    def norm(self) -> float:
        return float(self.spec.targets.count * self.spec.steps)

    @property
    def a_metric(self) -> np.ndarray:
        """Normalised CMOMMT A-metric, Upsilon / (B Gamma): the share of target-steps observed."""
        return self.result.upsilon / self.norm

    @property
    def psi_norm(self) -> np.ndarray:
        return self.result.psi / self.norm

    @property
    def depth_share(self) -> np.ndarray:
        """(R, eps) share of *observed* target-steps at each depth (0 where nothing was observed)."""
        counts = self.result.depth_counts.astype(np.float64)
        total = counts.sum(axis=1, keepdims=True)
        return np.divide(counts, total, out=np.zeros_like(counts), where=total > 0)

    @property
    def mean_depth(self) -> np.ndarray:
        """(R,) mean depth of the observed target-steps (NaN for a run that observed nothing)."""
        counts = self.result.depth_counts.astype(np.float64)
        total = counts.sum(axis=1)
        depths = np.arange(1, counts.shape[1] + 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (counts * depths).sum(axis=1) / total

    def psi_reference(self, eps_ref: int) -> np.ndarray:
        """Psi with r = 2**(d - eps_ref) (all trees at the altitudes of an eps_ref-level tree)."""
        counts = self.result.depth_counts.astype(np.float64)
        depths = np.arange(1, counts.shape[1] + 1)
        return (counts * 2.0 ** (depths - eps_ref)).sum(axis=1)

    def g_reference(self, eps_ref: int) -> np.ndarray:
        a = self.spec.alpha
        return (a * self.result.upsilon + (1.0 - a) * self.psi_reference(eps_ref)) / self.norm

    @property
    def g_first(self) -> np.ndarray:
        """Mean g_t over the first FIRST_STEPS steps (all steps if the mission is shorter)."""
        return self.result.g_trace[:, :FIRST_STEPS].mean(axis=1)

    @property
    def g_second_half(self) -> np.ndarray:
        trace = self.result.g_trace
        return trace[:, trace.shape[1] // 2 :].mean(axis=1)


@dataclass(frozen=True)
class ExperimentOutcome:
    experiment: Experiment
    outcomes: tuple[SettingOutcome, ...]

    @property
    def name(self) -> str:
        return self.experiment.name

    def find(self, **params: object) -> SettingOutcome:
        """The single outcome whose point has these parameter values."""
        hits = [o for o in self.outcomes if all(getattr(o.point, k) == v for k, v in params.items())]
        if len(hits) != 1:
            raise KeyError(f"{self.name}: {len(hits)} settings match {params}")
        return hits[0]

    def values(self, field: str) -> list:
        """Distinct values of a point parameter, in grid order."""
        return list(dict.fromkeys(getattr(o.point, field) for o in self.outcomes))

    @property
    def max_depth(self) -> int:
        return max(o.spec.tree.eps for o in self.outcomes)


def collect(
    experiment: Experiment, specs: dict[GridPoint, MissionSpec], results: dict[MissionSpec, BatchResult]
) -> ExperimentOutcome:
    return ExperimentOutcome(
        experiment, tuple(SettingOutcome(p, specs[p], results[specs[p]]) for p in experiment.points)
    )
