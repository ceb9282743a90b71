"""``optimal``: exhaustive search over the joint moves of all MAVs for one step (A <= 4).

The per-step upper reference: of all combinations of one option per MAV (at most 14**A), take the
one that maximises the believed instantaneous objective F (see ``objective``).  No planner that
decides one step at a time on the same beliefs can score a higher F, which the tests check on random
states; what remains between ``optimal`` and a planner is the price of its shortcuts, and what
remains above ``optimal`` is the value of looking further ahead (``lookahead``).

Making 14**4 = 38 416 combinations per run and step affordable:

* Each option is reduced to its *profile*: the set of believed targets its cell holds (a bitmask,
  one uint64 word per 64 targets) and its depth.  Options with the same profile add exactly the same
  to F whatever the teammates do, so only the first in priority order is kept; every option whose
  cell holds no believed target has the same (empty) profile.  With few targets most MAVs are left
  with a handful of profiles.
* A combination is scored with bit operations: visit the chosen profiles from the deepest up, count
  the targets each adds that no deeper one already holds (popcount of ``mask & ~covered``), and sum
  the counts per depth times w_d = alpha + (1 - alpha) r_d.
* Combinations are enumerated in lexicographic order of the MAVs' option priority (U_1 most
  significant) and only a strictly better one replaces the incumbent, so ties resolve to the same
  priority order as the paper's planner.  The loop is compiled with numba.
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.planners.base import PlanningState
from gcs.model.planners.objective import leaf_coords, tree_tables
from vehicles.core.quadtree import MAX_OPTIONS

MAX_MAVS = 4


@numba.njit(cache=True, inline="always")
def _popcount(x: np.uint64) -> int:
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return int((x * np.uint64(0x0101010101010101)) >> np.uint64(56))


@numba.njit(cache=True)
def _exhaustive(
    tx: np.ndarray,  # (R, B)
    ty: np.ndarray,
    nodes: np.ndarray,  # (R, A)
    tables: tuple,  # objective.tree_tables
    weight: np.ndarray,  # (eps + 1,) w_d, weight[0] = 0 for the empty profile
    eps: int,
) -> np.ndarray:
    options, node_depth, node_ix, node_iy = tables
    runs, mavs = nodes.shape
    b = tx.shape[1]
    words = (b + 63) // 64
    out = np.empty_like(nodes)
    mask = np.zeros((mavs, MAX_OPTIONS, words), dtype=np.uint64)
    depth = np.zeros((mavs, MAX_OPTIONS), dtype=np.int64)
    node = np.zeros((mavs, MAX_OPTIONS), dtype=np.int64)
    count = np.zeros(mavs, dtype=np.int64)
    cand = np.zeros(words, dtype=np.uint64)
    covered = np.zeros(words, dtype=np.uint64)
    per_depth = np.zeros(eps + 1, dtype=np.int64)
    idx = np.zeros(mavs, dtype=np.int64)
    order = np.zeros(mavs, dtype=np.int64)
    best = np.zeros(mavs, dtype=np.int64)
    for run in range(runs):
        # ---- profiles of every MAV's options, duplicates dropped (first in priority order kept)
        for i in range(mavs):
            here = nodes[run, i]
            n = 0
            for o in range(options.shape[1]):
                k = options[here, o]
                if k < 0:
                    break
                cand[:] = 0
                shift = eps - node_depth[k]
                empty = True
                for j in range(b):
                    if (tx[run, j] >> shift) == node_ix[k] and (ty[run, j] >> shift) == node_iy[k]:
                        cand[j >> 6] |= np.uint64(1) << np.uint64(j & 63)
                        empty = False
                d = 0 if empty else node_depth[k]
                duplicate = False
                for p in range(n):
                    if depth[i, p] == d:
                        same = True
                        for w in range(words):
                            if mask[i, p, w] != cand[w]:
                                same = False
                                break
                        if same:
                            duplicate = True
                            break
                if not duplicate:
                    mask[i, n, :] = cand
                    depth[i, n] = d
                    node[i, n] = k
                    n += 1
            count[i] = n
        # ---- every combination, U_1 most significant digit
        idx[:] = 0
        best_value = -1.0
        while True:
            # chosen profiles, deepest first (insertion sort of <= 4 entries)
            for i in range(mavs):
                order[i] = i
            for i in range(1, mavs):
                j = i
                while j > 0 and depth[order[j - 1], idx[order[j - 1]]] < depth[order[j], idx[order[j]]]:
                    order[j - 1], order[j] = order[j], order[j - 1]
                    j -= 1
            covered[:] = 0
            per_depth[:] = 0
            for q in range(mavs):
                i = order[q]
                p = idx[i]
                d = depth[i, p]
                if d == 0:
                    break  # empty profiles sort last and add nothing
                added = 0
                for w in range(words):
                    added += _popcount(mask[i, p, w] & ~covered[w])
                    covered[w] |= mask[i, p, w]
                per_depth[d] += added
            value = 0.0
            for d in range(eps, 0, -1):
                value += per_depth[d] * weight[d]
            if value > best_value:
                best_value = value
                best[:] = idx
            # odometer: the last MAV's digit turns fastest
            i = mavs - 1
            while i >= 0:
                idx[i] += 1
                if idx[i] < count[i]:
                    break
                idx[i] = 0
                i -= 1
            if i < 0:
                break
        for i in range(mavs):
            out[run, i] = node[i, best[i]]
    return out


class OptimalPlanner:
    """Exhaustive joint search for the per-step maximum of F; refuses more than MAX_MAVS MAVs."""

    name = "optimal"
    max_mavs = MAX_MAVS

    def plan(self, state: PlanningState) -> np.ndarray:
        mavs = state.nodes.shape[1]
        if mavs > MAX_MAVS:
            raise ValueError(
                f"planner 'optimal' searches all 14**A joint moves and supports A <= {MAX_MAVS} MAVs, "
                f"got A = {mavs}"
            )
        tree = state.tree
        tx, ty = leaf_coords(tree, state.beliefs)
        alpha = float(state.alpha)
        weight = np.zeros(tree.eps + 1)
        weight[1:] = alpha + (1.0 - alpha) / 2.0 ** (tree.eps - np.arange(1, tree.eps + 1))
        return _exhaustive(
            tx,
            ty,
            np.ascontiguousarray(state.nodes, dtype=np.int64),
            tree_tables(tree),
            weight,
            tree.eps,
        )
