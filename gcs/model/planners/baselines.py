"""Baselines a reviewer asks for: ``static-root`` (do nothing clever) and ``random`` (no planning).

Both obey the same movement rules as every planner (one of the 14 options per step), so they show
what the quad-tree and its options give for free:

* ``static-root``: every MAV climbs to the root (one level per step, via the parent option) and hovers
  there.  From the paper's default start (the root) that is "all MAVs hover at the root": every
  target is always observed at the lowest resolution, g = alpha + (1 - alpha) / 2**(eps - 1).
* ``random``: each MAV takes one of its current node's options uniformly at random.  The choice uses
  ``state.random`` (one uniform per run and MAV, drawn from the run's own planner stream), never a
  generator of its own, so results stay deterministic and independent of batching and workers.
"""

from __future__ import annotations

import numpy as np

from gcs.model.planners.base import PlanningState


class StaticRootPlanner:
    """Every MAV moves to its parent until it reaches the root, then stays."""

    name = "static-root"

    def plan(self, state: PlanningState) -> np.ndarray:
        tree = state.tree
        nodes = np.asarray(state.nodes, dtype=np.int64)
        last = tree.option_count[nodes] - 1  # the parent is the last option of every non-root node
        parent = tree.option_table[nodes, last]
        return np.where(nodes == 0, 0, parent)


class RandomPlanner:
    """Uniform choice among the current node's options, driven by ``state.random``."""

    name = "random"

    def plan(self, state: PlanningState) -> np.ndarray:
        if state.random is None:
            raise ValueError("planner 'random' needs state.random, one uniform in [0, 1) per run and MAV")
        tree = state.tree
        nodes = np.asarray(state.nodes, dtype=np.int64)
        u = np.asarray(state.random, dtype=np.float64)
        if u.shape != nodes.shape:
            raise ValueError(f"planner 'random': state.random has shape {u.shape}, expected {nodes.shape}")
        count = tree.option_count[nodes]
        pick = np.minimum((u * count).astype(np.int64), count - 1)
        return tree.option_table[nodes, pick]
