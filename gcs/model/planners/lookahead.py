"""``lookahead``: receding-horizon planning over the constant-velocity predictions.

Every other planner here scores one step on where the targets are believed to be *now*.  This one
predicts each target h = 1..H steps ahead with its filter's velocity (constant velocity, reflected at
the border like the true targets; a never-seen target's guess stays put) and lets each MAV, in turn
U_1..U_A, pick the first move of its best H-step path:

    maximise  sum_{h=1..H} discount**(h-1) * gain_h(p_h),   p_1 in options(y_i), p_{h+1} in options(p_h)

where gain_h(k) is the marginal gain of node k at step t+h (as in ``marginal``) over the predicted
positions at t+h, given the paths the MAVs before U_i have already committed to.  The first step of
the best path is taken, and the path itself is committed so that later MAVs are not paid for targets
it will hold; the whole plan is redone at the next step (receding horizon).

Pruning: paths that reach the same node at the same step are merged (dynamic programming over the
reachable set of each step), so a MAV costs O(sum_h |reach_h| * 14 + H * B * eps) instead of
14**H paths: the gains of all reachable nodes are accumulated target by target over the eps nodes
that hold each predicted position.  With H = 1 and zero velocities this is exactly ``marginal``
(a test checks it).

Defaults H = 3 and discount 0.8 (later steps count less: predictions grow less reliable with h)
come from ``python -m gcs.experiments.tuning``, a small grid over H in 1..4 and discount in
{0.5, 0.8, 1} on seed 1000, which the reported experiments (seed 0) never use.  On that grid they are
within 0.001 of the best mean g (H = 4, discount 1, a step more of search); H = 1 (prediction only,
no horizon) is 0.008 lower.
"""

from __future__ import annotations

import numba
import numpy as np

from gcs.model.fused import leaf_index, reflect_scalar
from gcs.model.planners.base import PlanningState
from gcs.model.planners.objective import claim, gain_inputs
from vehicles.core.targets import reflect

HORIZON = 3
DISCOUNT = 0.8


@numba.njit(cache=True)
def _receding_horizon(
    tx: np.ndarray,  # (H, R, B) leaf columns of the predicted positions at t+1..t+H
    ty: np.ndarray,
    nodes: np.ndarray,  # (R, A)
    tables: tuple,  # objective.tree_tables
    resolution: np.ndarray,
    eps: int,
    alpha: float,
    discount: float,
) -> np.ndarray:
    options, node_depth = tables[0], tables[1]
    horizon, runs, b = tx.shape
    mavs = nodes.shape[1]
    kappa = options.shape[0]
    width = options.shape[1]
    out = np.empty_like(nodes)
    value = np.zeros((horizon, b))  # per step: what each target is already worth
    reach = np.zeros((horizon + 1, kappa), dtype=np.int64)  # nodes reachable in exactly h steps
    size = np.zeros(horizon + 1, dtype=np.int64)
    slot = np.full((horizon + 1, kappa), -1, dtype=np.int64)  # node -> its index in reach[h]
    best = np.zeros((horizon + 1, kappa))  # best discounted value from step h on, by slot
    gain = np.zeros((horizon + 1, kappa))  # marginal gain at step h, by slot
    ancestor = np.zeros((horizon, b, eps), dtype=np.int64)  # node at each depth holding each target
    path = np.zeros(horizon + 1, dtype=np.int64)
    weight = alpha + (1.0 - alpha) * resolution  # per node, the expression the gains use
    for run in range(runs):
        value[:] = 0.0
        for h in range(horizon):
            for j in range(b):
                for d in range(1, eps + 1):
                    shift = eps - d
                    n_d = 1 << (d - 1)
                    ancestor[h, j, d - 1] = (
                        (n_d * n_d - 1) // 3 + (ty[h, run, j] >> shift) * n_d + (tx[h, run, j] >> shift)
                    )
        for i in range(mavs):
            # ---- reachable sets
            reach[0, 0] = nodes[run, i]
            size[0] = 1
            slot[0, nodes[run, i]] = 0
            for h in range(1, horizon + 1):
                n = 0
                for s in range(size[h - 1]):
                    here = reach[h - 1, s]
                    for o in range(width):
                        k = options[here, o]
                        if k < 0:
                            break
                        if slot[h, k] < 0:
                            slot[h, k] = n
                            reach[h, n] = k
                            n += 1
                size[h] = n
            # ---- gains of every reachable node: each target adds to the <= eps nodes holding it,
            #      looked up only at the depths reach[h] spans (elsewhere no slot is set)
            for h in range(1, horizon + 1):
                d_lo, d_hi = eps, 1
                for s in range(size[h]):
                    gain[h, s] = 0.0
                    dk = node_depth[reach[h, s]]
                    d_lo, d_hi = min(d_lo, dk), max(d_hi, dk)
                for j in range(b):
                    for d in range(d_lo, d_hi + 1):
                        k = ancestor[h - 1, j, d - 1]
                        s = slot[h, k]
                        if s >= 0:
                            w = weight[k]
                            if w > value[h - 1, j]:
                                gain[h, s] += w - value[h - 1, j]
            # ---- backward pass: best[h, s] = gain_h(reach[h, s]) + discount * max over its options
            for h in range(horizon, 0, -1):
                for s in range(size[h]):
                    k = reach[h, s]
                    v = gain[h, s]
                    if h < horizon:
                        future = -1.0
                        for o in range(width):
                            c = options[k, o]
                            if c < 0:
                                break
                            f = best[h + 1, slot[h + 1, c]]
                            future = max(future, f)
                        v += discount * future
                    best[h, s] = v
            # ---- forward pass: follow the first maximum in priority order, commit the path
            path[0] = nodes[run, i]
            for h in range(1, horizon + 1):
                choice = -1
                top = -1.0
                for o in range(width):
                    c = options[path[h - 1], o]
                    if c < 0:
                        break
                    f = best[h, slot[h, c]]
                    if f > top:
                        top = f
                        choice = c
                path[h] = choice
                claim(choice, tx[h - 1, run], ty[h - 1, run], value[h - 1], tables, resolution, eps, alpha)
            out[run, i] = path[1]
            # ---- clean the node -> slot maps for the next MAV
            for h in range(horizon + 1):
                for s in range(size[h]):
                    slot[h, reach[h, s]] = -1
    return out


def predict_positions(state: PlanningState, horizon: int, dt: float = 1.0) -> np.ndarray:
    """Believed positions at t+1..t+H under constant velocity, reflected: (H, R, B, 2)."""
    tree = state.tree
    pos = state.beliefs
    vel = np.zeros_like(pos) if state.velocities is None else state.velocities
    if state.seen is not None:
        vel = np.where(state.seen[..., None], vel, 0.0)
    out = np.empty((horizon,) + pos.shape)
    for h in range(1, horizon + 1):
        x, _ = reflect(pos[..., 0] + h * dt * vel[..., 0], vel[..., 0], tree.length)
        y, _ = reflect(pos[..., 1] + h * dt * vel[..., 1], vel[..., 1], tree.width)
        out[h - 1, ..., 0], out[h - 1, ..., 1] = x, y
    return out


@numba.njit(cache=True)
def _predicted_leaves(pos, vel, seen, horizon, dt, length, width, n_leaf):  # pragma: no cover - compiled
    """``leaf_coords`` of ``predict_positions``, in one compiled pass: (H, R, B) columns and rows.

    The same expressions per target (``h * dt * v`` added to the position, ``world.reflect`` as
    ``fused.reflect_scalar``, ``QuadTree.leaf_xy`` as ``fused.leaf_index``), so the same leaves;
    numpy's version costs a dozen array operations per horizon step, more than the search itself at
    the experiments' sizes.
    """
    runs, b = pos.shape[0], pos.shape[1]
    tx = np.empty((horizon, runs, b), dtype=np.int64)
    ty = np.empty((horizon, runs, b), dtype=np.int64)
    for h in range(1, horizon + 1):
        step = h * dt
        for r in range(runs):
            for j in range(b):
                vx, vy = (vel[r, j, 0], vel[r, j, 1]) if seen[r, j] else (0.0, 0.0)
                x, _ = reflect_scalar(pos[r, j, 0] + step * vx, vx, length)
                y, _ = reflect_scalar(pos[r, j, 1] + step * vy, vy, width)
                tx[h - 1, r, j] = leaf_index(x, n_leaf, length)
                ty[h - 1, r, j] = leaf_index(y, n_leaf, width)
    return tx, ty


def predicted_leaves(state: PlanningState, horizon: int, dt: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Leaf columns and rows of :func:`predict_positions`, each (H, R, B) int64 (compiled)."""
    tree = state.tree
    pos = state.beliefs
    vel = np.zeros_like(pos) if state.velocities is None else state.velocities
    seen = np.ones(pos.shape[:2], dtype=np.bool_) if state.seen is None else state.seen
    return _predicted_leaves(
        pos, vel, seen, horizon, float(dt), float(tree.length), float(tree.width), tree.leaves_per_side
    )


class LookaheadPlanner:
    """Sequential receding-horizon planner (see module docstring)."""

    name = "lookahead"

    def __init__(self, horizon: int = HORIZON, discount: float = DISCOUNT, dt: float | None = None) -> None:
        if horizon < 1:
            raise ValueError(f"lookahead horizon must be >= 1, got {horizon}")
        if not 0.0 <= discount <= 1.0:
            raise ValueError(f"lookahead discount must be in [0, 1], got {discount}")
        self.horizon, self.discount, self.dt = horizon, discount, dt

    def plan(self, state: PlanningState) -> np.ndarray:
        dt = state.step_seconds if self.dt is None else self.dt
        leaves = predicted_leaves(state, self.horizon, dt)
        return _receding_horizon(*gain_inputs(state, leaves), float(self.discount))
