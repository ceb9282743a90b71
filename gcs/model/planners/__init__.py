"""Planners by name.  Each is pure (see ``base.Planner``); ``make_planner`` is the only registry."""

from __future__ import annotations

from collections.abc import Callable

from gcs.model.planners.acmommt import ACMOMMTPlanner
from gcs.model.planners.base import Planner, PlanningState, node_values
from gcs.model.planners.baselines import RandomPlanner, StaticRootPlanner
from gcs.model.planners.literal import LiteralPaperPlanner
from gcs.model.planners.lookahead import LookaheadPlanner
from gcs.model.planners.marginal import MarginalPlanner
from gcs.model.planners.optimal import OptimalPlanner
from gcs.model.planners.paper import PaperPlanner

PLANNERS: dict[str, Callable[[], Planner]] = {
    "paper": PaperPlanner,
    "paper-literal": LiteralPaperPlanner,
    "marginal": MarginalPlanner,
    "optimal": OptimalPlanner,
    "lookahead": LookaheadPlanner,
    "static-root": StaticRootPlanner,
    "random": RandomPlanner,
    "acmommt": ACMOMMTPlanner,
}


def make_planner(name: str) -> Planner:
    try:
        return PLANNERS[name]()
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(sorted(PLANNERS))}") from None


def planner_problem(name: str, mavs: int) -> str | None:
    """Why planner ``name`` cannot plan for ``mavs`` MAVs (None: it can), checked before anything runs."""
    if name not in PLANNERS:
        return f"planner.name = {name!r}: unknown planner (known: {', '.join(sorted(PLANNERS))})"
    limit = getattr(PLANNERS[name], "max_mavs", None)
    if limit is not None and mavs > limit:
        return f"mission.mavs = {mavs}: planner {name!r} handles at most {limit} MAVs"
    return None


__all__ = ["PLANNERS", "Planner", "PlanningState", "make_planner", "node_values", "planner_problem"]
