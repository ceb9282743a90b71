"""The planner interface: one planning step, many runs side by side.

A planner is pure: it receives a :class:`PlanningState` (numpy arrays, no I/O, no clock) and
returns the next node of every MAV.  The leading axis R of every array is the run (a single live
mission is R = 1), so the offline Monte Carlo can step many runs in lockstep with one call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vehicles.core.quadtree import QuadTree


@dataclass(frozen=True)
class PlanningState:
    tree: QuadTree
    nodes: np.ndarray  # (R, A) int64: each MAV's current node, MAVs in the order U_1..U_A
    beliefs: np.ndarray  # (R, B, 2): believed target positions (x, y)
    alpha: float
    velocities: np.ndarray | None = None  # (R, B, 2): believed velocities, where known
    seen: np.ndarray | None = None  # (R, B) bool: target has a filter (else its belief is a guess)
    random: np.ndarray | None = None  # (R, A) uniforms in [0, 1) for randomised planners
    step_seconds: float = 1.0  # duration of one planning step (for planners that predict motion)
    # (ix, iy), each (R, B) int64: the leaf holding each belief, when the caller already has it (the
    # offline step computes it in its compiled pass); planners compute it from ``beliefs`` otherwise.
    belief_leaves: tuple[np.ndarray, np.ndarray] | None = None


class Planner(Protocol):
    name: str

    def plan(self, state: PlanningState) -> np.ndarray:
        """Next node of every MAV, shape (R, A); each one of its current node's options."""
        ...


def node_values(n: np.ndarray, r: np.ndarray, m: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. 14: v_k = (alpha n_k + (1 - alpha) n_k r_k) / (1 + m_k), elementwise.

    Every implementation (fast, literal, compiled) evaluates this very expression in this order,
    so that equal values compare equal and ties break identically everywhere.
    """
    return (alpha * n + (1.0 - alpha) * n * r) / (1.0 + m)
