"""Safety the paper leaves out: never two vehicles in one place, never two passing level.

The planner may send two MAVs to one node, and it knows nothing of the paths between nodes.  Two
rules, both pure functions of positions, make every commanded position and every path safe:

1. **Slots.** Vehicle slot ``i`` (fixed for the whole mission: the vehicle's rank by sysid) hovers
   at its node's centre plus a horizontal offset on a circle of radius ``spread`` (angle
   2 pi i / A) and ``i * vertical_spacing`` above the node's altitude.  Because the A layers of
   one tree level span less than the gap to the next level (checked at load), every (level, slot)
   pair has an altitude of its own: no two vehicles are ever commanded to the same altitude, and
   no two to the same point.
2. **Phases.** A transition from the current points P to the targets T runs in three lockstep
   phases: (a) vehicles that must climb climb in place; (b) every vehicle moves horizontally, at
   the higher of its two altitudes -- its own layer; (c) vehicles that must descend descend in
   place.  In (b) everyone flies at a different altitude; in (a) and (c) nobody moves
   horizontally and every vertical leg runs in a column of its own (distinct node centres are
   further apart than the offsets; distinct slots at one node are ``chord`` apart).  The next
   phase starts when all vehicles reached the current one.

:func:`min_clearance` checks a set of positions against the separation; the mission logs it and
the tests assert it on the emulator's ground truth.
"""

from __future__ import annotations

import math

import numpy as np

from vehicles.core.quadtree import QuadTree


def slot_offsets(slots: int, spread: float, spacing: float) -> np.ndarray:
    """(slots, 3) offsets (dx, dy, dz) of each slot from its node's hover point."""
    i = np.arange(slots)
    angle = 2.0 * math.pi * i / max(slots, 1)
    out = np.zeros((slots, 3))
    if slots > 1:
        out[:, 0] = spread * np.cos(angle)
        out[:, 1] = spread * np.sin(angle)
    out[:, 2] = i * spacing
    return out


def hover_points(tree: QuadTree, nodes: np.ndarray, slots: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(A, 3) commanded positions of vehicles in ``slots`` at ``nodes`` (region frame)."""
    return tree.centre[np.asarray(nodes, dtype=np.int64)] + offsets[np.asarray(slots, dtype=np.int64)]


def transition(current: np.ndarray, target: np.ndarray) -> list[np.ndarray]:
    """The three phase waypoints (climb, horizontal, descend) from ``current`` to ``target`` (A, 3).

    Each waypoint set is (A, 3); a vehicle that has nothing to do in a phase keeps its position.
    The last set equals ``target``.
    """
    current = np.asarray(current, dtype=float)
    target = np.asarray(target, dtype=float)
    high = np.maximum(current[:, 2], target[:, 2])
    climb = current.copy()
    climb[:, 2] = high
    across = target.copy()
    across[:, 2] = high
    return [climb, across, target.copy()]


def min_clearance(points: np.ndarray) -> float:
    """Smallest pairwise 3-D distance between (A, 3) points (inf for fewer than two)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return math.inf
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    d[np.diag_indices(len(p))] = np.inf
    return float(d.min())


def clamp_to_envelope(points: np.ndarray, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """Keep every commanded point inside the geofence box; a last line of defence, logged by the caller."""
    return np.clip(points, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
