"""``acmommt``: Parker's A-CMOMMT (local weighted force vectors) at a fixed depth of the tree.

The classical CMOMMT robot has one fixed sensor footprint, so here every MAV flies to one fixed
depth d* and then moves only among its same-level options (stay or one of 8 neighbours).  Its moves
follow Parker's local force vectors (Parker 2002, as summarised in the paper's Section I), built from
what the ground station believes:

* attraction to each believed target j at distance x: magnitude 1 while x <= do2 (the target is in
  or at the footprint), falling linearly to 0 at do3 (the predictive tracking range), 0 beyond;
* the attraction of a target is weighted by 1 / (1 + m_j), m_j the number of *other* MAVs whose
  footprint holds it (the A-CMOMMT weighting: a target already watched pulls less);
* repulsion from each teammate at distance x: magnitude 1 while x <= dr1, falling linearly to 0 at
  dr2 (spreading the team to avoid overlapping footprints).

Forces live in the plane but moves are discrete, so a MAV evaluates the force field's potential
(attraction potential minus repulsion potential, whose gradient is Parker's force) at the centre of
each same-level option and takes the highest, the first in priority order on ties (staying comes
first).  Only targets with a filter (``state.seen``) exert forces: a never-seen target's belief is
a guess redrawn every step and carries no information.  When no tracked target lies within do3
(Parker's *search* mode) the MAV heads for the nearest tracked target that no teammate watches, or,
if there is none, for the nearest guess (a random point of the unobserved region: exploration).
A MAV above d* descends into the child holding the most (weighted) tracked targets; one below d*
climbs to its parent.

The ground station decides for U_1..U_A in turn, as in Algorithm 1: "the other MAVs" are U_1..U_{i-1}
at their new nodes and the rest at their current ones.  Besides being what a centralised station
knows, this breaks the symmetry of MAVs sharing a node (all start at the root), which would otherwise
receive identical forces and move as one.

Ranges are in units of s, the cell side at d*: do2 = s/2, do3 = 2 s, dr1 = s/2, dr2 = 2 s.  The
default d* = max(1, eps - 2) (depth 3 in the paper's 5-level tree: three MAVs then see 3/16 of the
region, the regime where CMOMMT is hard) can be changed with ``depth``.
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.planners.base import PlanningState
from gcs.model.planners.objective import leaf_coords, tree_tables


@numba.njit(cache=True, inline="always")
def _potential(x: float, full: float, zero: float) -> float:
    """Potential of Parker's piecewise-linear magnitude (1 up to ``full``, linear to 0 at ``zero``).

    It is the integral of that magnitude from x out to ``zero``, so its negative gradient is the force.
    """
    if x >= zero:
        return 0.0
    if x <= full:
        return (full - x) + 0.5 * (zero - full)
    return 0.5 * (zero - x) * (zero - x) / (zero - full)


@numba.njit(cache=True, inline="always")
def _holds(k, tx, ty, eps, node_depth, node_ix, node_iy):  # pragma: no cover - compiled
    """1 if node k's footprint holds the leaf (tx, ty), else 0."""
    shift = eps - node_depth[k]
    return 1 if (tx >> shift) == node_ix[k] and (ty >> shift) == node_iy[k] else 0


@numba.njit(cache=True)
def _move_mate(holders, old, new, tx, ty, eps, node_depth, node_ix, node_iy):  # pragma: no cover - compiled
    """A MAV of ``mate`` moved from node ``old`` to ``new``: update the footprint counts."""
    if old == new:
        return
    for j in range(tx.size):
        holders[j] += _holds(new, tx[j], ty[j], eps, node_depth, node_ix, node_iy) - _holds(
            old, tx[j], ty[j], eps, node_depth, node_ix, node_iy
        )


@numba.njit(cache=True, inline="always")
def _column(k, slot, used, count, dist, pull, bx, by, centre, full, zero):  # pragma: no cover - compiled
    """Node k's column of the run's distance and pull tables, filled on first use.

    A target's distance to a node, and its potential there, do not depend on which MAV asks, so
    the MAVs of a run that look at the same node share one evaluation (the same expression as one
    MAV at a time, so the same bits).  ``pull`` is -1 beyond ``zero``, where there is no force.
    """
    s = slot[k]
    if s >= 0:
        return s
    s = count[0]
    count[0] = s + 1
    slot[k] = s
    used[s] = k
    cx, cy = centre[k, 0], centre[k, 1]
    for j in range(bx.size):
        x = np.sqrt((bx[j] - cx) ** 2 + (by[j] - cy) ** 2)
        dist[j, s] = x
        pull[j, s] = _potential(x, full, zero) if x < zero else -1.0
    return s


@numba.njit(cache=True)
def _forces(
    bx: np.ndarray,  # (R, B) believed positions
    by: np.ndarray,
    seen: np.ndarray,  # (R, B) bool: the belief comes from a filter (else it is a guess)
    tx: np.ndarray,  # (R, B) leaf coordinates of the beliefs
    ty: np.ndarray,
    nodes: np.ndarray,  # (R, A)
    tables: tuple,  # objective.tree_tables
    centre: np.ndarray,  # (kappa, 3)
    eps: int,
    target_depth: int,
    side: float,
) -> np.ndarray:
    options, node_depth, node_ix, node_iy = tables
    runs, mavs = nodes.shape
    b = bx.shape[1]
    out = np.empty_like(nodes)
    do2, do3, dr1, dr2 = 0.5 * side, 2.0 * side, 0.5 * side, 2.0 * side
    watched = np.zeros(b, dtype=np.int64)
    near = np.zeros(b, dtype=np.int64)
    mate = np.zeros(mavs, dtype=np.int64)
    width = options.shape[1]
    cand = np.zeros(width, dtype=np.int64)  # U_i's same-level options, their centres and scores
    cand_x, cand_y, score = np.zeros(width), np.zeros(width), np.zeros(width)
    holders = np.zeros(b, dtype=np.int64)  # MAVs of ``mate`` whose footprint holds target j
    # Per run, the distance from every target to each node a MAV stands on or may move to, and the
    # pull there (``_column``): node -> column, the nodes given a column, and how many.
    kappa = node_depth.shape[0]
    columns = min(kappa, mavs * (width + 1))
    slot = np.full(kappa, -1, dtype=np.int64)
    used = np.zeros(columns, dtype=np.int64)
    count = np.zeros(1, dtype=np.int64)
    dist = np.empty((b, columns))
    pull = np.empty((b, columns))
    cand_col = np.zeros(width, dtype=np.int64)
    for run in range(runs):
        # Teammates as the ground station knows them: U_1..U_{i-1} at their new node, the rest at
        # their current one (the order of Algorithm 1; it also breaks the symmetry of MAVs that
        # share a node, which would otherwise all make the same move).  ``holders`` counts, for
        # the whole of ``mate``, the footprints holding each target, and follows each MAV's move,
        # so m_j for U_i (the others only) is holders - [U_i's own footprint holds j]: O(B) per
        # MAV instead of O(A B), the same integers.
        for q in range(mavs):
            mate[q] = nodes[run, q]
        for j in range(b):
            holders[j] = 0
            for q in range(mavs):
                holders[j] += _holds(mate[q], tx[run, j], ty[run, j], eps, node_depth, node_ix, node_iy)
        for i in range(mavs):
            here = nodes[run, i]
            d = node_depth[here]
            if d > target_depth:  # climb: the parent is the last option
                last = here
                for o in range(width):
                    if options[here, o] < 0:
                        break
                    last = options[here, o]
                out[run, i] = last
                _move_mate(holders, here, last, tx[run], ty[run], eps, node_depth, node_ix, node_iy)
                mate[i] = last
                continue
            # m_j: teammates (not U_i) whose footprint holds target j
            for j in range(b):
                watched[j] = holders[j] - _holds(
                    here, tx[run, j], ty[run, j], eps, node_depth, node_ix, node_iy
                )
            if d < target_depth:  # descend into the child with the most weighted tracked targets
                shift = eps - (d + 1)
                best_c, best_n = options[here, 0], -1.0
                for o in range(4):
                    c = options[here, o]
                    n = 0.0
                    for j in range(b):
                        if (
                            seen[run, j]
                            and (tx[run, j] >> shift) == node_ix[c]
                            and (ty[run, j] >> shift) == node_iy[c]
                        ):
                            n += 1.0 / (1.0 + watched[j])
                    if n > best_n:
                        best_n, best_c = n, c
                out[run, i] = best_c
                _move_mate(holders, here, best_c, tx[run], ty[run], eps, node_depth, node_ix, node_iy)
                mate[i] = best_c
                continue
            col = _column(here, slot, used, count, dist, pull, bx[run], by[run], centre, do2, do3)
            tracking = False
            nearest, nearest_dist = -1, np.inf  # nearest unwatched tracked target
            guess, guess_dist = -1, np.inf  # nearest guess, when no tracked target is free
            reach = do3 + 1.5 * side  # beyond this from here a target pulls no candidate
            n_near = 0
            for j in range(b):
                x = dist[j, col]
                if not seen[run, j]:
                    if x < guess_dist:
                        guess, guess_dist = j, x
                    continue
                if x < do3:
                    tracking = True
                if x < reach:
                    near[n_near] = j
                    n_near += 1
                if watched[j] == 0 and x < nearest_dist:
                    nearest, nearest_dist = j, x
            if nearest < 0:
                nearest = guess
            # The same-level options (stay and neighbours), in priority order, with their centres.
            n_cand = 0
            for o in range(width):
                k = options[here, o]
                if k < 0:
                    break
                if node_depth[k] != d:
                    continue  # children and parent: a fixed-depth robot does not change altitude
                cand[n_cand] = k
                cand_col[n_cand] = _column(
                    k, slot, used, count, dist, pull, bx[run], by[run], centre, do2, do3
                )
                cand_x[n_cand], cand_y[n_cand] = centre[k, 0], centre[k, 1]
                score[n_cand] = 0.0
                n_cand += 1
            # Scores, each candidate's terms added in the same order as one candidate at a time
            # (targets in ``near`` order, then teammates), but targets outer and candidates inner:
            # the candidates' sums are independent chains, so the CPU overlaps them.
            if tracking:
                for q in range(n_near):
                    j = near[q]
                    unwatched = watched[j] == 0
                    for c in range(n_cand):
                        p = pull[j, cand_col[c]]
                        if p >= 0.0:  # beyond do3 the potential is 0 and adding +0.0 changes nothing
                            score[c] += p if unwatched else p / (1.0 + watched[j])  # x / 1.0 is x
            elif nearest >= 0:
                for c in range(n_cand):
                    score[c] -= dist[nearest, cand_col[c]]
            for q in range(mavs):
                if q == i:
                    continue
                k2 = mate[q]
                for c in range(n_cand):
                    gap = np.sqrt((centre[k2, 0] - cand_x[c]) ** 2 + (centre[k2, 1] - cand_y[c]) ** 2)
                    if gap < dr2:  # likewise: subtracting 0.0 changes nothing
                        score[c] -= _potential(gap, dr1, dr2)
            best_k, best_score = here, -np.inf
            for c in range(n_cand):
                if score[c] > best_score:
                    best_score, best_k = score[c], cand[c]
            out[run, i] = best_k
            _move_mate(holders, here, best_k, tx[run], ty[run], eps, node_depth, node_ix, node_iy)
            mate[i] = best_k
        for s in range(count[0]):  # free the columns for the next run
            slot[used[s]] = -1
        count[0] = 0
    return out


class ACMOMMTPlanner:
    """A-CMOMMT force-vector coordination at a fixed depth (see module docstring)."""

    name = "acmommt"

    def __init__(self, depth: int | None = None) -> None:
        if depth is not None and depth < 1:
            raise ValueError(f"acmommt depth must be >= 1, got {depth}")
        self.depth = depth

    def target_depth(self, eps: int) -> int:
        return min(eps, self.depth) if self.depth is not None else max(1, eps - 2)

    def plan(self, state: PlanningState) -> np.ndarray:
        tree = state.tree
        d_star = self.target_depth(tree.eps)
        side = max(tree.length, tree.width) / 2 ** (d_star - 1)
        tx, ty = leaf_coords(tree, state.beliefs)
        if state.seen is None:
            seen = np.ones(state.beliefs.shape[:2], dtype=np.bool_)
        else:
            seen = np.ascontiguousarray(state.seen, dtype=np.bool_)
        return _forces(
            np.ascontiguousarray(state.beliefs[..., 0]),
            np.ascontiguousarray(state.beliefs[..., 1]),
            seen,
            tx,
            ty,
            np.ascontiguousarray(state.nodes, dtype=np.int64),
            tree_tables(tree),
            tree.centre,
            tree.eps,
            d_star,
            float(side),
        )
