"""Offline results with fixed seeds are exactly the stored numbers (the guide's tables depend on them).

``tests/support/data/offline_reference.json`` was written from the simulator as it was *before* the speed
work (commit 7d1fcc2), by running this module as a script with that commit's code on
the path::

    git archive 7d1fcc2 | tar -x -C /tmp/orig
    PYTHONPATH=/tmp/orig .venv/bin/python tests/unit/test_offline_reference.py --write

Every optimisation since must reproduce those numbers bit for bit: g, Upsilon, Psi and the cost of
every run, the per-depth observation counts, and the per-step trace g_t.  The cases cover every
planner, the sensor with noise, misses and false positives, both start modes, lockstep batches that
span several randomness blocks, and the size the speed target is set at, (A, B, eps) = (64, 1024, 8).
Floats are stored as ``float.hex`` so that equality is exact, not "close".

Regenerating the file is only right when a change of results is intended and said so in the
guide; a speed-up must never need it.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.config import load_config
from gcs.model.spec import MissionSpec
from gcs.offline_mission import run_batch

pytestmark = pytest.mark.unit

REFERENCE = Path(__file__).resolve().parents[1] / "support" / "data" / "offline_reference.json"

# name -> (config overrides, run indices); Gamma > 50 spans several randomness blocks.
CASES: dict[str, tuple[dict[str, Any], list[int]]] = {
    "paper-default": ({"mission.steps": 230}, [0, 1, 2, 3, 4]),
    "paper-runs-apart": ({"mission.steps": 230}, [3, 17]),
    "paper-sensor": (
        {
            "mission.steps": 160,
            "sensor.noise": 4.0,
            "sensor.miss_probability": 0.3,
            "sensor.false_positive_rate": 0.2,
            "mission.start": "leaves",
            "simulation.seed": 11,
        },
        [0, 1, 2],
    ),
    "paper-dt": ({"mission.steps": 120, "mission.step_seconds": 2.5, "tracker.process_noise": 3.0}, [0, 1]),
    "paper-large": (
        {
            "mission.steps": 120,
            "mission.mavs": 64,
            "targets.count": 1024,
            "tree.depth": 8,
            "simulation.seed": 5,
        },
        [0, 1],
    ),
    "paper-literal": (
        {"mission.steps": 100, "planner.name": "paper-literal", "tree.depth": 4, "planner.alpha": 0.2},
        [0, 1, 2],
    ),
    "marginal": ({"mission.steps": 120, "planner.name": "marginal", "sensor.noise": 1.0}, [0, 1]),
    "optimal": ({"mission.steps": 80, "planner.name": "optimal", "mission.mavs": 2}, [0, 1]),
    "lookahead": ({"mission.steps": 80, "planner.name": "lookahead", "sensor.noise": 1.0}, [0, 1]),
    "acmommt": ({"mission.steps": 120, "planner.name": "acmommt", "mission.mavs": 5}, [0, 1]),
    "random": ({"mission.steps": 120, "planner.name": "random"}, [0, 1]),
    "static-root": ({"mission.steps": 60, "planner.name": "static-root"}, [0]),
    # The planners experiment's largest team, for the planners that cost the most there.
    "acmommt-team": (
        {"mission.steps": 120, "planner.name": "acmommt", "mission.mavs": 8, "targets.count": 64},
        [0, 1, 2],
    ),
    "lookahead-team": (
        {
            "mission.steps": 120,
            "planner.name": "lookahead",
            "mission.mavs": 8,
            "targets.count": 64,
            "planner.alpha": 0.9,
        },
        [0, 1, 2],
    ),
    "marginal-team": (
        {
            "mission.steps": 120,
            "planner.name": "marginal",
            "mission.mavs": 8,
            "targets.count": 64,
            "planner.alpha": 0.1,
        },
        [0, 1],
    ),
}


def simulate(name: str) -> dict[str, Any]:
    """The numbers one case produces, in the stored (JSON, exact) form."""
    overrides, runs = CASES[name]
    spec = MissionSpec.from_config(load_config(None, overrides))
    res = run_batch(spec, runs, keep_trace=True)
    return {
        "runs": runs,
        "g": [float(x).hex() for x in res.g],
        "upsilon": [float(x).hex() for x in res.upsilon],
        "psi": [float(x).hex() for x in res.psi],
        "cost": [float(x).hex() for x in res.cost],
        "depth_counts": res.depth_counts.tolist(),
        "g_trace_sha256": hashlib.sha256(
            np.ascontiguousarray(res.g_trace, dtype="<f8").tobytes()
        ).hexdigest(),
    }


@pytest.fixture(scope="module")
def reference() -> dict[str, Any]:
    return json.loads(REFERENCE.read_text())


def test_every_case_has_stored_numbers(reference: dict[str, Any]) -> None:
    assert sorted(reference) == sorted(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_offline_results_are_the_stored_numbers(reference: dict[str, Any], name: str) -> None:
    got, want = simulate(name), reference[name]
    for key in want:
        assert got[key] == want[key], (
            f"{name}: {key} differs from the stored numbers (seeded results changed)"
        )


def test_stored_numbers_are_not_trivial(reference: dict[str, Any]) -> None:
    """A guard against a reference written from a broken simulator: scores in (0, 1), runs differ."""
    for name, case in reference.items():
        g = [float.fromhex(x) for x in case["g"]]
        assert all(0.0 < x <= 1.0 for x in g), name
        if len(g) > 1 and name != "static-root":
            assert len(set(g)) > 1, f"{name}: every run scored the same"


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit(
            "usage: tests/unit/test_offline_reference.py --write   (only when results are meant to change)"
        )
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps({name: simulate(name) for name in CASES}, indent=1) + "\n")
    print(f"written {REFERENCE}")


@pytest.mark.parametrize("blocks_ahead", [1, 2, 3])
def test_drawing_the_targets_normals_ahead_changes_no_number(monkeypatch, blocks_ahead):
    """The world's normals come in spans of whole blocks; any span length gives the same missions."""
    from gcs import offline_mission

    spec = MissionSpec.from_config(load_config(None, {"mission.steps": 230, "sensor.noise": 1.0}))
    whole = run_batch(spec, [0, 1, 2], keep_trace=True)
    per_block = 3 * offline_mission.BLOCK * spec.targets.count * 4 * 8
    monkeypatch.setattr(offline_mission, "WORLD_AHEAD_BYTES", blocks_ahead * per_block)
    assert (
        offline_mission.WorldNoise.allocate(3, spec).normals.shape[1] == blocks_ahead * offline_mission.BLOCK
    )
    spans = run_batch(spec, [0, 1, 2], keep_trace=True)
    for name in ("g", "upsilon", "psi", "cost", "depth_counts", "g_trace"):
        assert np.array_equal(getattr(whole, name), getattr(spans, name)), name
