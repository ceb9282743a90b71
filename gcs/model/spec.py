"""One mission's models resolved from the config, and the planning step the offline and live missions share.

The offline simulator (:mod:`gcs.offline_mission`, R runs in lockstep) and the live mission
(:mod:`gcs.mission.planning`, R = 1) fly the same paper: the same start nodes, the same tracker
model, the same number of guesses for a never-seen target and the same call of the planner.  They
live here, below both, so the live mission never imports the offline simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import Config
from gcs.model.endurance import ReliefSpec, relief_spec
from gcs.model.planners import Planner, PlanningState
from gcs.model.tracker import TrackerModel
from gcs.model.transit import TransitModel
from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import SensorModel
from vehicles.core.targets import TargetModel

GUESSES = 4  # candidate points per step for a never-seen target's believed position


def tracker_model(cfg: Config) -> TrackerModel:
    """The ground station's filter: Q-bar from ``[tracker]``, R from the sensor, one step of ``mission``."""
    return TrackerModel(
        process_noise=cfg.tracker.process_noise,
        measurement_noise=cfg.sensor.noise,
        initial_position_var=cfg.tracker.initial_position_var,
        initial_velocity_var=cfg.tracker.initial_velocity_var,
        dt=cfg.mission.step_seconds,
    )


@dataclass(frozen=True)
class MissionSpec:
    """Everything one offline mission needs, resolved from a :class:`Config`."""

    tree: QuadTree
    targets: TargetModel
    sensor: SensorModel
    tracker: TrackerModel
    planner: str
    alpha: float
    mavs: int
    steps: int
    start: str
    dt: float
    seed: int
    transit: TransitModel | None = (
        None  # a real-vehicle step ([vehicle_model] kind = "transit"); None: dt each
    )
    relief: ReliefSpec | None = None  # batteries and spares ([vehicle_model] endurance_s); None: A constant

    @staticmethod
    def from_config(cfg: Config) -> MissionSpec:
        return MissionSpec(
            tree=cfg.tree_geometry(),
            targets=cfg.target_model(),
            sensor=cfg.sensor_model(),
            tracker=tracker_model(cfg),
            planner=cfg.planner.name,
            alpha=cfg.planner.alpha,
            mavs=cfg.mission.mavs,
            steps=cfg.mission.steps,
            start=cfg.mission.start,
            dt=cfg.mission.step_seconds,
            seed=cfg.simulation.seed,
            transit=cfg.vehicle_model.transit(cfg.gcs.vertical_spacing_m),
            relief=relief_spec(cfg),
        )


def start_nodes(spec: MissionSpec, rng: np.random.Generator) -> np.ndarray:
    """Y^0: every MAV at the root, or each at a uniformly random leaf."""
    if spec.start == "root":
        return np.zeros(spec.mavs, dtype=np.int64)
    leaves = 4 ** (spec.tree.eps - 1)
    return spec.tree.leaf_offset + rng.integers(0, leaves, size=spec.mavs)


def plan_step(
    planner: Planner,
    tree: QuadTree,
    alpha: float,
    nodes: np.ndarray,
    beliefs: np.ndarray,
    mean: np.ndarray,
    seen: np.ndarray,
    random: np.ndarray,
    step_seconds: float,
    belief_leaves: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Y^t and the beliefs -> Y^{t+1} (R, A): the paper's planning step, offline and live alike.

    ``mean`` is the tracker's (R, B, 4) state; the planners read the velocities as a view of it, only
    during the call.  ``belief_leaves`` are the beliefs' leaf cells when the caller has them already
    (the fused offline step does), else the planner derives them.
    """
    state = PlanningState(
        tree=tree,
        nodes=nodes,
        beliefs=beliefs,
        alpha=alpha,
        velocities=mean[..., 1::2],
        seen=seen,
        random=random,
        step_seconds=step_seconds,
        belief_leaves=belief_leaves,
    )
    return planner.plan(state)


def plan_masked(
    planner: Planner,
    tree: QuadTree,
    alpha: float,
    nodes: np.ndarray,
    beliefs: np.ndarray,
    mean: np.ndarray,
    seen: np.ndarray,
    random: np.ndarray,
    step_seconds: float,
    belief_leaves: tuple[np.ndarray, np.ndarray] | None,
    active: np.ndarray,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`plan_step` over the MAVs of ``active`` (R, A) only, in ``rows`` (default all): the others keep
    their nodes and are no one's "other MAV" -- the planner runs with whatever A is airborne, as live.

    Runs are grouped by their mask, one planner call per group with the active columns (their random numbers
    those of their slots), so a run's plan never depends on the other runs of its batch.
    """
    out = np.array(nodes, dtype=np.int64, copy=True)
    rows = np.arange(nodes.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        return out
    patterns, inverse = np.unique(active[rows], axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    for p, pattern in enumerate(patterns):
        cols = np.flatnonzero(pattern)
        if cols.size == 0:
            continue
        rr = rows[inverse == p]
        sel = np.ix_(rr, cols)
        leaves = None if belief_leaves is None else (belief_leaves[0][rr], belief_leaves[1][rr])
        out[sel] = plan_step(
            planner,
            tree,
            alpha,
            nodes[sel],
            beliefs[rr],
            mean[rr],
            seen[rr],
            random[sel],
            step_seconds,
            belief_leaves=leaves,
        )
    return out
