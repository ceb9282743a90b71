"""n_k: the believed targets under node k, counted by walking each target up its ancestors.

A target in leaf (ix, iy) lies under node ``offset(d) + (iy >> (eps-d)) * 2**(d-1) + (ix >> (eps-d))``
at every depth d, so adding 1 at those eps nodes for each of the B targets fills n_k for the whole
tree in O(eps B) -- no loop over the kappa nodes and no kappa-sized work per step.  The planners
call :func:`add_counts` inside their compiled loops on a scratch array they clean afterwards with
``sign = -1``; :func:`target_counts` is the same thing for every node of every run, as an array.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

from vehicles.core.quadtree import QuadTree

if TYPE_CHECKING:
    from gcs.model.planners.base import PlanningState


@numba.njit(cache=True)
def add_counts(counts: np.ndarray, ix: np.ndarray, iy: np.ndarray, eps: int, sign: float) -> None:
    """counts[k] += sign for every ancestor k of every leaf (ix[j], iy[j])."""
    for j in range(ix.size):
        for d in range(1, eps + 1):
            shift = eps - d
            n = 1 << (d - 1)
            counts[(n * n - 1) // 3 + (iy[j] >> shift) * n + (ix[j] >> shift)] += sign


@numba.njit(cache=True)
def needed_depths(nodes: np.ndarray, node_depth: np.ndarray, eps: int) -> np.ndarray:
    """Depths whose n_k a planner scoring the options of ``nodes`` reads: d - 1..d + 1 of each."""
    need = np.zeros(eps + 2, dtype=np.bool_)
    for i in range(nodes.size):
        d = node_depth[nodes[i]]
        need[d - 1] = need[d] = need[d + 1] = True
    out = np.empty(eps, dtype=np.int64)
    n = 0
    for d in range(1, eps + 1):
        if need[d]:
            out[n] = d
            n += 1
    return out[:n]


@numba.njit(cache=True)
def fill_counts(counts: np.ndarray, ix: np.ndarray, iy: np.ndarray, eps: int, depths: np.ndarray) -> None:
    """n_k at the listed depths (ascending), into a zeroed ``counts``; undo with :func:`clear_counts`.

    A depth whose next-deeper level was just filled and has at most B nodes is summed from its
    children (4**d additions) instead of walking the B targets again; the counts are integers, so
    both give the same numbers.
    """
    b = ix.size
    for q in range(depths.size - 1, -1, -1):
        d = depths[q]
        below = q + 1 < depths.size and depths[q + 1] == d + 1
        if below and (1 << (2 * d)) <= b:
            n = 1 << (d - 1)
            first, child_first = (n * n - 1) // 3, (4 * n * n - 1) // 3
            for cy in range(n):
                for cx in range(n):
                    c = child_first + (2 * cy) * (2 * n) + 2 * cx
                    counts[first + cy * n + cx] = (counts[c] + counts[c + 1]) + (
                        counts[c + 2 * n] + counts[c + 2 * n + 1]
                    )
        else:
            shift = eps - d
            n = 1 << (d - 1)
            first = (n * n - 1) // 3
            for j in range(b):
                counts[first + (iy[j] >> shift) * n + (ix[j] >> shift)] += 1.0


@numba.njit(cache=True)
def clear_counts(counts: np.ndarray, ix: np.ndarray, iy: np.ndarray, eps: int, depths: np.ndarray) -> None:
    """Zero what :func:`fill_counts` wrote: small levels wholesale, large ones target by target."""
    b = ix.size
    for q in range(depths.size):
        d = depths[q]
        n = 1 << (d - 1)
        first = (n * n - 1) // 3
        if n * n <= b:
            counts[first : first + n * n] = 0.0
        else:
            shift = eps - d
            for j in range(b):
                counts[first + (iy[j] >> shift) * n + (ix[j] >> shift)] = 0.0


def leaf_coords(tree: QuadTree, beliefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leaf column and row of believed positions (R, B, 2), clamped to the region, contiguous int64."""
    ix, iy = tree.leaf_xy(beliefs[..., 0], beliefs[..., 1])
    return np.ascontiguousarray(ix, dtype=np.int64), np.ascontiguousarray(iy, dtype=np.int64)


def belief_leaves(state: PlanningState) -> tuple[np.ndarray, np.ndarray]:
    """The leaf of every belief: handed in by the caller, or computed here (same numbers)."""
    if state.belief_leaves is not None:
        return state.belief_leaves
    return leaf_coords(state.tree, state.beliefs)


def target_counts(tree: QuadTree, beliefs: np.ndarray) -> np.ndarray:
    """Number of believed targets under every node: (R, B, 2) -> (R, kappa) float64."""
    ix, iy = leaf_coords(tree, beliefs)
    out = np.zeros((beliefs.shape[0], tree.kappa))
    for r in range(out.shape[0]):
        add_counts(out[r], ix[r], iy[r], tree.eps, 1.0)
    return out
