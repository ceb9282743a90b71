"""The paper's planner: Eq. 14 by hand, tie-breaking, and fast == literal Algorithm 1."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.planners import PlanningState, make_planner, node_values
from gcs.model.planners.counts import target_counts
from gcs.model.planners.literal import move_mavs, targets_under
from vehicles.core.quadtree import QuadTree

pytestmark = pytest.mark.unit

FAST = make_planner("paper")


def plan_one(tree, nodes, beliefs, alpha):
    state = PlanningState(tree=tree, nodes=np.array([nodes]), beliefs=np.array([beliefs], float), alpha=alpha)
    return list(FAST.plan(state)[0])


def test_node_value_is_eq_14():
    assert node_values(4.0, 0.25, 0.0, 0.5) == pytest.approx((0.5 * 4 + 0.5 * 4 * 0.25) / 1)
    assert node_values(4.0, 0.25, 3.0, 0.5) == pytest.approx((0.5 * 4 + 0.5 * 4 * 0.25) / 4)
    assert node_values(0.0, 1.0, 0.0, 0.3) == 0.0


def test_counts_aggregate_up_the_tree():
    tree = QuadTree(eps=3, length=4.0, width=4.0)
    beliefs = np.array([[[0.5, 0.5], [3.5, 3.5], [3.9, 3.1], [4.0, 4.0]]])
    n = target_counts(tree, beliefs)[0]
    assert n[0] == 4
    for k in range(tree.kappa):
        assert n[k] == targets_under(tree, k, beliefs[0])


def test_single_mav_descends_towards_the_targets():
    tree = QuadTree(eps=3, length=4.0, width=4.0)
    # all four targets in the NE quadrant: at the root v = 4 (a + (1-a)/4); NE child v = 4 (a + (1-a)/2)
    beliefs = [[3.1, 3.1], [3.2, 3.9], [2.5, 2.5], [3.9, 2.1]]
    assert plan_one(tree, [0], beliefs, 0.5) == [tree.index(2, 1, 1)]


def test_ties_prefer_the_deeper_node_then_priority_order():
    tree = QuadTree(eps=3, length=4.0, width=4.0)
    # alpha = 1: resolution does not matter, so the root (4 targets) ties with the child holding all 4.
    beliefs = [[3.1, 3.1], [3.2, 3.9], [2.5, 2.5], [3.9, 2.1]]
    assert plan_one(tree, [0], beliefs, 1.0) == [tree.index(2, 1, 1)]
    # No targets at all: every option has v = 0 -> the first option, the NW child.
    assert plan_one(tree, [0], [[10.0, 10.0]], 0.5) != [0]
    assert plan_one(tree, [0], np.zeros((0, 2)), 0.5) == [tree.children(0)[0]]


def test_second_mav_sees_the_first_ones_new_node_and_spreads():
    tree = QuadTree(eps=2, length=2.0, width=2.0)
    # 3 targets in SW, 2 in NE; alpha = 1 so only counts matter.
    beliefs = [[0.2, 0.2], [0.3, 0.4], [0.6, 0.1], [1.5, 1.5], [1.7, 1.2]]
    root = 0
    sw, ne = tree.index(2, 0, 0), tree.index(2, 1, 1)
    # U1: root v=5/(1+1) (U2 still at root) = 2.5, SW v=3 -> SW.  U2: root 5/1 = 5 -> stays.
    assert plan_one(tree, [root, root], beliefs, 1.0) == [sw, root]
    # With alpha = 0 resolution counts: root r = 1/2 -> v = 2.5/(1+1); SW v = 3 -> SW; then U2:
    # root 2.5, SW 3/2 = 1.5, NE 2 -> root.
    assert plan_one(tree, [root, root], beliefs, 0.0) == [sw, root]
    assert plan_one(tree, [sw, sw], beliefs, 1.0)[0] in (sw, root)
    assert move_mavs(tree, [root, root], np.array(beliefs), 0.0) == [sw, root]
    assert move_mavs(tree, [sw, ne], np.array(beliefs), 1.0) == plan_one(tree, [sw, ne], beliefs, 1.0)


states = st.integers(1, 4).flatmap(
    lambda eps: st.tuples(
        st.just(eps),
        st.lists(st.integers(0, (4**eps - 1) // 3 - 1), min_size=1, max_size=6),
        st.lists(st.tuples(st.floats(-5, 105), st.floats(-5, 105)), max_size=25),
        st.sampled_from([0.0, 0.1, 0.5, 0.9, 1.0, 0.37]),
    )
)


@settings(max_examples=150, deadline=None)
@given(states)
def test_fast_planner_chooses_exactly_what_algorithm_1_chooses(case):
    eps, nodes, pts, alpha = case
    tree = QuadTree(eps=eps, length=100.0, width=100.0)
    beliefs = np.array(pts, float).reshape(-1, 2)
    assert plan_one(tree, nodes, beliefs, alpha) == move_mavs(tree, nodes, beliefs, alpha)


def test_fast_planner_matches_literal_on_many_random_batched_states():
    rng = np.random.default_rng(7)
    tree = QuadTree(eps=5, length=4096.0, width=2048.0)
    literal = make_planner("paper-literal")
    for _ in range(6):
        a, b, runs = rng.integers(1, 9), rng.integers(0, 40), 4
        nodes = rng.integers(0, tree.kappa, size=(runs, a))
        # cluster targets so that ties and shared nodes happen
        beliefs = rng.choice([0.0, 512.0, 1024.0, 4000.0], size=(runs, b, 2)) + rng.uniform(
            0, 3, (runs, b, 2)
        )
        for alpha in (0.0, 0.5, 1.0):
            state = PlanningState(tree=tree, nodes=nodes, beliefs=beliefs, alpha=alpha)
            assert (FAST.plan(state) == literal.plan(state)).all()


def test_planner_only_moves_to_legal_options():
    rng = np.random.default_rng(3)
    tree = QuadTree(eps=6, length=1000.0, width=1000.0)
    nodes = rng.integers(0, tree.kappa, size=(20, 5))
    beliefs = rng.uniform(0, 1000, size=(20, 30, 2))
    new = FAST.plan(PlanningState(tree=tree, nodes=nodes, beliefs=beliefs, alpha=0.3))
    for r in range(20):
        for i in range(5):
            assert new[r, i] in tree.options(int(nodes[r, i]))
