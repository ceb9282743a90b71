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


# ------------------------------------------------------------------------------------------------
# Cells: deconfliction that scales to hundreds of vehicles (``gcs.deconfliction = "cells"``)
#
# One altitude layer per vehicle caps a fleet at (gap between two tree levels) / vertical_spacing
# vehicles.  Cells spend the horizontal room instead:
#
# * **Columns.** Every vehicle at a node hovers at the node's own altitude, in a column of its own:
#   the node's centre plus one offset of a square grid ``pitch`` apart (:func:`cell_grid`).  A
#   vehicle that stays keeps its column; one that arrives takes a column nobody used at that node
#   before the move either (:func:`assign_columns`).  Two vehicles at one node are ``pitch`` apart;
#   at two nodes, the node centres are at least half a leaf apart on each axis, and the grid is
#   small enough (checked at load) that the columns stay ``separation`` apart.
# * **Transit layers, reused.** A horizontal leg runs at ``layers`` altitudes above the higher of
#   its two levels (never at a hover altitude).  Legs that come within ``separation`` of each other
#   get different layers -- a greedy colouring of the (sparse) conflict graph -- and when the
#   layers run out, different **waves**: wave w climbs, crosses and descends before wave w + 1
#   starts.  A vehicle that climbs out of (or descends into) a column another one leaves or enters
#   goes in the same wave or before it.
#
# The result is a list of lockstep stages for :class:`gcs.mission.moves.Move`; the safety layer
# still checks every setpoint against the measured states.

TOUCH = 1e-9
"""Two things exactly ``separation`` apart (columns one pitch apart) are apart, whatever the rounding."""


def cell_grid(count: int, pitch: float) -> np.ndarray:
    """(count, 2) offsets on a square grid ``pitch`` apart, nearest the centre first (deterministic)."""
    m = max(1, math.ceil(math.sqrt(count)))
    k = (np.arange(m) - (m - 1) / 2.0) * pitch
    gx, gy = np.meshgrid(k, k, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(np.hypot(pts[:, 0], pts[:, 1]), 9)))
    return pts[order[:count]]


def grid_clearance(leaf_side: float, grid: np.ndarray) -> float:
    """Smallest horizontal distance between columns of two distinct nodes (any levels).

    Centres of two distinct nodes differ by at least a leaf side on one axis (same level) or by
    half a leaf side on both axes (two levels); offsets differ by at most twice the grid's
    half-width ``h`` on each axis.
    """
    h = float(np.abs(grid).max()) if len(grid) else 0.0
    return min(leaf_side - 2 * h, math.sqrt(2.0) * (leaf_side / 2 - 2 * h))


def assign_columns(
    nodes: np.ndarray, old_nodes: np.ndarray | None, old_columns: np.ndarray | None, capacity: int
) -> np.ndarray:
    """(n,) column index of each vehicle at its new node (see the section doc): stayers keep theirs;
    an arrival keeps its index if free there (a group moving together then flies parallel legs, one
    pitch apart: no conflicts among them), else takes the lowest column free both before and after
    the move (else the lowest free after)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    n = len(nodes)
    out = np.full(n, -1, dtype=np.int64)
    taken: dict[int, set[int]] = {}
    before: dict[int, set[int]] = {}
    if old_nodes is not None and old_columns is not None:
        old_nodes = np.asarray(old_nodes, dtype=np.int64)
        old_columns = np.asarray(old_columns, dtype=np.int64)
        for i in range(n):
            if old_columns[i] >= 0:
                before.setdefault(int(old_nodes[i]), set()).add(int(old_columns[i]))
                if old_nodes[i] == nodes[i]:
                    out[i] = old_columns[i]
                    taken.setdefault(int(nodes[i]), set()).add(int(old_columns[i]))
    arrivals = np.flatnonzero(out < 0)
    if old_columns is not None:  # first: a vehicle keeps its column index if nobody stays in it there
        stay = {(int(nodes[i]), int(out[i])) for i in np.flatnonzero(out >= 0)}
        for i in arrivals:
            c, node = int(old_columns[i]), int(nodes[i])
            if 0 <= c < capacity and c not in taken.setdefault(node, set()) and (node, c) not in stay:
                out[i] = c
                taken[node].add(c)
    for i in np.flatnonzero(out < 0):
        node = int(nodes[i])
        used = taken.setdefault(node, set())
        busy = before.get(node, set())
        free = next((k for k in range(capacity) if k not in used and k not in busy), None)
        if free is None:
            free = next(k for k in range(capacity + n) if k not in used)
        out[i] = free
        used.add(free)
    return out


def deal_nearest(
    tree: QuadTree,
    nodes: np.ndarray,
    columns: np.ndarray,
    grid: np.ndarray,
    start: np.ndarray | None,
    movers: np.ndarray,
) -> np.ndarray:
    """Re-deal the columns the ``movers`` got at each node so that each takes the one nearest its
    ``start`` (by order of approach: the one coming from the farthest picks first): legs into one
    cell then cross each other less, and fewer waves are needed.  Returns the new columns."""
    cols = np.asarray(columns, dtype=np.int64).copy()
    if start is None:
        return cols
    start = np.asarray(start, dtype=float)
    for node in np.unique(nodes[movers]):
        who = np.flatnonzero(movers & (nodes == node))
        if len(who) < 2:
            continue
        pool = cols[who].tolist()
        spots = tree.centre[int(node), :2] + grid[pool]
        d = np.linalg.norm(start[who, None, :2] - spots[None, :, :], axis=-1)  # (who, pool)
        free = np.ones(len(pool), dtype=bool)
        for q in np.argsort(-d.min(axis=1), kind="stable"):
            k = int(np.argmin(np.where(free, d[q], np.inf)))
            cols[who[q]] = pool[k]
            free[k] = False
    return cols


def column_points(tree: QuadTree, nodes: np.ndarray, columns: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(n, 3) hover points: node centre (and altitude) plus the column's horizontal offset."""
    p = tree.centre[np.asarray(nodes, dtype=np.int64)].astype(float).copy()
    p[:, :2] += grid[np.asarray(columns, dtype=np.int64)]
    return p


def _close_pairs_2d(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, within: float, same: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) whose 2-D segments a0[i]-a1[i] and b0[j]-b1[j] come closer than ``within``.

    Bounding boxes first (cheap, O(n^2) booleans), exact distances only for the pairs they let through.
    """
    alo, ahi = np.minimum(a0, a1) - within, np.maximum(a0, a1) + within
    blo, bhi = np.minimum(b0, b1), np.maximum(b0, b1)
    overlap = np.all((alo[:, None, :] <= bhi[None, :, :]) & (ahi[:, None, :] >= blo[None, :, :]), axis=-1)
    if same:
        overlap = np.triu(overlap, 1)
    i, j = np.nonzero(overlap)
    if len(i) == 0:
        return i, j
    from gcs.safety.geometry import segment_distance

    pad = np.zeros((len(i), 1))
    d = segment_distance(
        np.hstack([a0[i], pad]), np.hstack([a1[i], pad]), np.hstack([b0[j], pad]), np.hstack([b1[j], pad])
    )
    keep = d < within - TOUCH
    return i[keep], j[keep]


def waved_transition(
    start: np.ndarray, target: np.ndarray, layers: int, spacing: float, separation: float
) -> tuple[list[tuple[str, np.ndarray]], bool]:
    """Lockstep stages from ``start`` to ``target`` (n, 3): per wave a climb, an across and a descend.

    Returns ``(stages, ordered)``: each stage is (name, (n, 3) waypoints), the last equals
    ``target``; ``ordered`` is False when the column precedences could not all be met (the safety
    layer then holds whoever would come too close).
    """
    s = np.asarray(start, dtype=float).reshape(-1, 3)
    t = np.asarray(target, dtype=float).reshape(-1, 3)
    n = len(s)
    moving = np.flatnonzero(np.any(np.abs(t - s) > 1e-9, axis=1))
    if len(moving) == 0:
        return [("descend", t.copy())], True
    base = np.maximum(s[:, 2], t[:, 2])
    top = base + layers * spacing
    ms, mt = s[moving, :2], t[moving, :2]
    # legs that come close: same band -> another layer (or wave); neighbouring bands -> another wave
    i, j = _close_pairs_2d(ms, mt, ms, mt, separation, same=True)
    dz = np.abs(base[moving[i]] - base[moving[j]])
    same_band = dz < 1e-6
    cross = ~same_band & (dz < layers * spacing + separation)
    m = len(moving)
    adj_same: list[list[int]] = [[] for _ in range(m)]
    adj_cross: list[list[int]] = [[] for _ in range(m)]
    for a, b in zip(i[same_band].tolist(), j[same_band].tolist()):
        adj_same[a].append(b)
        adj_same[b].append(a)
    for a, b in zip(i[cross].tolist(), j[cross].tolist()):
        adj_cross[a].append(b)
        adj_cross[b].append(a)
    # column precedences: k climbs out of / sits in the column j descends into -> wave(k) <= wave(j)
    pos = {int(v): q for q, v in enumerate(moving)}
    d = np.linalg.norm(t[moving, None, :2] - s[None, :, :2], axis=-1)  # (j target, k start), j moving
    d[np.arange(len(moving)), moving] = np.inf
    jj, kk = np.nonzero(d < separation - TOUCH)
    jj = moving[jj]
    overlap = ((s[kk, 2] >= t[jj, 2] - separation) & (s[kk, 2] <= top[jj] + separation)) | (
        (t[jj, 2] >= s[kk, 2] - separation) & (t[jj, 2] <= top[kk] + separation)
    )
    ordered = True
    before: list[tuple[int, int]] = []  # (k, j) in moving indices
    for a, b in zip(jj[overlap].tolist(), kk[overlap].tolist()):
        if a not in pos or b not in pos:
            ordered = False  # a vehicle that does not move sits in a column another one needs
            continue
        before.append((pos[b], pos[a]))
    colour = np.full(m, -1, dtype=np.int64)
    floor = np.zeros(m, dtype=np.int64)

    def paint(q: int) -> None:
        forbid = {int(colour[r]) for r in adj_same[q] if colour[r] >= 0}
        forbid_w = {int(colour[r]) // layers for r in adj_cross[q] if colour[r] >= 0}
        c = int(floor[q]) * layers
        while c in forbid or c // layers in forbid_w:
            c += 1
        colour[q] = c

    degree = np.array([len(adj_same[q]) + len(adj_cross[q]) for q in range(m)])
    for q in np.argsort(-degree, kind="stable").tolist():  # Welsh-Powell: the most constrained first
        paint(q)
    for _ in range(4 * m + 4):
        late = [(k, j) for k, j in before if colour[k] // layers > colour[j] // layers]
        if not late:
            break
        for k, j in late:
            floor[j] = max(int(floor[j]), int(colour[k]) // layers)
            paint(j)
    else:
        ordered = False
    wave = np.full(n, -1, dtype=np.int64)
    layer = np.zeros(n, dtype=np.int64)
    wave[moving] = colour // layers
    layer[moving] = colour % layers + 1
    stages: list[tuple[str, np.ndarray]] = []
    cur = s.copy()
    for w in range(int(wave.max()) + 1):
        mem = wave == w
        if not mem.any():
            continue
        climb = cur.copy()
        climb[mem, 2] = base[mem] + layer[mem] * spacing
        across = climb.copy()
        across[mem, :2] = t[mem, :2]
        down = across.copy()
        down[mem] = t[mem]
        stages += [("climb", climb), ("across", across), ("descend", down)]
        cur = down
    return stages, ordered
