"""One live planning step: the offline simulator's step, fed by real detections.

Exactly the core ``gcs simulate`` uses -- :class:`~gcs.model.tracker.BatchTracker` and the planner
from :func:`~gcs.model.planners.make_planner`, with R = 1 -- in the same order (observe at Y^t,
predict, fuse, believe, plan Y^{t+1}).  Two things differ, because the world is real:

* a live step lasts as long as it lasts (transit, settling), so the tracker predicts over the
  measured vehicle-time since the previous step instead of a fixed ``step_seconds``;
* only the vehicles still on the link take part; a lost vehicle leaves the plan (A shrinks) and
  rejoins at its last node when it is heard again.

No I/O and no clock here: the caller hands in plain arrays, so a step can be replayed from the
mission log and tested on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import Config
from gcs.model.metrics import instantaneous_g
from gcs.model.planners import PlanningState, make_planner
from gcs.model.spec import GUESSES, plan_step, tracker_model
from gcs.model.tracker import BatchTracker
from vehicles.core.randomness import run_streams
from vehicles.core.sensor import Measurements, coverage, occupancy


@dataclass(frozen=True)
class StepOutcome:
    nodes: np.ndarray  # (A,) new nodes, in the order of the input nodes
    beliefs: np.ndarray  # (B, 2)
    seen: np.ndarray  # (B,) bool
    believed_g: float  # instantaneous g of the beliefs under the current nodes (Eq. 15 with max)
    believed_observed: int
    detections_used: int


class LivePlanner:
    """Tracker + planner for one live mission (R = 1)."""

    def __init__(self, cfg: Config) -> None:
        self.tree = cfg.tree_geometry()
        self.targets = cfg.targets.count
        self.alpha = cfg.planner.alpha
        self.planner = make_planner(cfg.planner.name)
        self.model = tracker_model(cfg)
        self.tracker = BatchTracker(self.model, 1, self.targets, self.tree.length, self.tree.width)
        self.streams = run_streams(cfg.simulation.seed, 0)
        self.steps = 0
        self.believed_sum = 0.0

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the planner and the tracker before anything flies,
        so the first step does not stall the event loop -- and with it the heartbeats and setpoints."""
        nodes = np.zeros((1, 1), dtype=np.int64)
        beliefs = np.full((1, self.targets, 2), 0.5) * np.array([self.tree.length, self.tree.width])
        self.planner.plan(PlanningState(tree=self.tree, nodes=nodes, beliefs=beliefs, alpha=self.alpha))
        scratch = BatchTracker(self.model, 1, self.targets, self.tree.length, self.tree.width)
        scratch.update_all(Measurements(np.zeros(1, np.int64), np.zeros(1, np.int64), beliefs[0, :1]))
        scratch.predict()

    def step(self, nodes: np.ndarray, detections: dict[int, tuple[float, float]], dt: float) -> StepOutcome:
        """Observe at ``nodes`` (A,), fuse ``detections`` (target id -> x, y), plan the next nodes.

        ``dt`` is the vehicle-time since the previous step (ignored on the first).
        """
        tree = self.tree
        nodes = np.asarray(nodes, dtype=np.int64).reshape(1, -1)
        if self.steps > 0 and dt > 0:
            self.tracker.predict(elapsed=float(dt))  # Q-bar scaled by the step's length (it lasts 2-30 s live)
        ids = np.array(sorted(t for t in detections if 0 <= t < self.targets), dtype=np.int64)
        z = np.array([detections[int(t)] for t in ids], dtype=float).reshape(-1, 2)
        self.tracker.update_all(Measurements(np.zeros(ids.size, dtype=np.int64), ids, z))
        occ = occupancy(tree, nodes)
        if self.tracker.seen.all():  # as offline: once every target is seen, no more guesses are drawn
            guesses = np.zeros((1, self.targets, GUESSES, 2))
        else:
            guesses = self.streams.tracker.uniform(size=(1, self.targets, GUESSES, 2))
        beliefs = self.tracker.beliefs(tree, occ, guesses)
        cov = coverage(tree, occ, beliefs[..., 0], beliefs[..., 1])
        believed_g = float(instantaneous_g(cov.best_depth, tree.eps, self.alpha)[0])
        random = self.streams.planner.uniform(size=(1, nodes.shape[1]))
        new = plan_step(self.planner, tree, self.alpha, nodes, beliefs, self.tracker.mean, self.tracker.seen,
                        random, self.model.dt) if nodes.shape[1] else nodes
        self.steps += 1
        self.believed_sum += believed_g
        return StepOutcome(
            nodes=new[0].copy(),
            beliefs=beliefs[0].copy(),
            seen=self.tracker.seen[0].copy(),
            believed_g=believed_g,
            believed_observed=int(cov.observed.sum()),
            detections_used=int(ids.size),
        )

    @property
    def believed_g_mean(self) -> float:
        return self.believed_sum / self.steps if self.steps else 0.0
