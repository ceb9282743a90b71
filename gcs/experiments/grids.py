"""The grids of Section V: which missions each experiment runs.

A grid point is a handful of parameters on top of the base configuration (``config/paper.toml``
unless ``--config`` says otherwise); every other parameter keeps its configured value.  Points are
plain frozen dataclasses, so identical points requested by several experiments (fig5's two settings
are also points of fig7, fig10's u = 0 is fig7's A = 3, B = 8, alpha = 0.5, ...) are recognised and
simulated once when ``all`` runs them together.

Beyond Section V, ``relief`` (not part of ``all``) flies the demo field with batteries (:mod:`gcs.model.endurance`):
g and the MAVs airborne against the number of spares, for a few endurances, beside the constant-A run on the
same seeds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from gcs.model.planners import PLANNERS
from gcs.model.planners.optimal import MAX_MAVS as OPTIMAL_MAX_MAVS
from vehicles.core.config import LIVE_DEFAULT_CONFIG

NAMES = ("fig5", "fig7", "fig8", "fig9", "fig10", "planners")
EXTRA_NAMES = ("relief",)  # experiments beyond the paper, run by name only (not by ``all``)

FIG7_MAVS = (1, 2, 3, 5, 8)
FIG7_TARGETS = (4, 8, 16, 32, 64)
FIG7_ALPHAS = (0.1, 0.5, 0.9)
FIG8_DEPTHS = tuple(range(1, 8))
FIG8_ALPHAS = (0.1, 0.5, 0.9, 1.0)
FIG10_NOISE = (0.0, 1.0, 10.0, 100.0, 1000.0, 10000.0)
PLANNER_TEAMS = ((3, 8), (5, 32), (8, 64))
PLANNER_ALPHAS = (0.1, 0.5, 0.9)
# Every planner of the comparison, the paper's first (the reference of the paired differences).
# ``paper-literal`` is left out: it is the slow oracle of ``paper`` and makes the same moves.
COMPARED = ("paper", "marginal", "optimal", "lookahead", "acmommt", "random", "static-root")
RELIEF_SPARES = (0, 1, 2, 3)
RELIEF_ENDURANCES_S = (600.0, 1200.0, 2400.0)  # 10, 20 and 40 minutes of hover
RELIEF_STEPS = 300  # about 2.5 h of the demo field's transit steps: many batteries


@dataclass(frozen=True)
class GridPoint:
    """One mission setting: the parameters an experiment varies, None = keep the configured value."""

    planner: str = "paper"
    mavs: int | None = None
    targets: int | None = None
    alpha: float | None = None
    depth: int | None = None
    noise: float | None = None
    start: str | None = None
    endurance_s: float | None = (
        None  # relief: hover endurance (vehicle_model.endurance_s); None = no batteries
    )
    spares: int | None = None
    vehicle_model: str | None = None  # "instant" or "transit"
    steps: int | None = None  # Gamma of this point (--steps still wins)
    base: str | None = None  # the config file this point starts from when --config is not given

    def overrides(self) -> dict[str, object]:
        """Dotted config overrides, for ``gcs.config.load_config``."""
        dotted = {
            "planner.name": self.planner,
            "mission.mavs": self.mavs,
            "targets.count": self.targets,
            "planner.alpha": self.alpha,
            "tree.depth": self.depth,
            "sensor.noise": self.noise,
            "mission.start": self.start,
            "vehicle_model.endurance_s": self.endurance_s,
            "vehicle_model.spares": self.spares,
            "vehicle_model.kind": self.vehicle_model,
            "mission.steps": self.steps,
        }
        return {k: v for k, v in dotted.items() if v is not None}


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    points: tuple[GridPoint, ...]
    keep_trace: bool = False  # record g_t of every step (fig9)
    notes: tuple[str, ...] = field(default=())


def build(name: str, planner: str = "paper", compared: tuple[str, ...] = COMPARED) -> Experiment:
    """The experiment ``name`` with ``planner`` in place of the paper's (figures) or ``compared``."""
    if name == "fig5":
        pts = tuple(GridPoint(planner, mavs=3, targets=8, alpha=a) for a in (0.9, 0.1))
        return Experiment(name, "Observations by quad-tree depth (A = 3, B = 8)", pts)
    if name == "fig7":
        pts = tuple(
            GridPoint(planner, mavs=a, targets=b, alpha=al)
            for al in FIG7_ALPHAS
            for a in FIG7_MAVS
            for b in FIG7_TARGETS
        )
        return Experiment(name, "g against the number of targets B, for A MAVs and alpha", pts)
    if name == "fig8":
        pts = tuple(
            GridPoint(planner, mavs=3, targets=8, alpha=al, depth=e)
            for al in FIG8_ALPHAS
            for e in FIG8_DEPTHS
        )
        return Experiment(
            name,
            "g against the size of the quad-tree eps (A = 3, B = 8)",
            pts,
            notes=(
                (
                    "Panel (a) scores each tree with its own Eq. 13, r = 2**(d - eps): the leaves of every tree "
                    "have resolution 1, so a one-node tree observes everything at full resolution."
                ),
                (
                    f"Panel (b) holds z0 fixed across tree sizes: altitudes are those of the deepest tree "
                    f"(eps = {max(FIG8_DEPTHS)}) and r = 2**(d - {max(FIG8_DEPTHS)}), "
                    "rescaled from the per-depth "
                    "observation counts of the same runs (the planner still uses its own tree's r)."
                ),
            ),
        )
    if name == "fig9":
        pts = tuple(GridPoint(planner, mavs=3, targets=8, alpha=0.5, start=s) for s in ("root", "leaves"))
        return Experiment(
            name, "g_t over time: MAVs start at the root or at random leaves", pts, keep_trace=True
        )
    if name == "fig10":
        pts = tuple(GridPoint(planner, mavs=3, targets=8, alpha=0.5, noise=u) for u in FIG10_NOISE)
        return Experiment(name, "g and movement cost e against the observation noise R = u I", pts)
    if name == "planners":
        pts = tuple(
            GridPoint(p, mavs=a, targets=b, alpha=al)
            for a, b in PLANNER_TEAMS
            for al in PLANNER_ALPHAS
            for p in compared
            if not (p == "optimal" and a > OPTIMAL_MAX_MAVS)
        )
        return Experiment(
            name,
            "Planners on the same seeds and tracks",
            pts,
            notes=(f"`optimal` searches all 14**A joint moves and is run for A <= {OPTIMAL_MAX_MAVS} only.",),
        )
    if name == "relief":
        base = GridPoint(planner, vehicle_model="transit", steps=RELIEF_STEPS, base=str(LIVE_DEFAULT_CONFIG))
        pts = (base,) + tuple(
            replace(base, endurance_s=e, spares=k) for e in RELIEF_ENDURANCES_S for k in RELIEF_SPARES
        )
        return Experiment(
            name,
            "g against spares and battery endurance: missions longer than a battery",
            pts,
            notes=(
                (
                    "The demo field (the live default config) under the transit step model; each battery drains over "
                    "simulated time, a vehicle goes home by the live GCS's rule (1.5 x the way home plus [gcs] "
                    "battery_reserve), a spare takes its slot, a landed vehicle is a spare again after the swap "
                    "(vehicle_model.swap_s)."
                ),
                (
                    "The first row has no batteries (A constant): the reference of the paired differences, on the "
                    "same seeds and tracks.  MAVs up: the mean over steps of the MAVs observing, and over simulated "
                    "time (a step with fewer MAVs is often shorter, so the two differ)."
                ),
            ),
        )
    raise ValueError(f"unknown experiment {name!r}; known: {', '.join(NAMES + EXTRA_NAMES)} and all")


def compared_planners(requested: list[str] | None) -> tuple[str, ...]:
    """The planners of the ``planners`` experiment: the request (default all), the paper's always first."""
    chosen = list(COMPARED) if not requested else [p for p in requested if p != "paper"]
    unknown = [p for p in chosen if p not in PLANNERS]
    if unknown:
        raise ValueError(f"unknown planner {unknown[0]!r}; known: {', '.join(sorted(PLANNERS))}")
    return ("paper",) + tuple(dict.fromkeys(p for p in chosen if p != "paper"))
