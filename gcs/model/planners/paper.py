"""The paper's planner (Algorithm 1, Eq. 14), fast.

For MAV U_i, taken in order U_1..U_A, every option k of its current node is scored with
v_k = (alpha n_k + (1 - alpha) n_k r_k) / (1 + m_k), where m_k counts the *other* MAVs at k:
those already assigned this step at their new node, the rest at their current node.  The first
option with the maximum value in priority order wins (children NW, NE, SE, SW -- the paper's
k1..k4, which run clockwise --, current, same-level neighbours anti-clockwise from East, parent),
which is the paper's tie-breaking: deeper first, then, among the same-level neighbours, the first
in the anti-clockwise direction.

Speed: the whole step is one numba-compiled call per batch: n_k is filled by walking each believed
target up its ancestors (``counts.add_counts``) on a scratch array reused across runs, and the
sequential loop over MAVs touches only the <= 14 options of each -- O(eps B + 14 A) per run and
nothing proportional to the kappa nodes.  The options of a MAV at depth d lie at depths d - 1..d + 1
and only its current node's options are ever scored, so n_k is filled only at the depths next to
some MAV's (``counts.needed_depths``), and a small level is summed from its children rather than
walked again (``counts.fill_counts``): a team spread over the top three levels walks one ancestor
per target instead of eps.  The counts are integers, so the values, and the ties, are exactly
those of the full table.  ``literal.py`` keeps the slow, line-by-line transcription
that tests compare this against.
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.planners.base import PlanningState
from gcs.model.planners.counts import belief_leaves, clear_counts, fill_counts, needed_depths


@numba.njit(cache=True)
def _assign_sequentially(
    ix: np.ndarray,  # (R, B) int64: leaf column of each believed target
    iy: np.ndarray,  # (R, B) int64: leaf row
    eps: int,
    resolution: np.ndarray,  # (kappa,) r_k
    options: np.ndarray,  # (kappa, 14) int64, -1 padded, priority order
    node_depth: np.ndarray,  # (kappa,) int64
    nodes: np.ndarray,  # (R, A) int64 current nodes
    alpha: float,
) -> np.ndarray:
    runs, mavs = nodes.shape
    out = nodes.copy()
    occupied = np.zeros(resolution.shape[0], dtype=np.int64)  # m_k scratch, cleaned after each run
    counts = np.zeros(resolution.shape[0])  # n_k scratch, cleaned after each run
    for run in range(runs):
        depths = needed_depths(nodes[run], node_depth, eps)
        fill_counts(counts, ix[run], iy[run], eps, depths)
        for i in range(mavs):
            occupied[nodes[run, i]] += 1  # everyone starts at their current node
        for i in range(mavs):
            here = nodes[run, i]
            occupied[here] -= 1  # U_i is not one of "the other MAVs"
            best_k = -1
            best_v = -1.0
            for j in range(options.shape[1]):
                k = options[here, j]
                if k < 0:
                    break
                n = counts[k]
                # Same expression, same order as base.node_values (ties must agree exactly).
                v = (alpha * n + (1.0 - alpha) * n * resolution[k]) / (1.0 + occupied[k])
                if v > best_v:
                    best_v = v
                    best_k = k
            out[run, i] = best_k
            occupied[best_k] += 1
        for i in range(mavs):
            occupied[out[run, i]] -= 1
        clear_counts(counts, ix[run], iy[run], eps, depths)
    return out


class PaperPlanner:
    """Greedy sequential assignment on v_k (Eq. 14)."""

    name = "paper"

    def plan(self, state: PlanningState) -> np.ndarray:
        tree = state.tree
        ix, iy = belief_leaves(state)
        return _assign_sequentially(
            ix,
            iy,
            tree.eps,
            tree.resolution,
            tree.option_table,
            tree.node_depth,
            np.ascontiguousarray(state.nodes, dtype=np.int64),
            float(state.alpha),
        )
