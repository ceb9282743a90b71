"""The real-vehicle step model (gcs/model/transit.py): a step lasts the lockstep move at the vehicles' speeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.config import load_live_config
from gcs.model.spec import MissionSpec
from gcs.model.transit import TransitModel, leg_seconds
from gcs.offline_mission import run_batch

pytestmark = pytest.mark.unit


def test_a_leg_speeds_up_cruises_and_slows_down_or_is_a_triangle_when_short():
    assert leg_seconds(np.array(0.0), 5.0, 1.0) == 0.0
    assert leg_seconds(np.array(100.0), 5.0, 1.0) == pytest.approx(100 / 5 + 5 / 1)  # cruise 20 s + ramps 5 s
    assert leg_seconds(np.array(4.0), 5.0, 1.0) == pytest.approx(2 * math.sqrt(4.0))  # never reaches 5 m/s


def test_a_step_is_the_slowest_climb_the_slowest_crossing_and_the_slowest_descent():
    tree = load_live_config().tree_geometry()
    model = TransitModel(5.0, 2.5, 1.5, 1.0, settle_s=1.0, overhead_s=2.0, layer_m=4.0)
    before = np.array([[0, 0, 0]])  # all three at the root (104 m, slots 0, 4 and 8 m higher)
    after = np.array([[3, 0, 0]])  # the first to a depth-2 node (52 m), 127 m away
    across = math.hypot(*(tree.centre[3][:2] - tree.centre[0][:2]))
    descent = tree.centre[0][2] - tree.centre[3][2]
    want = (across / 5 + 5) + (descent / 1.5 + 1.5) + 1.0 + 2.0  # nothing climbs
    assert model.step_seconds(tree, before, after) == pytest.approx([want])
    assert model.step_seconds(tree, after, after) == pytest.approx([3.0])  # nobody moves: settle + overhead
    back = model.step_seconds(tree, after, before)[0]
    assert back == pytest.approx(
        (descent / 2.5 + 2.5) + (across / 5 + 5) + 3.0
    )  # climbs faster than it sinks


def test_offline_missions_under_the_transit_model_report_their_real_step_length():
    cfg = load_live_config(None, {"mission.steps": 8, "simulation.runs": 4, "vehicle_model.kind": "transit"})
    spec = MissionSpec.from_config(cfg)
    assert spec.transit is not None and spec.transit.layer_m == cfg.gcs.vertical_spacing_m
    result = run_batch(spec, range(4))
    assert np.all(result.mean_step_s >= cfg.vehicle_model.settle_s)
    assert np.all(np.isfinite(result.g)) and np.all((0 <= result.g) & (result.g <= 1))
    instant = run_batch(MissionSpec.from_config(load_live_config(None, {"mission.steps": 8})), range(4))
    assert np.all(instant.mean_step_s == cfg.mission.step_seconds)
