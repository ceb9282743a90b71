"""The complete quad-tree over the search region (paper, Section IV).

Every node is a hover point: a MAV at node k sees exactly the cell F_k and observes it with the
normalised resolution r_k (Eq. 13).  Everything the planners, the sensor model and the metrics need
to know about the tree is precomputed here once, as flat numpy arrays indexed by node, so that the
hot loops only gather.

Conventions (one name per idea across the code base):

* depth ``d`` runs from 1 (root, covers the whole region) to ``eps`` (leaves).
* At depth d the region is split into ``n_d = 2**(d-1)`` columns (``ix``, west to east) and
  ``n_d`` rows (``iy``, south to north).  The local frame is ENU: x east in [0, length],
  y north in [0, width], z up.
* The flat index is breadth-first: ``offset(d) + iy * n_d + ix`` with ``offset(d) = (4**(d-1)-1)/3``,
  so the root is node 0 and the leaves are the last ``4**(eps-1)`` nodes.
* Cells are half-open ``[x0, x1) x [y0, y1)`` except on the region's east and north edges, which
  belong to the last column / row, so every point of the region lies in exactly one node per depth.
* Altitude ``z = 2**(eps-d) * z0`` (Eq. 12); resolution ``r = 1 / 2**(eps-d)`` (Eq. 13).

Movement options, in the paper's priority order (Algorithm 1, lines 25-26), which is also the
tie-breaking order of every planner:

1. the four children NW, NE, SE, SW (the paper's k1..k4, in its order, which is clockwise);
2. the current node;
3. the up-to-eight same-level neighbours, anti-clockwise starting East:
   E, NE, N, NW, W, SW, S, SE;
4. the parent.

Options that fall outside the region (or above the root / below the leaves) are absent, so the
root has 5 options, a node at d = 2 has 9 (its 3 siblings, no further same-level nodes), a leaf
has at most 10 and an inner node at most 14.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

MAX_DEPTH = 9
"""Deepest tree supported: 9 levels is 87 381 nodes, 65 536 leaves."""

MAX_OPTIONS = 14

# (dx, dy) of the same-level neighbours, anti-clockwise from East.
NEIGHBOUR_OFFSETS: tuple[tuple[int, int], ...] = (
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
)
NEIGHBOUR_NAMES = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
# Children (paper's k1..k4: NW, NE, SE, SW) as (dx, dy) inside the parent's 2x2 block.
CHILD_OFFSETS: tuple[tuple[int, int], ...] = ((0, 1), (1, 1), (1, 0), (0, 0))
CHILD_NAMES = ("NW", "NE", "SE", "SW")


def depth_offset(d: int) -> int:
    """Flat index of the first node at depth ``d`` (breadth-first numbering)."""
    return (4 ** (d - 1) - 1) // 3


def node_count(eps: int) -> int:
    """kappa: the number of nodes of a complete quad-tree with ``eps`` levels."""
    return (4**eps - 1) // 3


@dataclass(frozen=True)
class QuadTree:
    """Geometry of the complete quad-tree over an ``length x width`` region.

    ``z0`` is the lowest altitude (the leaves' hover altitude).  Instances are immutable and cheap
    to share between runs; the derived tables are computed lazily once.
    """

    eps: int
    length: float
    width: float
    z0: float = 1.0

    def __post_init__(self) -> None:
        if not 1 <= self.eps <= MAX_DEPTH:
            raise ValueError(f"eps must be in 1..{MAX_DEPTH}, got {self.eps}")
        if not (self.length > 0 and self.width > 0):
            raise ValueError(f"region must have positive size, got {self.length} x {self.width}")
        if not self.z0 > 0:
            raise ValueError(f"z0 must be positive, got {self.z0}")

    # ------------------------------------------------------------------ sizes
    @property
    def kappa(self) -> int:
        return node_count(self.eps)

    @property
    def leaves_per_side(self) -> int:
        return 2 ** (self.eps - 1)

    @property
    def leaf_offset(self) -> int:
        return depth_offset(self.eps)

    # ------------------------------------------------------- node <-> (d, ix, iy)
    def index(self, d: int, ix: int, iy: int) -> int:
        n = 2 ** (d - 1)
        if not (1 <= d <= self.eps and 0 <= ix < n and 0 <= iy < n):
            raise ValueError(f"no node (d={d}, ix={ix}, iy={iy}) in a tree of depth {self.eps}")
        return depth_offset(d) + iy * n + ix

    def coords(self, k: int) -> tuple[int, int, int]:
        """(d, ix, iy) of flat node index ``k``."""
        if not 0 <= k < self.kappa:
            raise ValueError(f"node {k} outside 0..{self.kappa - 1}")
        return int(self.node_depth[k]), int(self.node_ix[k]), int(self.node_iy[k])

    # --------------------------------------------------------- per-node tables
    @cached_property
    def node_depth(self) -> np.ndarray:
        """Depth d of every node, shape (kappa,), int64."""
        return np.concatenate([np.full(4 ** (d - 1), d, dtype=np.int64) for d in range(1, self.eps + 1)])

    @cached_property
    def node_ix(self) -> np.ndarray:
        return np.concatenate(
            [np.tile(np.arange(2 ** (d - 1), dtype=np.int64), 2 ** (d - 1)) for d in range(1, self.eps + 1)]
        )

    @cached_property
    def node_iy(self) -> np.ndarray:
        return np.concatenate(
            [np.repeat(np.arange(2 ** (d - 1), dtype=np.int64), 2 ** (d - 1)) for d in range(1, self.eps + 1)]
        )

    @cached_property
    def resolution(self) -> np.ndarray:
        """Normalised resolution r_k = 1 / 2**(eps - d) of every node (Eq. 13)."""
        return 1.0 / 2.0 ** (self.eps - self.node_depth)

    @cached_property
    def altitude(self) -> np.ndarray:
        """Hover altitude z_k = 2**(eps - d) * z0 of every node (Eq. 12)."""
        return 2.0 ** (self.eps - self.node_depth) * self.z0

    @cached_property
    def bounds(self) -> np.ndarray:
        """Cell of every node as (x0, y0, x1, y1), shape (kappa, 4)."""
        n = 2.0 ** (self.node_depth - 1)
        cw, ch = self.length / n, self.width / n
        x0, y0 = self.node_ix * cw, self.node_iy * ch
        return np.stack([x0, y0, x0 + cw, y0 + ch], axis=1)

    @cached_property
    def centre(self) -> np.ndarray:
        """Hover point (x, y, z) of every node in the local ENU frame, shape (kappa, 3)."""
        b = self.bounds
        return np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, self.altitude], axis=1)

    # ------------------------------------------------------------- relations
    def parent(self, k: int) -> int | None:
        d, ix, iy = self.coords(k)
        return None if d == 1 else self.index(d - 1, ix // 2, iy // 2)

    def children(self, k: int) -> list[int]:
        """Children in the paper's order NW, NE, SE, SW (empty for a leaf)."""
        d, ix, iy = self.coords(k)
        if d == self.eps:
            return []
        return [self.index(d + 1, 2 * ix + dx, 2 * iy + dy) for dx, dy in CHILD_OFFSETS]

    def neighbours(self, k: int) -> list[int]:
        """Same-level neighbours inside the region, anti-clockwise from East."""
        d, ix, iy = self.coords(k)
        n = 2 ** (d - 1)
        return [
            self.index(d, ix + dx, iy + dy)
            for dx, dy in NEIGHBOUR_OFFSETS
            if 0 <= ix + dx < n and 0 <= iy + dy < n
        ]

    def options(self, k: int) -> list[int]:
        """Movement options of a MAV at node ``k`` in priority order (see module docstring)."""
        parent = self.parent(k)
        return self.children(k) + [k] + self.neighbours(k) + ([] if parent is None else [parent])

    @cached_property
    def option_table(self) -> np.ndarray:
        """Options of every node in priority order, shape (kappa, 14), padded with -1."""
        table = np.full((self.kappa, MAX_OPTIONS), -1, dtype=np.int64)
        d = self.node_depth
        ix, iy = self.node_ix, self.node_iy
        n = 2 ** (d - 1)
        col = 0
        # children
        inner = d < self.eps
        for dx, dy in CHILD_OFFSETS:
            child = depth_offset_array(d + 1) + (2 * iy + dy) * (2 * n) + (2 * ix + dx)
            table[:, col] = np.where(inner, child, -1)
            col += 1
        table[:, col] = np.arange(self.kappa)
        col += 1
        for dx, dy in NEIGHBOUR_OFFSETS:
            jx, jy = ix + dx, iy + dy
            ok = (jx >= 0) & (jx < n) & (jy >= 0) & (jy < n)
            table[:, col] = np.where(ok, depth_offset_array(d) + jy * n + jx, -1)
            col += 1
        parent = depth_offset_array(d - 1) + (iy // 2) * (n // 2) + ix // 2
        table[:, col] = np.where(d > 1, parent, -1)
        # Compact each row so present options come first, keeping their priority order.
        present = table >= 0
        order = np.argsort(~present, axis=1, kind="stable")
        return np.take_along_axis(table, order, axis=1)

    @cached_property
    def option_count(self) -> np.ndarray:
        return (self.option_table >= 0).sum(axis=1)

    # ---------------------------------------------------------- point location
    def leaf_xy(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Leaf column/row of points (any shape); points outside the region are clamped to it."""
        n = self.leaves_per_side
        ix = np.clip(np.floor(np.asarray(x) * (n / self.length)), 0, n - 1).astype(np.int64)
        iy = np.clip(np.floor(np.asarray(y) * (n / self.width)), 0, n - 1).astype(np.int64)
        return ix, iy

    def node_at(self, x: np.ndarray, y: np.ndarray, d: int | np.ndarray) -> np.ndarray:
        """Flat index of the depth-``d`` node whose cell holds each point."""
        ix, iy = self.leaf_xy(x, y)
        d = np.asarray(d, dtype=np.int64)
        shift = self.eps - d
        n = 2 ** (d - 1)
        return depth_offset_array(d) + (iy >> shift) * n + (ix >> shift)

    def contains(self, k: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether node ``k`` sees point (x, y), with the same half-open convention as ``node_at``."""
        k = np.asarray(k, dtype=np.int64)
        return self.node_at(x, y, self.node_depth[k]) == k

    def nodes_at_depth(self, d: int) -> np.ndarray:
        """All node indices at depth d."""
        return np.arange(depth_offset(d), depth_offset(d) + 4 ** (d - 1))


def depth_offset_array(d: np.ndarray) -> np.ndarray:
    """Vectorised :func:`depth_offset` (valid for d >= 1; garbage but finite for d <= 0)."""
    d = np.asarray(d, dtype=np.int64)
    return (4 ** np.maximum(d - 1, 0) - 1) // 3
