"""n_k for every node at once: a per-leaf histogram of believed targets summed up the tree.

Believed positions are located in the leaf grid (clamped to the region), counted per leaf with
one ``bincount``, and each coarser level is the 2x2 block sum of the level below -- O(kappa) array
work per step and no Python loop over nodes.
"""

from __future__ import annotations

import numpy as np

from gcs.model.quadtree import QuadTree


def target_counts(tree: QuadTree, beliefs: np.ndarray) -> np.ndarray:
    """Number of believed targets under every node: (R, B, 2) -> (R, kappa) float64."""
    runs = beliefs.shape[0]
    n = tree.leaves_per_side
    ix, iy = tree.leaf_xy(beliefs[..., 0], beliefs[..., 1])
    flat = (np.arange(runs)[:, None] * (n * n) + iy * n + ix).ravel()
    level = np.bincount(flat, minlength=runs * n * n).reshape(runs, n, n).astype(np.float64)
    levels = [level]
    while level.shape[1] > 1:
        h = level.shape[1] // 2
        level = level.reshape(runs, h, 2, h, 2).sum(axis=(2, 4))
        levels.append(level)
    return np.concatenate([lv.reshape(runs, -1) for lv in reversed(levels)], axis=1)
