"""A literal, slow transcription of Algorithm 1 -- the test oracle for the fast planners.

Nothing here is vectorised or clever: every node's n_k is counted by testing every believed
target against the node's cell, v_k is evaluated for all kappa nodes (lines 21-23), the options
are listed in the temp order of lines 25-26 and the first maximum is taken (line 27).  Use it on
small trees only.
"""

from __future__ import annotations

import numpy as np

from gcs.model.planners.base import PlanningState, node_values
from vehicles.core.quadtree import QuadTree


def targets_under(tree: QuadTree, k: int, beliefs: np.ndarray) -> int:
    """n_k: believed targets whose position lies in node k's cell (same half-open rule as the tree)."""
    return sum(bool(tree.contains(k, float(x), float(y))) for x, y in beliefs)


def move_mavs(tree: QuadTree, nodes: list[int], beliefs: np.ndarray, alpha: float) -> list[int]:
    """Procedure MOVEMAVS for one run: current nodes Y^t -> new nodes Y^{t+1}."""
    a = len(nodes)
    new: list[int] = list(nodes)
    n = [targets_under(tree, k, beliefs) for k in range(tree.kappa)]
    r = [1.0 / 2 ** (tree.eps - tree.coords(k)[0]) for k in range(tree.kappa)]
    for i in range(a):  # line 15
        # m_k: the other MAVs -- U_1..U_{i-1} at their new node, U_{i+1}..U_A at their current one.
        m = [0] * tree.kappa
        for j in range(a):
            if j < i:
                m[new[j]] += 1
            elif j > i:
                m[nodes[j]] += 1
        v = [float(node_values(float(n[k]), r[k], float(m[k]), alpha)) for k in range(tree.kappa)]  # 21-23
        s = nodes[i]  # line 24
        temp = (
            tree.children(s) + [s] + tree.neighbours(s) + ([] if tree.parent(s) is None else [tree.parent(s)])
        )
        best = temp[0]
        for k in temp:  # line 27: first maximum in priority order
            if v[k] > v[best]:
                best = k
        new[i] = best
    return new


class LiteralPaperPlanner:
    name = "paper-literal"

    def plan(self, state: PlanningState) -> np.ndarray:
        out = np.empty_like(state.nodes)
        for run in range(state.nodes.shape[0]):
            out[run] = move_mavs(
                state.tree, [int(k) for k in state.nodes[run]], state.beliefs[run], state.alpha
            )
        return out
