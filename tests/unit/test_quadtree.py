"""Quad-tree invariants (paper, Section IV)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicles.core.quadtree import QuadTree, node_count

pytestmark = pytest.mark.unit

trees = st.builds(
    QuadTree,
    eps=st.integers(1, 6),
    length=st.floats(1.0, 1e5),
    width=st.floats(1.0, 1e5),
    z0=st.floats(0.5, 100.0),
)


def test_node_counts_and_indexing_round_trip():
    for eps in range(1, 10):
        assert node_count(eps) == sum(4 ** (d - 1) for d in range(1, eps + 1))
    tree = QuadTree(eps=4, length=100.0, width=60.0)
    for k in range(tree.kappa):
        assert tree.index(*tree.coords(k)) == k
    assert tree.coords(0) == (1, 0, 0)
    assert tree.leaf_offset == 21 and tree.kappa == 85


def test_altitude_and_resolution_follow_eq_12_13():
    tree = QuadTree(eps=5, length=4096.0, width=4096.0, z0=10.0)
    for k in (0, 1, 5, 21, 100, 340):
        d = tree.coords(k)[0]
        assert tree.altitude[k] == pytest.approx(2 ** (5 - d) * 10.0)
        assert tree.resolution[k] == pytest.approx(1 / 2 ** (5 - d))
    assert tree.altitude[tree.leaf_offset] == 10.0 and tree.resolution[0] == 1 / 16


@settings(max_examples=40, deadline=None)
@given(trees)
def test_children_partition_the_parent_cell(tree: QuadTree):
    for k in range(min(tree.kappa, 400)):
        kids = tree.children(k)
        d = tree.coords(k)[0]
        if d == tree.eps:
            assert kids == []
            continue
        x0, y0, x1, y1 = tree.bounds[k]
        cb = tree.bounds[kids]
        area = ((cb[:, 2] - cb[:, 0]) * (cb[:, 3] - cb[:, 1])).sum()
        assert area == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-9)
        assert cb[:, 0].min() == pytest.approx(x0) and cb[:, 2].max() == pytest.approx(x1)
        assert cb[:, 1].min() == pytest.approx(y0) and cb[:, 3].max() == pytest.approx(y1)
        # NW, NE, SE, SW
        nw, ne, se, sw = cb
        assert nw[1] > sw[1] and ne[0] > nw[0] and se[1] < ne[1] and sw[0] < se[0]
        assert all(tree.parent(c) == k for c in kids)


@settings(max_examples=40, deadline=None)
@given(trees, st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=30))
def test_every_point_lies_in_exactly_one_node_per_depth(tree: QuadTree, pts):
    x = np.array([p[0] for p in pts]) * tree.length
    y = np.array([p[1] for p in pts]) * tree.width
    for d in range(1, tree.eps + 1):
        nodes = tree.nodes_at_depth(d)
        holds = np.array([[bool(tree.contains(k, xi, yi)) for k in nodes] for xi, yi in zip(x, y)])
        assert (holds.sum(axis=1) == 1).all()
        b = tree.bounds[nodes[holds.argmax(axis=1)]]
        assert ((b[:, 0] <= x) & (x <= b[:, 2]) & (b[:, 1] <= y) & (y <= b[:, 3])).all()


@settings(max_examples=30, deadline=None)
@given(trees)
def test_neighbour_relation_is_symmetric_and_same_level(tree: QuadTree):
    for k in range(min(tree.kappa, 400)):
        for nb in tree.neighbours(k):
            assert k in tree.neighbours(nb)
            assert tree.coords(nb)[0] == tree.coords(k)[0]
            (_d, ix, iy), (_, jx, jy) = tree.coords(k), tree.coords(nb)
            assert max(abs(ix - jx), abs(iy - jy)) == 1


def test_option_counts_match_the_paper():
    tree = QuadTree(eps=5, length=4096.0, width=4096.0)
    counts = tree.option_count
    assert counts[0] == 5  # root
    assert all(counts[k] == 9 for k in tree.nodes_at_depth(2))
    leaves = tree.nodes_at_depth(5)
    assert counts[leaves].max() == 10
    inner = [tree.index(3, ix, iy) for ix in (1, 2) for iy in (1, 2)]
    assert all(counts[k] == 14 for k in inner)
    corner = tree.index(3, 0, 0)
    assert counts[corner] == 4 + 1 + 3 + 1  # 3 neighbours at a corner
    edge = tree.index(4, 0, 3)
    assert counts[edge] == 4 + 1 + 5 + 1


def test_option_order_is_children_current_anticlockwise_neighbours_parent():
    tree = QuadTree(eps=4, length=8.0, width=8.0)
    k = tree.index(3, 1, 2)
    opts = tree.options(k)
    kids = [tree.index(4, 2, 5), tree.index(4, 3, 5), tree.index(4, 3, 4), tree.index(4, 2, 4)]  # NW NE SE SW
    ring = [(2, 2), (2, 3), (1, 3), (0, 3), (0, 2), (0, 1), (1, 1), (2, 1)]  # E NE N NW W SW S SE
    assert opts == kids + [k] + [tree.index(3, x, y) for x, y in ring] + [tree.index(2, 0, 1)]
    row = tree.option_table[k]
    assert list(row[row >= 0]) == opts
    for j in range(tree.kappa):
        row = tree.option_table[j]
        assert list(row[row >= 0]) == tree.options(j)


def test_invalid_trees_are_refused():
    with pytest.raises(ValueError):
        QuadTree(eps=0, length=1.0, width=1.0)
    with pytest.raises(ValueError):
        QuadTree(eps=10, length=1.0, width=1.0)
    with pytest.raises(ValueError):
        QuadTree(eps=3, length=-1.0, width=1.0)
