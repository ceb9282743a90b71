"""Worker processes change nothing: a run's result depends on (seed, run index, parameters) alone.

Integration, not unit: these start a pool of worker processes (``--workers 2``), which the unit
layer does not.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from offline_cli import RUNS, STEPS, run_cli, spec_for, tiny

from gcs.montecarlo import run_many
from gcs.offline_mission import run_batch

pytestmark = pytest.mark.integration


def test_a_pool_of_two_workers_gives_the_batch_s_runs():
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
    pooled = run_many(spec, 4, workers=2)
    assert (pooled.g == together.g).all() and (pooled.psi == together.psi).all()


def test_results_do_not_depend_on_workers(tmp_path: Path) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    tiny("fig10", one)
    code, _, _ = run_cli(
        "experiments",
        "fig10",
        "--runs",
        str(RUNS + 1),
        "--steps",
        str(STEPS),
        "--out",
        str(two),
        "--workers",
        "2",
    )
    assert code == 0
    rows_two = (two / "fig10.csv").read_text().splitlines()
    # runs 0..R-1 of the 2-worker, R+1-run batch are the 1-worker rows, byte for byte
    wanted = [
        r for r in rows_two if r.split(",")[12] in {str(i) for i in range(RUNS)} or r.startswith("experiment")
    ]
    assert (one / "fig10.csv").read_text().splitlines() == wanted
