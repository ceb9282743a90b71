"""Which MAV sees which target (Eq. 4-5, 8-9) and the detections it reports (Eq. 6).

A MAV hovering at node k sees exactly the cell F_k.  A target is observed when its true position
lies in the footprint of at least one MAV; its resolution is that of the deepest such MAV
(Eq. 9 with Eq. 13).  Instead of testing every (MAV, target) pair, we mark the nodes the MAVs
occupy and look each target's ``eps`` ancestors up in that table: O(eps * B) per step instead of
O(A * B), and the same code serves one run or many runs side by side (leading batch axis R).

Detections: each MAV covering a target detects it unless it misses (probability
``miss_probability``, independently per MAV), so a target covered by n MAVs is detected with
probability 1 - p_miss**n.  The ground station keeps one measurement per detected target per step
(the paper gains nothing from several views, Eq. 5): z = H x + v, v ~ N(0, u I2).  A false positive
is a spurious detection, made by a MAV with probability ``false_positive_rate`` per step, at a
uniform point of its footprint, carrying the id of a uniformly chosen target (targets are
identifiable, so a false positive is a misidentification).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicles.core.quadtree import QuadTree


def occupancy(tree: QuadTree, nodes: np.ndarray) -> np.ndarray:
    """Number of MAVs at each node: (R, A) node indices -> (R, kappa) counts."""
    r, _ = nodes.shape
    flat = (np.arange(r)[:, None] * tree.kappa + nodes).ravel()
    return np.bincount(flat, minlength=r * tree.kappa).reshape(r, tree.kappa)


def ancestors(tree: QuadTree, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Node at every depth holding each point: (...,) -> (eps, ...) flat indices (depth d at row d-1)."""
    ix, iy = tree.leaf_xy(x, y)
    depth = np.arange(1, tree.eps + 1, dtype=np.int64).reshape((tree.eps,) + (1,) * ix.ndim)
    shift = tree.eps - depth
    offset = (4 ** (depth - 1) - 1) // 3
    return offset + ((iy[None] >> shift) << (depth - 1)) + (ix[None] >> shift)


@dataclass(frozen=True)
class Coverage:
    """What the MAVs' footprints hold this step, per run and target, shape (R, B) each."""

    best_depth: np.ndarray  # depth of the deepest MAV seeing the target, 0 if none
    viewers: np.ndarray  # number of MAVs whose footprint holds the target

    @property
    def observed(self) -> np.ndarray:
        return self.best_depth > 0


def coverage(
    tree: QuadTree, occ: np.ndarray, x: np.ndarray, y: np.ndarray, run: np.ndarray | None = None
) -> Coverage:
    """Coverage of points given the occupancy table (R, kappa).

    Points are (R, ...) arrays whose leading axis is the run, or any shape when ``run`` gives the
    run of each point (broadcastable to the points' shape).
    """
    anc = ancestors(tree, x, y)  # (eps, ...)
    if run is None:
        r = occ.shape[0]
        run = np.arange(r, dtype=np.int64).reshape((r,) + (1,) * (x.ndim - 1))
    base = np.asarray(run, dtype=np.int64) * tree.kappa
    here = np.take(occ.ravel(), anc + base)  # MAVs at each ancestor, (eps, R, ...)
    seen = here > 0
    deepest = tree.eps - np.argmax(seen[::-1], axis=0)
    best = np.where(seen.any(axis=0), deepest, 0)
    return Coverage(best_depth=best, viewers=here.sum(axis=0))


def covered(
    tree: QuadTree, occ: np.ndarray, x: np.ndarray, y: np.ndarray, run: np.ndarray | None = None
) -> np.ndarray:
    """Whether each point lies in at least one MAV footprint (no detection semantics)."""
    anc = ancestors(tree, x, y)
    if run is None:
        r = occ.shape[0]
        run = np.arange(r, dtype=np.int64).reshape((r,) + (1,) * (x.ndim - 1))
    return np.take(occ.ravel(), anc + np.asarray(run, dtype=np.int64) * tree.kappa).any(axis=0)


@dataclass(frozen=True)
class SensorModel:
    noise: float = 0.0  # u: R = u I2
    miss_probability: float = 0.0
    false_positive_rate: float = 0.0


@dataclass(frozen=True)
class Measurements:
    """Detections of one step as flat arrays: run index, target id, measured (x, y)."""

    run: np.ndarray
    target: np.ndarray
    z: np.ndarray  # (M, 2)

    @staticmethod
    def empty() -> Measurements:
        return Measurements(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))


@dataclass(frozen=True)
class SensorDraws:
    """The random numbers one step of the sensor uses (R leading); None where the model needs none."""

    noise: np.ndarray | None = None  # (R, B, 2) standard normal, when noise > 0
    miss: np.ndarray | None = None  # (R, B) uniform, when miss_probability > 0
    fp_occurs: np.ndarray | None = None  # (R, A) uniform   } when false_positive_rate > 0
    fp_target: np.ndarray | None = None  # (R, A) uniform   } -> target id
    fp_where: np.ndarray | None = None  # (R, A, 2) uniform } -> point of the footprint

    @staticmethod
    def at(block: dict[str, np.ndarray], t: int) -> SensorDraws:
        """Step ``t`` of a block drawn by :func:`draw_sensor` and stacked over runs (T, R, ...)."""
        return SensorDraws(**{k: block[k][t] for k in SENSOR_DRAWS if k in block})


SENSOR_DRAWS = ("noise", "miss", "fp_occurs", "fp_target", "fp_where")


def draw_sensor(
    rng: np.random.Generator,
    model: SensorModel,
    steps: int,
    b: int,
    a: int,
    miss_rng: np.random.Generator | None = None,
    false_rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """``steps`` steps of the sensor randomness ``model`` needs, for one run (time leading).

    Every draw a model needs is made whether a target is seen or not, so the numbers do not depend
    on where the MAVs are (common random numbers across planners).  Noise, misses and false
    positives come from their own generators when given (``rng`` otherwise), so switching one
    of them on or off leaves the others' numbers unchanged.
    """
    miss_rng = rng if miss_rng is None else miss_rng
    false_rng = rng if false_rng is None else false_rng
    d: dict[str, np.ndarray] = {}
    if model.noise > 0.0:
        d["noise"] = rng.standard_normal((steps, b, 2))
    if model.miss_probability > 0.0:
        d["miss"] = miss_rng.uniform(size=(steps, b))
    if model.false_positive_rate > 0.0:
        d["fp_occurs"] = false_rng.uniform(size=(steps, a))
        d["fp_target"] = false_rng.uniform(size=(steps, a))
        d["fp_where"] = false_rng.uniform(size=(steps, a, 2))
    return d


def detect(
    tree: QuadTree,
    model: SensorModel,
    cov: Coverage,
    positions: np.ndarray,
    nodes: np.ndarray,
    draws: SensorDraws,
) -> tuple[Measurements, Measurements]:
    """True detections (at most one per run and target) and false positives of one step.

    The two are returned apart because each holds at most one measurement per (run, target) in
    the first and may repeat targets in the second; the tracker fuses them in that order.
    """
    if model.miss_probability > 0.0:
        p_detect = 1.0 - model.miss_probability**cov.viewers
        hit = cov.observed & (draws.miss < p_detect)
    else:
        hit = cov.observed
    run, target = np.nonzero(hit)
    z = positions[run, target]
    if model.noise > 0.0:
        z = z + np.sqrt(model.noise) * draws.noise[run, target]
    true = Measurements(run, target, z)
    if model.false_positive_rate <= 0.0:
        return true, Measurements.empty()
    fr, fa = np.nonzero(draws.fp_occurs < model.false_positive_rate)
    b = positions.shape[1]
    ft = np.minimum((draws.fp_target[fr, fa] * b).astype(np.int64), b - 1)
    box = tree.bounds[nodes[fr, fa]]
    w = draws.fp_where[fr, fa]
    fz = np.stack(
        [box[:, 0] + w[:, 0] * (box[:, 2] - box[:, 0]), box[:, 1] + w[:, 1] * (box[:, 3] - box[:, 1])], 1
    )
    return true, Measurements(fr, ft, fz)
