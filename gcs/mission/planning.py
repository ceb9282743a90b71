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
        self.last_seen = np.full(self.targets, -1, dtype=np.int64)  # the step of each target's last detection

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
            self.tracker.predict(
                elapsed=float(dt)
            )  # Q-bar scaled by the step's length (it lasts 2-30 s live)
        ids = np.array(sorted(t for t in detections if 0 <= t < self.targets), dtype=np.int64)
        z = np.array([detections[int(t)] for t in ids], dtype=float).reshape(-1, 2)
        self.tracker.update_all(Measurements(np.zeros(ids.size, dtype=np.int64), ids, z))
        self.last_seen[ids] = self.steps
        occ = occupancy(tree, nodes)
        if self.tracker.seen.all():  # as offline: once every target is seen, no more guesses are drawn
            guesses = np.zeros((1, self.targets, GUESSES, 2))
        else:
            guesses = self.streams.tracker.uniform(size=(1, self.targets, GUESSES, 2))
        beliefs = self.tracker.beliefs(tree, occ, guesses)
        cov = coverage(tree, occ, beliefs[..., 0], beliefs[..., 1])
        believed_g = float(instantaneous_g(cov.best_depth, tree.eps, self.alpha)[0])
        random = self.streams.planner.uniform(size=(1, nodes.shape[1]))
        new = (
            plan_step(
                self.planner,
                tree,
                self.alpha,
                nodes,
                beliefs,
                self.tracker.mean,
                self.tracker.seen,
                random,
                self.model.dt,
            )
            if nodes.shape[1]
            else nodes
        )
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

    def snapshot(self) -> dict:
        """Everything a restarted mission needs to go on planning exactly as this one would (plain values)."""
        t = self.tracker
        return {
            "tracker": {
                "mean": t.mean[0].tolist(),
                "cov": t.cov[0].tolist(),
                "seen": t.seen[0].tolist(),
                "last_seen": self.last_seen.tolist(),
            },
            "rng": {
                "tracker": self.streams.tracker.bit_generator.state,
                "planner": self.streams.planner.bit_generator.state,
            },
            "planner_steps": self.steps,
            "believed_sum": self.believed_sum,
            "alpha": self.alpha,
        }

    def restore(
        self, tracker: dict, rng: dict, planner_steps: int, believed_sum: float, alpha: float
    ) -> None:
        """Take back a :meth:`snapshot` (as the journal holds it); shapes are checked, nothing half-restored."""
        mean = np.asarray(tracker["mean"], dtype=float)
        cov = np.asarray(tracker["cov"], dtype=float)
        seen = np.asarray(tracker["seen"], dtype=bool)
        last = np.asarray(tracker["last_seen"], dtype=np.int64)
        b = self.targets
        if mean.shape != (b, 4) or cov.shape != (b, 3) or seen.shape != (b,) or last.shape != (b,):
            raise ValueError(
                f"tracker state of shapes {mean.shape}, {cov.shape}, {seen.shape}, {last.shape}: "
                f"this mission has {b} targets"
            )
        t_state, p_state = dict(rng["tracker"]), dict(rng["planner"])
        self.streams.tracker.bit_generator.state = t_state  # raises on a state of another generator
        self.streams.planner.bit_generator.state = p_state
        self.tracker.mean[0], self.tracker.cov[0], self.tracker.seen[0] = mean, cov, seen
        self.last_seen = last
        self.steps, self.believed_sum, self.alpha = int(planner_steps), float(believed_sum), float(alpha)

    @property
    def believed_g_mean(self) -> float:
        return self.believed_sum / self.steps if self.steps else 0.0
