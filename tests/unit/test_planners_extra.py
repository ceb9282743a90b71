"""The planners beyond the paper: legality, optimality, and the behaviour each one promises."""

from __future__ import annotations

import io
import itertools
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from gcs.cli import main as gcs_main
from gcs.model.planners import PLANNERS, PlanningState, make_planner
from gcs.model.planners.acmommt import ACMOMMTPlanner
from gcs.model.planners.lookahead import LookaheadPlanner, predict_positions, predicted_leaves
from gcs.model.planners.objective import believed_objective, leaf_coords
from vehicles.core.quadtree import QuadTree

pytestmark = pytest.mark.unit

NEW = ["marginal", "optimal", "lookahead", "static-root", "random", "acmommt"]
ALPHAS = (0.0, 0.25, 0.5, 1.0)  # dyadic: every w_d is exact in floating point, so ties are exact


def random_state(
    rng: np.random.Generator,
    tree: QuadTree,
    runs: int,
    mavs: int,
    targets: int,
    alpha: float,
    clustered: bool = False,
) -> PlanningState:
    nodes = rng.integers(0, tree.kappa, size=(runs, mavs))
    if clustered:  # targets bunched around a few points, so that MAVs compete for them
        centres = rng.uniform(0, 1, size=(runs, 2, 2)) * [tree.length, tree.width]
        pick = rng.integers(0, 2, size=(runs, targets))
        beliefs = np.take_along_axis(centres, pick[..., None], axis=1) + rng.normal(
            0, tree.length / 16, (runs, targets, 2)
        )
        beliefs = np.clip(beliefs, 0, [tree.length, tree.width])
    else:
        beliefs = rng.uniform(0, 1, size=(runs, targets, 2)) * [tree.length, tree.width]
    return PlanningState(
        tree=tree,
        nodes=nodes,
        beliefs=beliefs,
        alpha=alpha,
        velocities=rng.normal(0, tree.length / 50, size=(runs, targets, 2)),
        seen=rng.uniform(size=(runs, targets)) < 0.8,
        random=rng.uniform(size=(runs, mavs)),
    )


def assert_legal(tree: QuadTree, before: np.ndarray, after: np.ndarray) -> None:
    assert after.shape == before.shape
    for k, nxt in zip(before.ravel(), after.ravel()):
        legal = tree.option_table[k]
        assert nxt in legal[legal >= 0], f"node {k} -> {nxt} is not one of its options {legal[legal >= 0]}"


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_planner_only_moves_to_legal_options(name: str) -> None:
    rng = np.random.default_rng(1)
    planner = make_planner(name)
    for eps, mavs, targets in [(1, 2, 3), (2, 3, 5), (3, 4, 70), (5, 3, 8)]:
        if name == "paper-literal" and eps > 3:
            continue  # the literal transcription is an oracle for small trees only
        tree = QuadTree(eps=eps, length=1000.0, width=600.0)
        state = random_state(rng, tree, runs=12, mavs=mavs, targets=targets, alpha=0.5)
        # closed loop: follow the planner's own moves, so leaves, edges and the root all occur
        for _ in range(3 * eps):
            nxt = planner.plan(state)
            assert_legal(tree, state.nodes, nxt)
            moved = random_state(rng, tree, runs=12, mavs=mavs, targets=targets, alpha=0.5)
            state = PlanningState(
                tree=tree,
                nodes=nxt,
                beliefs=moved.beliefs,
                alpha=0.5,
                velocities=moved.velocities,
                seen=moved.seen,
                random=moved.random,
            )


def test_optimal_objective_dominates_every_other_planner() -> None:
    rng = np.random.default_rng(2)
    others = [n for n in sorted(PLANNERS) if n != "optimal"]
    for eps, mavs, targets, alpha, clustered in itertools.product(
        (3, 5), (1, 2, 3, 4), (1, 8, 70), ALPHAS, (False, True)
    ):
        if eps == 5 and mavs == 4 and targets == 70:
            continue  # the same code path as smaller cases, at 14**4 combinations per run
        tree = QuadTree(eps=eps, length=2048.0, width=2048.0)
        state = random_state(rng, tree, runs=6, mavs=mavs, targets=targets, alpha=alpha, clustered=clustered)
        best = believed_objective(tree, make_planner("optimal").plan(state), state.beliefs, alpha)
        for name in others:
            if name == "paper-literal" and eps > 3:
                continue
            value = believed_objective(tree, make_planner(name).plan(state), state.beliefs, alpha)
            assert np.all(best >= value - 1e-12), (name, eps, mavs, targets, alpha, best - value)


def brute_force(state: PlanningState) -> tuple[float, tuple[int, ...]]:
    """max F over every joint move, and the lexicographically first maximiser in priority order."""
    tree = state.tree
    opts = [[int(k) for k in tree.option_table[n] if k >= 0] for n in state.nodes[0]]
    best_value, best_combo = -1.0, ()
    for combo in itertools.product(*opts):
        value = float(believed_objective(tree, np.array([combo]), state.beliefs[:1], state.alpha)[0])
        if value > best_value:
            best_value, best_combo = value, combo
    return best_value, best_combo


def test_optimal_equals_brute_force_including_tie_breaking() -> None:
    rng = np.random.default_rng(3)
    planner = make_planner("optimal")
    for trial in range(40):
        tree = QuadTree(eps=int(rng.integers(2, 5)), length=1024.0, width=1024.0)
        state = random_state(
            rng,
            tree,
            runs=1,
            mavs=int(rng.integers(1, 4)),
            targets=int(rng.integers(1, 12)),
            alpha=ALPHAS[trial % 4],
            clustered=bool(trial % 2),
        )
        value, combo = brute_force(state)
        chosen = planner.plan(state)[0]
        assert believed_objective(tree, chosen[None], state.beliefs, state.alpha)[0] == pytest.approx(
            value, abs=1e-12
        )
        assert tuple(int(k) for k in chosen) == combo


def test_optimal_spreads_where_the_paper_stacks() -> None:
    # Two targets in opposite quadrants, two MAVs at the root, alpha = 0.5, eps = 3:
    # the paper keeps U_2 at the root; the per-step optimum sends one MAV to each quadrant.
    tree = QuadTree(eps=3, length=1000.0, width=1000.0)
    beliefs = np.array([[[100.0, 900.0], [900.0, 100.0]]])  # NW and SE
    state = PlanningState(tree=tree, nodes=np.zeros((1, 2), dtype=np.int64), beliefs=beliefs, alpha=0.5)
    nw, se = tree.index(2, 0, 1), tree.index(2, 1, 0)
    assert sorted(make_planner("optimal").plan(state)[0].tolist()) == sorted([nw, se])
    assert make_planner("paper").plan(state)[0].tolist() == [nw, 0]
    f = {
        n: believed_objective(tree, make_planner(n).plan(state), beliefs, 0.5)[0]
        for n in ("paper", "optimal")
    }
    assert f["optimal"] == pytest.approx(2 * 0.75 / 2) and f["optimal"] > f["paper"]


def test_marginal_is_within_half_of_the_optimum() -> None:
    # F is monotone submodular and each MAV picks one option (a partition matroid): greedy >= 1/2 OPT.
    rng = np.random.default_rng(4)
    for mavs, targets, alpha in itertools.product((2, 3, 4), (3, 8, 20), ALPHAS):
        tree = QuadTree(eps=4, length=2048.0, width=2048.0)
        state = random_state(rng, tree, runs=10, mavs=mavs, targets=targets, alpha=alpha, clustered=True)
        opt = believed_objective(tree, make_planner("optimal").plan(state), state.beliefs, alpha)
        greedy = believed_objective(tree, make_planner("marginal").plan(state), state.beliefs, alpha)
        assert np.all(greedy >= 0.5 * opt - 1e-12)


def test_lookahead_with_horizon_one_and_no_motion_is_marginal() -> None:
    rng = np.random.default_rng(5)
    one_step = LookaheadPlanner(horizon=1)
    for eps, mavs, targets, alpha in itertools.product((3, 5), (1, 3, 6), (5, 40), ALPHAS):
        tree = QuadTree(eps=eps, length=3000.0, width=2000.0)
        s = random_state(rng, tree, runs=8, mavs=mavs, targets=targets, alpha=alpha, clustered=True)
        still = PlanningState(tree=tree, nodes=s.nodes, beliefs=s.beliefs, alpha=alpha, velocities=None)
        np.testing.assert_array_equal(one_step.plan(still), make_planner("marginal").plan(still))


def test_lookahead_compiled_prediction_gives_the_numpy_leaves() -> None:
    # The compiled pass the planner uses must give exactly the leaves of the numpy reference, with
    # reflections off every wall (speeds up to several region sides per step), never-seen targets
    # (their guess stays put), points on the border, and no velocities at all.
    rng = np.random.default_rng(11)
    for eps, horizon, dt in itertools.product((3, 6), (1, 3, 4), (1.0, 2.5)):
        tree = QuadTree(eps=eps, length=3000.0, width=2000.0)
        s = random_state(rng, tree, runs=6, mavs=2, targets=50, alpha=0.5)
        beliefs = s.beliefs.copy()
        beliefs[:, :4] = [[0.0, 0.0], [3000.0, 2000.0], [0.0, 2000.0], [1500.0, 0.0]]
        velocities = rng.normal(0.0, 2000.0, beliefs.shape)
        seen = rng.uniform(size=beliefs.shape[:2]) < 0.7
        for vel, mask in ((velocities, seen), (velocities, None), (None, seen)):
            state = PlanningState(
                tree=tree, nodes=s.nodes, beliefs=beliefs, alpha=0.5, velocities=vel, seen=mask
            )
            want = leaf_coords(tree, predict_positions(state, horizon, dt))
            got = predicted_leaves(state, horizon, dt)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])


def test_lookahead_goes_where_the_target_will_be() -> None:
    # One target at the east edge of the MAV's leaf, moving east one cell per step: marginal hovers
    # (the target is in its cell now), lookahead moves east to meet it.
    tree = QuadTree(eps=3, length=400.0, width=400.0)  # leaves of 100 m
    here = tree.index(3, 1, 1)
    state = PlanningState(
        tree=tree,
        nodes=np.array([[here]]),
        beliefs=np.array([[[195.0, 150.0]]]),
        alpha=0.5,
        velocities=np.array([[[100.0, 0.0]]]),
        seen=np.array([[True]]),
    )
    assert make_planner("marginal").plan(state)[0, 0] == here
    assert make_planner("lookahead").plan(state)[0, 0] == tree.index(3, 2, 1)


def test_random_is_a_pure_function_of_state_random() -> None:
    tree = QuadTree(eps=4, length=800.0, width=800.0)
    planner = make_planner("random")
    node = tree.index(3, 1, 2)  # inner node: 14 options
    options = tree.option_table[node]
    n = int(tree.option_count[node])
    u = (np.arange(n) + 0.5) / n
    state = PlanningState(
        tree=tree, nodes=np.full((1, n), node), beliefs=np.zeros((1, 2, 2)), alpha=0.5, random=u[None]
    )
    np.testing.assert_array_equal(planner.plan(state)[0], options[:n])  # u in [k/n, (k+1)/n) -> option k
    np.testing.assert_array_equal(planner.plan(state), planner.plan(state))
    with pytest.raises(ValueError, match="state.random"):
        planner.plan(
            PlanningState(tree=tree, nodes=np.zeros((1, 1), np.int64), beliefs=np.zeros((1, 1, 2)), alpha=0.5)
        )


def test_static_root_climbs_to_the_root_and_stays() -> None:
    rng = np.random.default_rng(6)
    tree = QuadTree(eps=5, length=1000.0, width=1000.0)
    state = random_state(rng, tree, runs=5, mavs=4, targets=3, alpha=0.5)
    planner = make_planner("static-root")
    nodes = state.nodes
    for _ in range(tree.eps + 2):
        depth_before = tree.node_depth[nodes]
        nodes = planner.plan(PlanningState(tree=tree, nodes=nodes, beliefs=state.beliefs, alpha=0.5))
        np.testing.assert_array_equal(tree.node_depth[nodes], np.maximum(depth_before - 1, 1))
    assert np.all(nodes == 0)


def test_acmommt_holds_its_depth_and_spreads_the_team() -> None:
    rng = np.random.default_rng(7)
    tree = QuadTree(eps=5, length=4096.0, width=4096.0)
    planner = ACMOMMTPlanner()
    d_star = planner.target_depth(tree.eps)
    assert d_star == 3
    nodes = np.zeros((20, 3), dtype=np.int64)  # everyone at the root, as in the paper
    for step in range(12):
        s = random_state(rng, tree, runs=20, mavs=3, targets=8, alpha=0.5)
        nodes = planner.plan(PlanningState(tree=tree, nodes=nodes, beliefs=s.beliefs, alpha=0.5, seen=s.seen))
        if step >= d_star - 1:
            assert np.all(tree.node_depth[nodes] == d_star)
    # sequential decisions and repulsion: MAVs that start together do not stay stacked
    stacked = np.mean([len(set(row)) < 3 for row in nodes.tolist()])
    assert stacked < 0.5


def test_optimal_refuses_more_than_four_mavs() -> None:
    tree = QuadTree(eps=3, length=100.0, width=100.0)
    state = PlanningState(tree=tree, nodes=np.zeros((1, 5), np.int64), beliefs=np.zeros((1, 2, 2)), alpha=0.5)
    with pytest.raises(ValueError, match="A <= 4"):
        make_planner("optimal").plan(state)


@pytest.mark.parametrize("name", NEW)
def test_simulate_runs_every_new_planner(name: str) -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        code = gcs_main(["simulate", "--planner", name, "--steps", "30", "--runs", "2", "--json"])
    assert code == 0
    summary = json.loads(out.getvalue())
    assert summary["planner"] == name and summary["runs"] == 2
    assert 0.0 <= summary["g"] <= 1.0
