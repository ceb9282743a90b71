"""Where a MAV that joins a running mission enters the tree: the node of the largest v_k (Eq. 14) of all.

Algorithm 1 moves each MAV to the best of the 14 nodes around it; a spare that takes off to relieve
one whose battery is spent has no node yet.  It gets the node the paper's value ranks first over the
whole tree -- v_k = (alpha n_k + (1 - alpha) n_k r_k) / (1 + m_k), n_k the believed targets under k,
m_k the MAVs of the plan already at k -- ties going, as in the paper, to the deeper node, then to the
lower index.  From there it moves with Algorithm 1 like every other MAV.  Pure numpy.
"""

from __future__ import annotations

import numpy as np

from vehicles.core.quadtree import QuadTree


def entry_node(tree: QuadTree, beliefs: np.ndarray, alpha: float, occupied: list[int]) -> int:
    """The node a joining MAV starts from, given the believed targets (B, 2) and the others' nodes."""
    n = np.zeros(tree.kappa)
    b = np.asarray(beliefs, dtype=float).reshape(-1, 2)
    for d in range(1, tree.eps + 1):
        if len(b):
            np.add.at(n, tree.node_at(b[:, 0], b[:, 1], d), 1.0)
    m = np.bincount(np.asarray(occupied, dtype=np.int64), minlength=tree.kappa).astype(float)
    v = (alpha * n + (1.0 - alpha) * n * tree.resolution) / (1.0 + m)
    best = v.max()
    ties = np.flatnonzero(v == best)
    return int(ties[np.lexsort((ties, -tree.node_depth[ties]))][0])
