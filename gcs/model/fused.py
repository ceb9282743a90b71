"""One offline step minus the planner, in one compiled pass per run.

Why: at the paper's large setting (A, B, eps) = (64, 1024, 8) a step is a few tens of microseconds
of arithmetic, but done as numpy calls (``sensor.coverage``, ``metrics.add``, ``sensor.detect``,
``tracker.predict``/``update``, ``tracker.beliefs``, ``world.step_states``) it is some sixty array
operations, each paying call overhead and a pass over (R, B) memory.  Here the same arithmetic runs
as one loop over each run's targets, touching each target's state once.

Equality: every number is computed by the very expression, in the very order, that the numpy
modules use (they stay the reference and the live path), so results are bit-identical:

* sums the numpy code does with pairwise summation (Upsilon, Psi, cost per step) add small integers
  or dyadic fractions 1 / 2**k with k < eps, which floating point adds exactly in any order;
* the detection probability 1 - p_miss**n comes from a table numpy computes (``detect_table``), so
  ``pow`` is numpy's;
* the instantaneous g (a mean of non-dyadic values) is not computed here: the kernel hands back
  each target's best depth and numpy averages it, as before.

``tests/unit/test_offline_reference.py`` holds the stored numbers from before this module existed;
``tests/unit/test_fused_step.py`` compares this kernel with the numpy modules step by step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from vehicles.core.quadtree import QuadTree
from vehicles.core.sensor import SensorModel


@dataclass(frozen=True)
class StepConstants:
    """Everything the kernel needs that does not change during a mission (scalars and tables)."""

    eps: int
    length: float
    width: float
    bounds: np.ndarray  # (kappa, 4) cells, the tree's
    node_depth: np.ndarray  # (kappa,) int64
    resolution: np.ndarray  # (eps + 1,) r of a target whose deepest viewer is at depth d (0: unseen)
    noise_sd: float  # sqrt(u); 0 = exact measurements
    p_detect: np.ndarray  # (A + 1,) 1 - p_miss**n; empty when every covered target is detected
    fp_rate: float
    world_sd: float  # sqrt(q dt) of the targets' motion
    dt: float
    track_dt: float  # the tracker's step
    track_q: float  # Q-bar added per predict
    track_u: float
    track_p0: float
    track_v0: float

    @staticmethod
    def build(
        tree: QuadTree,
        sensor: SensorModel,
        mavs: int,
        world_q: float,
        dt: float,
        track_dt: float,
        track_q: float,
        u: float,
        p0: float,
        v0: float,
    ) -> StepConstants:
        eps = tree.eps
        best = np.arange(eps + 1, dtype=np.int64)
        # resolution_of_depth's expression, evaluated once per depth.
        resolution = np.where(best > 0, 1.0 / 2.0 ** (eps - np.maximum(best, 1)), 0.0)
        return StepConstants(
            eps=eps,
            length=float(tree.length),
            width=float(tree.width),
            bounds=np.ascontiguousarray(tree.bounds),
            node_depth=np.ascontiguousarray(tree.node_depth),
            resolution=resolution,
            noise_sd=float(np.sqrt(sensor.noise)) if sensor.noise > 0.0 else 0.0,
            p_detect=detect_table(sensor, mavs),
            fp_rate=float(sensor.false_positive_rate),
            world_sd=float(np.sqrt(world_q * dt)),
            dt=float(dt),
            track_dt=float(track_dt),
            track_q=float(track_q),
            track_u=float(u),
            track_p0=float(p0),
            track_v0=float(v0),
        )


def detect_table(sensor: SensorModel, mavs: int) -> np.ndarray:
    """P(detected | n viewers) for n = 0..A, by the numpy expression ``sensor.detect`` uses."""
    if sensor.miss_probability <= 0.0:
        return np.zeros(0)
    return 1.0 - sensor.miss_probability ** np.arange(mavs + 1, dtype=np.int64)


_NONE3 = np.zeros((0, 0, 0))
_NONE4 = np.zeros((0, 0, 0, 0))
_EVERY_SLOT = np.ones((0, 0), dtype=np.bool_)  # no mask: every MAV is in the plan (the paper's constant A)


def step_runs(
    c: StepConstants,
    targets: np.ndarray,
    nodes: np.ndarray,
    mean: np.ndarray,
    cov: np.ndarray,
    seen: np.ndarray,
    predict: bool,
    draws: dict[str, np.ndarray],
    t: int,
    upsilon: np.ndarray,
    psi: np.ndarray,
    cost: np.ndarray,
    depth_counts: np.ndarray,
    best_depth: np.ndarray,
    beliefs: np.ndarray,
    leaves: np.ndarray,
    elapsed: np.ndarray | None = None,
    move: bool = True,
    active: np.ndarray | None = None,
) -> None:
    """Step ``t`` of a randomness block for every run, in place (see the module docstring).

    ``draws`` holds the block's random numbers as (R, T, ...) arrays (``simulation.draw_block``),
    the targets' normals at ``draws["world"][:, draws["world_step"] + t]`` (step t of a span drawn
    ahead; ``world_step`` 0 when absent).
    Reads the true ``targets`` (R, B, 4) and the MAVs' ``nodes`` (R, A); scores the observation
    into the metric sums; detects, predicts (when ``predict``) and fuses into the tracker's
    ``mean``/``cov``/``seen``; writes the believed positions (R, B, 2), their leaf columns and rows
    ``leaves`` (2, R, B) and the targets' best depths (R, B); finally moves ``targets`` to the next
    step.

    ``elapsed`` (R,), the seconds since each run's previous observation (a real-vehicle step model,
    :mod:`gcs.model.transit`), makes the prediction span that time, with Q-bar scaled by it as the live
    mission scales it; ``move=False`` leaves the targets where they are, for :func:`move_runs` to move
    them once the plan says how long the next step takes.

    ``active`` (R, A) bool, when given, names the MAVs in the plan (:mod:`gcs.model.endurance`): a slot
    whose vehicle is on its way home, or not yet relieved, neither observes, counts as a viewer, costs,
    nor reports false positives (its random numbers are drawn all the same, so runs stay paired).
    """
    fp = "fp_occurs" in draws
    runs = targets.shape[0]
    if elapsed is None:
        tdt, tq = np.full(runs, c.track_dt), np.full(runs, c.track_q)
    else:
        tdt, tq = elapsed, c.track_q * elapsed / c.track_dt
    _step(
        c.eps,
        c.length,
        c.width,
        c.bounds,
        c.node_depth,
        c.resolution,
        c.noise_sd,
        draws.get("noise", _NONE4),
        c.p_detect,
        draws.get("miss", _NONE3),
        c.fp_rate if fp else 0.0,
        draws["fp_occurs"] if fp else _NONE3,
        draws["fp_target"] if fp else _NONE3,
        draws["fp_where"] if fp else _NONE4,
        mean,
        cov,
        seen,
        predict,
        tdt,
        tq,
        c.track_u,
        c.track_p0,
        c.track_v0,
        draws["guesses"],
        np.full(runs, c.world_sd),
        np.full(runs, c.dt),
        move,
        draws["world"],
        t,
        int(draws.get("world_step", 0)) + t,
        targets,
        nodes,
        upsilon,
        psi,
        cost,
        depth_counts,
        best_depth,
        beliefs,
        leaves,
        _EVERY_SLOT if active is None else np.ascontiguousarray(active, dtype=np.bool_),
    )


def move_runs(
    c: StepConstants,
    targets: np.ndarray,
    draws: dict[str, np.ndarray],
    t: int,
    dt: np.ndarray,
    world_q: float,
) -> None:
    """Move every run's targets by its own ``dt`` (R,) seconds (Eq. 2, noise ~ N(0, q dt)), with step ``t``'s
    normals: the move :func:`step_runs` makes itself when every step lasts ``c.dt``."""
    _move(
        c.length,
        c.width,
        np.sqrt(world_q * dt),
        dt,
        draws["world"],
        int(draws.get("world_step", 0)) + t,
        targets,
    )


@numba.njit(cache=True, inline="always")
def leaf_index(v, n, size):  # pragma: no cover - compiled
    """``QuadTree.leaf_xy`` for one coordinate: floor(v * (n / size)) clipped to [0, n - 1]."""
    f = math.floor(v * (n / size))
    if f < 0.0:
        f = 0.0
    elif f > n - 1:
        f = float(n - 1)
    return np.int64(f)


@numba.njit(cache=True, inline="always")
def reflect_scalar(p, v, size):  # pragma: no cover - compiled
    """``world.reflect`` for one coordinate."""
    if not (p < 0.0 or p > size):
        return p, v
    two = 2.0 * size
    folded = p % two  # Python's float mod, which is numpy's: sign of the divisor, +0.0 for zero
    if p >= 0:
        crossings = max(math.ceil(p / size) - 1, 0.0)
    else:
        crossings = math.ceil(-p / size)
    p = two - folded if folded > size else folded
    if crossings % 2.0 == 1.0:
        v = -v
    return p, v


@numba.njit(cache=True, inline="always")
def move_target(targets, world, r, tw, j, world_sd, dt, length, width):  # pragma: no cover - compiled
    """Target j of run r: Phi x + sqrt(q dt) noise, reflected at the border (``world.step_states``)."""
    x, vx, y, vy = targets[r, j, 0], targets[r, j, 1], targets[r, j, 2], targets[r, j, 3]
    px = x + world_sd * world[r, tw, j, 0]
    nvx = vx + world_sd * world[r, tw, j, 1]
    py = y + world_sd * world[r, tw, j, 2]
    nvy = vy + world_sd * world[r, tw, j, 3]
    px += dt * vx
    py += dt * vy
    targets[r, j, 0], targets[r, j, 1] = reflect_scalar(px, nvx, length)
    targets[r, j, 2], targets[r, j, 3] = reflect_scalar(py, nvy, width)


@numba.njit(cache=True)
def _move(length, width, world_sd_r, dt_r, world, tw, targets):  # pragma: no cover - compiled
    for r in range(targets.shape[0]):
        for j in range(targets.shape[1]):
            move_target(targets, world, r, tw, j, world_sd_r[r], dt_r[r], length, width)


@numba.njit(cache=True)
def _step(  # pragma: no cover - compiled
    eps,
    length,
    width,
    bounds,
    node_depth,
    resolution,
    noise_sd,
    noise,
    p_detect,
    miss,
    fp_rate,
    fp_occurs,
    fp_target,
    fp_where,
    mean,
    cov,
    seen,
    predict,
    tdt_r,
    tq_r,
    u,
    p0,
    v0,
    guesses,
    world_sd_r,
    dt_r,
    move,
    world,
    t,
    tw,
    targets,
    nodes,
    upsilon,
    psi,
    cost,
    depth_counts,
    best_depth,
    beliefs,
    leaves,
    active,
):
    """Per run: one loop over the targets (observe, score, detect, predict, fuse, believe, move),
    then the false positives, fused after every true detection as ``sensor.detect`` orders them.

    A target's true detection, prediction and update touch only that target, so doing them target
    by target is the numpy modules' order for each filter.  The Kalman gain and the new covariance
    depend on the covariance alone, which targets observed at the same steps share exactly: the last
    one is kept (``m_*``) so a run of such targets pays the five divisions once -- equal inputs,
    equal bits.

    ``active`` (R, A) masks the MAVs in the plan; an empty mask (0, 0) is every MAV.
    """
    runs, b = targets.shape[0], targets.shape[1]
    masked = active.shape[0] > 0
    a = nodes.shape[1]
    kappa = node_depth.shape[0]
    n_leaf = 1 << (eps - 1)
    k_guess = guesses.shape[3]
    occ = np.zeros(kappa, dtype=np.int32)
    at_depth = np.zeros(eps + 1, dtype=np.int64)  # MAVs per depth: depths without any are skipped
    depths = np.empty(eps, dtype=np.int64)
    m_pp = m_pv = m_vv = np.nan  # NaN equals nothing: the first measurement computes the gain
    kp = kv = n_pp = n_pv = n_vv = 0.0
    for r in range(runs):
        tdt, tq, world_sd, dt = tdt_r[r], tq_r[r], world_sd_r[r], dt_r[r]
        mav_cost = 0.0
        for i in range(a):
            if masked and not active[r, i]:
                continue
            occ[nodes[r, i]] += 1
            d = node_depth[nodes[r, i]]
            at_depth[d] += 1
            mav_cost += eps - d
        n_depths = 0
        for d in range(1, eps + 1):
            if at_depth[d] > 0:
                depths[n_depths] = d
                n_depths += 1
        observed_sum = 0.0
        psi_sum = 0.0
        # One loop over the detections: the B targets' true ones (with each target's observation,
        # prediction, belief and motion around it), then, in MAV order, the false positives, whose
        # targets' beliefs are then the updated filter means.  One fusion code for both.
        x = y = zx = zy = 0.0
        j = 0
        for e in range(b + (a if fp_rate > 0.0 else 0)):
            if e < b:
                j = e
                # -- observe and score (Eq. 9-11): the deepest MAV whose footprint holds the target
                x, y = targets[r, j, 0], targets[r, j, 2]
                lx, ly = leaf_index(x, n_leaf, length), leaf_index(y, n_leaf, width)
                best = 0
                viewers = 0
                for q in range(n_depths):
                    d = depths[q]
                    shift = eps - d
                    k = ((1 << (2 * (d - 1))) - 1) // 3 + ((ly >> shift) << (d - 1)) + (lx >> shift)
                    m = occ[k]
                    if m > 0:
                        best = d
                        viewers += m
                best_depth[r, j] = best
                if best > 0:
                    observed_sum += 1.0
                    psi_sum += resolution[best]
                    depth_counts[r, best - 1] += 1
                # -- detect (Eq. 6): a covered target is detected unless every viewer misses
                hit = best > 0
                if hit and p_detect.size > 0:
                    hit = miss[r, t, j] < p_detect[viewers]
                # -- predict with Q-bar (F P F' + Q-bar on the shared 2x2 block), reflect the mean
                if predict:
                    pp, pv, vv = cov[r, j, 0], cov[r, j, 1], cov[r, j, 2]
                    cov[r, j, 0] = pp + (2.0 * tdt * pv + tdt * tdt * vv + tq)
                    cov[r, j, 1] = pv + tdt * vv
                    cov[r, j, 2] = vv + tq
                    mx = mean[r, j, 0] + tdt * mean[r, j, 1]
                    my = mean[r, j, 2] + tdt * mean[r, j, 3]
                    mean[r, j, 0], mean[r, j, 1] = reflect_scalar(mx, mean[r, j, 1], length)
                    mean[r, j, 2], mean[r, j, 3] = reflect_scalar(my, mean[r, j, 3], width)
                if hit:
                    if noise_sd > 0.0:
                        zx = x + noise_sd * noise[r, t, j, 0]
                        zy = y + noise_sd * noise[r, t, j, 1]
                    else:
                        zx, zy = x, y
            else:  # false positive of MAV e - b
                i = e - b
                hit = fp_occurs[r, t, i] < fp_rate and not (masked and not active[r, i])
                if hit:
                    j = np.int64(fp_target[r, t, i] * b)
                    j = min(j, b - 1)
                    box = bounds[nodes[r, i]]
                    zx = box[0] + fp_where[r, t, i, 0] * (box[2] - box[0])
                    zy = box[1] + fp_where[r, t, i, 1] * (box[3] - box[1])
            # -- fuse the detection (tracker._fuse, same expressions, same order)
            if hit:
                if not seen[r, j]:
                    mean[r, j, 0], mean[r, j, 1], mean[r, j, 2], mean[r, j, 3] = zx, 0.0, zy, 0.0
                    cov[r, j, 0], cov[r, j, 1], cov[r, j, 2] = p0, 0.0, v0
                    seen[r, j] = True
                pp, pv, vv = cov[r, j, 0], cov[r, j, 1], cov[r, j, 2]
                if not (pp == m_pp and pv == m_pv and vv == m_vv):
                    s = pp + u
                    m_pp, m_pv, m_vv = pp, pv, vv
                    kp, kv = pp / s, pv / s
                    n_pp, n_pv, n_vv = pp * u / s, pv * u / s, vv - pv * pv / s
                ex = zx - mean[r, j, 0]
                ey = zy - mean[r, j, 2]
                mean[r, j, 0] += kp * ex
                mean[r, j, 1] += kv * ex
                mean[r, j, 2] += kp * ey
                mean[r, j, 3] += kv * ey
                cov[r, j, 0], cov[r, j, 1], cov[r, j, 2] = n_pp, n_pv, n_vv
            if e < b:
                # -- believe: the filter mean, or the first guess outside every footprint (else the last)
                if seen[r, j]:
                    bx, by = mean[r, j, 0], mean[r, j, 2]
                else:
                    for g in range(k_guess):
                        bx = guesses[r, t, j, g, 0] * length
                        by = guesses[r, t, j, g, 1] * width
                        if g == k_guess - 1:
                            break
                        gx, gy = leaf_index(bx, n_leaf, length), leaf_index(by, n_leaf, width)
                        inside = False
                        for q in range(n_depths):
                            d = depths[q]
                            shift = eps - d
                            k = ((1 << (2 * (d - 1))) - 1) // 3 + ((gy >> shift) << (d - 1)) + (gx >> shift)
                            if occ[k] > 0:
                                inside = True
                                break
                        if not inside:
                            break
                beliefs[r, j, 0], beliefs[r, j, 1] = bx, by
                leaves[0, r, j], leaves[1, r, j] = (
                    leaf_index(bx, n_leaf, length),
                    leaf_index(by, n_leaf, width),
                )
                if move:  # -- move the true target (Eq. 2)
                    move_target(targets, world, r, tw, j, world_sd, dt, length, width)
            elif hit:
                bx, by = mean[r, j, 0], mean[r, j, 2]
                beliefs[r, j, 0], beliefs[r, j, 1] = bx, by
                leaves[0, r, j], leaves[1, r, j] = (
                    leaf_index(bx, n_leaf, length),
                    leaf_index(by, n_leaf, width),
                )
        upsilon[r] += observed_sum
        psi[r] += psi_sum
        cost[r] += mav_cost
        for i in range(a):
            if masked and not active[r, i]:
                continue
            occ[nodes[r, i]] -= 1
            at_depth[node_depth[nodes[r, i]]] -= 1
