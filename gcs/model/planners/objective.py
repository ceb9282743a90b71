"""The believed instantaneous objective, shared by the planners that go beyond the paper.

The paper scores a mission with g (Eq. 11), whose per-step form is g_t (Eq. 15, with the maximum
over MAVs, see ``metrics``).  The planners here optimise that very quantity on what the ground
station *believes*:

    F(Y) = 1/B sum_j [alpha * covered_j(Y) + (1 - alpha) * rhat_j(Y)]

where target j is placed at its believed position, ``covered_j`` says some chosen node's cell holds
it and ``rhat_j`` is the best normalised resolution among those nodes (Eq. 9, 13).  A target covered
at depth d is therefore worth ``w_d = alpha + (1 - alpha) r_d`` and an uncovered one 0, and F is a
weighted coverage function: monotone and submodular in the set of chosen nodes (the reason greedy
is within 1/2 of the per-step optimum).

:func:`believed_objective` evaluates F with the very code the metrics use (``sensor.coverage`` and
``metrics.instantaneous_g``), so a planner's objective and the score it is judged by cannot drift
apart.  The compiled kernels test membership with integer leaf coordinates: target j lies in node k
at depth d exactly when ``(leaf_ix_j >> (eps - d), leaf_iy_j >> (eps - d)) == (ix_k, iy_k)``, the
same half-open cells as ``QuadTree.node_at``.
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.metrics import instantaneous_g
from gcs.model.planners.base import PlanningState
from gcs.model.planners.counts import leaf_coords  # noqa: F401 - re-exported for the planners
from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import coverage, occupancy


def believed_objective(tree: QuadTree, nodes: np.ndarray, beliefs: np.ndarray, alpha: float) -> np.ndarray:
    """F of the nodes ``nodes`` (R, A) on believed positions ``beliefs`` (R, B, 2): shape (R,)."""
    occ = occupancy(tree, np.asarray(nodes, dtype=np.int64))
    cov = coverage(tree, occ, beliefs[..., 0], beliefs[..., 1])
    return instantaneous_g(cov.best_depth, tree.eps, alpha)


TreeTables = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def tree_tables(tree: QuadTree) -> TreeTables:
    """What the compiled planners read of the tree, as one argument: the option table (kappa, 14),
    and each node's depth, column and row (kappa,).  One tuple, so that every kernel's signature and
    every call site does not spell the four out."""
    return (tree.option_table, tree.node_depth, tree.node_ix, tree.node_iy)


def gain_inputs(state: PlanningState, leaves: tuple[np.ndarray, np.ndarray]) -> tuple:
    """The arguments the marginal-gain kernels (``marginal``, ``lookahead``) start with: the targets'
    leaf columns and rows ``leaves`` (each (..., R, B) int64), the MAVs' nodes, the tree's tables,
    its per-node resolution, eps and alpha."""
    tree = state.tree
    tx, ty = leaves
    nodes = np.ascontiguousarray(state.nodes, dtype=np.int64)
    return tx, ty, nodes, tree_tables(tree), tree.resolution, tree.eps, float(state.alpha)


@numba.njit(cache=True, inline="always")
def node_weight(k, tables, resolution, eps, alpha):  # pragma: no cover - compiled
    """Node k's worth w_k = alpha + (1 - alpha) r_k, and what a membership test compares: the shift
    from leaf coordinates to k's depth, and k's column and row."""
    _, node_depth, node_ix, node_iy = tables
    return alpha + (1.0 - alpha) * resolution[k], eps - node_depth[k], node_ix[k], node_iy[k]


@numba.njit(cache=True)
def marginal_gain(k, tx, ty, value, tables, resolution, eps, alpha):  # pragma: no cover - compiled
    """F gained (times B) by adding node k to the nodes already chosen, summarised by ``value``
    (B,), what each target is already worth this step (0 = uncovered); ``tx``, ``ty`` (B,) are the
    targets' leaf columns and rows in one run."""
    w, shift, kx, ky = node_weight(k, tables, resolution, eps, alpha)
    gain = 0.0
    for j in range(tx.shape[0]):
        if (tx[j] >> shift) == kx and (ty[j] >> shift) == ky and w > value[j]:
            gain += w - value[j]
    return gain


@numba.njit(cache=True)
def claim(k, tx, ty, value, tables, resolution, eps, alpha):  # pragma: no cover - compiled
    """Record that node k is chosen: every target it holds is now worth at least ``w_k``."""
    w, shift, kx, ky = node_weight(k, tables, resolution, eps, alpha)
    for j in range(tx.shape[0]):
        if (tx[j] >> shift) == kx and (ty[j] >> shift) == ky and w > value[j]:
            value[j] = w
