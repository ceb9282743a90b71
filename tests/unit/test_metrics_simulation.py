"""Metrics on hand-computed missions, and determinism of the offline simulator."""

import dataclasses

import numpy as np
import pytest

from gcs.config import load_config
from gcs.model import planners
from gcs.model.metrics import MetricsAccumulator, g_score, instantaneous_g
from gcs.model.spec import MissionSpec
from gcs.offline_mission import run_batch

pytestmark = pytest.mark.unit


class StayPut:
    """A test planner: every MAV keeps its node."""

    name = "stay"

    def plan(self, state):
        return state.nodes.copy()


def spec_for(**overrides) -> MissionSpec:
    return MissionSpec.from_config(load_config(None, overrides))


def test_accumulator_on_a_hand_computed_mission():
    m = MetricsAccumulator(runs=1, eps=3, alpha=0.25, targets=2)
    m.add(np.array([[3, 0]]), np.array([[3, 1]]))  # target 0 at a leaf (r=1), target 1 unseen
    m.add(np.array([[1, 2]]), np.array([[1, 2]]))  # r = 1/4 and 1/2
    assert m.upsilon[0] == 3 and m.psi[0] == pytest.approx(1 + 0.25 + 0.5)
    assert m.cost[0] == (0 + 2) + (2 + 1)
    assert m.g[0] == pytest.approx((0.25 * 3 + 0.75 * 1.75) / (2 * 2))
    assert list(m.depth_share()) == pytest.approx([1 / 3, 1 / 3, 1 / 3])
    assert instantaneous_g(np.array([[3, 0]]), 3, 0.25)[0] == pytest.approx((0.25 + 0.75) / 2)
    assert g_score(np.array([10.0]), np.array([10.0]), 0.5, 5, 2)[0] == 1.0


@pytest.mark.parametrize("alpha", [0.0, 0.3, 1.0])
def test_a_tree_of_one_level_scores_one(alpha):
    res = run_batch(spec_for(**{"tree.depth": 1, "planner.alpha": alpha, "mission.steps": 50}), [0, 1])
    assert np.allclose(res.g, 1.0)
    assert np.allclose(res.cost, 0.0)


@pytest.mark.parametrize("eps,alpha", [(5, 0.5), (3, 0.1), (7, 0.9)])
def test_a_mav_parked_at_the_root_scores_alpha_plus_resolution_of_the_root(monkeypatch, eps, alpha):
    monkeypatch.setitem(planners.PLANNERS, "stay", StayPut)
    spec = spec_for(**{"tree.depth": eps, "planner.alpha": alpha, "mission.steps": 40, "mission.mavs": 1})
    res = run_batch(dataclasses.replace(spec, planner="stay"), [0, 1, 2])
    assert np.allclose(res.g, alpha + (1 - alpha) / 2 ** (eps - 1))
    assert np.allclose(res.cost, 40 * (eps - 1))
    assert (res.depth_counts[:, 1:] == 0).all() and (res.depth_counts[:, 0] == 40 * 8).all()


def test_scores_stay_in_range_and_the_paper_planner_beats_parking_at_the_root(monkeypatch):
    monkeypatch.setitem(planners.PLANNERS, "stay", StayPut)
    spec = spec_for(**{"mission.steps": 300, "planner.alpha": 0.1})
    paper = run_batch(spec, range(6))
    parked = run_batch(dataclasses.replace(spec, planner="stay"), range(6))
    assert ((paper.g >= 0) & (paper.g <= 1)).all()
    assert paper.g.mean() > parked.g.mean()


def test_a_run_does_not_depend_on_its_batch_or_the_worker_count():
    spec = spec_for(
        **{
            "mission.steps": 120,
            "sensor.noise": 10.0,
            "sensor.miss_probability": 0.2,
            "sensor.false_positive_rate": 0.1,
            "mission.start": "leaves",
        }
    )
    together = run_batch(spec, [0, 1, 2, 3])
    apart = [run_batch(spec, [i]) for i in (2, 0, 3, 1)]
    for res in apart:
        i = int(res.runs[0])
        assert res.g[0] == together.g[i] and res.cost[0] == together.cost[i]
        assert (res.depth_counts[0] == together.depth_counts[i]).all()


def test_seeds_matter():
    a = run_batch(spec_for(**{"mission.steps": 100, "simulation.seed": 1}), [0, 1])
    b = run_batch(spec_for(**{"mission.steps": 100, "simulation.seed": 2}), [0, 1])
    assert not np.array_equal(a.psi, b.psi)
    assert a.g[0] != a.g[1]


def test_misses_and_false_positives_do_not_change_the_noise_numbers():
    """Paired comparisons over the sensor's parameters: each draws from its own stream."""
    from gcs.offline_mission import BlockDraws, WorldNoise, draw_block
    from vehicles.core.randomness import run_streams

    def block(**sensor):
        spec = spec_for(**{"sensor.noise": 25.0, **{f"sensor.{k}": v for k, v in sensor.items()}})
        buffers = BlockDraws.allocate(2, spec, 20)
        world = WorldNoise.allocate(2, spec)
        return draw_block(
            [run_streams(3, i) for i in range(2)], spec, 20, np.array([True, True]), buffers, world, 0
        )

    plain, missing, false = block(), block(miss_probability=0.3), block(false_positive_rate=0.2)
    assert "miss" not in plain and "miss" in missing and "fp_where" in false
    assert np.array_equal(plain["noise"], missing["noise"]) and np.array_equal(plain["noise"], false["noise"])
    assert np.array_equal(plain["world"], false["world"]) and np.array_equal(
        plain["guesses"], missing["guesses"]
    )
    both = block(miss_probability=0.3, false_positive_rate=0.2)
    assert np.array_equal(both["miss"], missing["miss"]) and np.array_equal(
        both["fp_target"], false["fp_target"]
    )
