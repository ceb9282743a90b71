"""``marginal``: sequential greedy on the marginal gain of the believed instantaneous objective.

The paper's v_k (Eq. 14) divides a node's worth by 1 + m_k, a proxy for "a teammate is already
here".  It still pays a MAV for targets a teammate already sees from a nearby node, or from the
parent, at equal or better resolution, so two MAVs often stack over the same targets.  Here U_1..U_A
choose in turn, as in Algorithm 1, but each option k is scored by what it adds to F (see
``objective``) given the nodes already chosen this step:

    gain(k) = sum over believed targets j in F_k of max(0, w_k - value_j),  w_k = alpha + (1-alpha) r_k

where value_j is what target j is already worth (0 if no chosen node holds it).  F is monotone
submodular and each MAV picks one of its options (a partition matroid), so this greedy is within 1/2
of the per-step optimum; ``optimal`` computes that optimum.  Ties keep the paper's priority order
(children, stay, neighbours anti-clockwise from East, parent).
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.planners.base import PlanningState
from gcs.model.planners.counts import belief_leaves
from gcs.model.planners.objective import claim, gain_inputs, marginal_gain


@numba.njit(cache=True)
def _greedy(
    tx: np.ndarray,  # (R, B)
    ty: np.ndarray,
    nodes: np.ndarray,  # (R, A)
    tables: tuple,  # objective.tree_tables
    resolution: np.ndarray,
    eps: int,
    alpha: float,
) -> np.ndarray:
    options = tables[0]
    runs, mavs = nodes.shape
    out = np.empty_like(nodes)
    value = np.zeros(tx.shape[1])
    for run in range(runs):
        value[:] = 0.0
        for i in range(mavs):
            here = nodes[run, i]
            best_k = here
            best_gain = -1.0
            for o in range(options.shape[1]):
                k = options[here, o]
                if k < 0:
                    break
                gain = marginal_gain(k, tx[run], ty[run], value, tables, resolution, eps, alpha)
                if gain > best_gain:
                    best_gain = gain
                    best_k = k
            out[run, i] = best_k
            claim(best_k, tx[run], ty[run], value, tables, resolution, eps, alpha)
    return out


class MarginalPlanner:
    """Sequential greedy on the marginal gain of F."""

    name = "marginal"

    def plan(self, state: PlanningState) -> np.ndarray:
        return _greedy(*gain_inputs(state, belief_leaves(state)))
