"""n_k for every node at once: each believed target counted at its ancestor on every level.

Believed positions are located in the leaf grid (clamped to the region); the node holding a
target at depth d is found by shifting its leaf column/row, so one ``bincount`` over the
(eps x B) ancestor indices gives n_k for all kappa nodes of all runs -- O(eps B + kappa) array work
per step and no Python loop over nodes.
"""

from __future__ import annotations

import numpy as np

from gcs.model.quadtree import QuadTree
from gcs.model.sensor import ancestors


def target_counts(tree: QuadTree, beliefs: np.ndarray) -> np.ndarray:
    """Number of believed targets under every node: (R, B, 2) -> (R, kappa) float64."""
    runs = beliefs.shape[0]
    anc = ancestors(tree, beliefs[..., 0], beliefs[..., 1])  # (eps, R, B)
    flat = (anc + (np.arange(runs, dtype=np.int64) * tree.kappa)[None, :, None]).ravel()
    return np.bincount(flat, minlength=runs * tree.kappa).reshape(runs, tree.kappa).astype(np.float64)
