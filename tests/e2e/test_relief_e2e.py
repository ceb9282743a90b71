"""Missions longer than a battery, end to end: planned returns, spares that relieve, A that changes in the air.

``sim_vehicles spawn --count 5 --battery-minutes 4 --battery-swap-seconds 20`` (a ground crew swaps the
pack of a vehicle that landed) and ``gcs serve --vehicles 3 --steps 20``: a mission several batteries
long at x10.  From the emulator's ground truth: at least two relief flights, no airborne vehicle ever
below its reserve minus 5 points, the separation kept throughout (returns and joins included), every
vehicle down and disarmed at the end.  And without spares the plan shrinks and the mission ends, exit 0,
once the last vehicle has gone home.  (The GCS killed in such a mission: test_relief_resume_e2e.py.)
"""

from __future__ import annotations

import json

import pytest
from relief_harness import BATTERY, SPEEDUP, check_truth, relief_config
from serve_harness import fleet, gcs_serve

pytestmark = pytest.mark.e2e


def test_a_mission_several_batteries_long_is_flown_with_relief_flights(tmp_path):
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    config = relief_config(tmp_path)
    with gcs_serve(logs, "--vehicles", "3", "--steps", "20", config=config) as gcs:
        with fleet(
            "--count",
            "5",
            "--speedup",
            SPEEDUP,
            *BATTERY,
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
            config=config,
        ):
            code = gcs.wait(timeout=600)
    assert code == 0, gcs.stdout[-2000:] + gcs.stderr[-4000:]
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["steps"] == 20, summary["end_reason"]
    assert summary["joins"] >= 2 and summary["battery_returns"] >= 2, summary
    assert summary["lowest_battery_airborne"] >= 0.20, summary["lowest_battery_airborne"]
    assert summary["vehicle_time_flown_s"] > 0
    assert len({s for r in gcs.records("join") for s in [r["sysid"]]}) >= 2  # different spares joined
    steps = gcs.records("step")
    assert {len(r["sysids"]) for r in steps} <= {1, 2, 3}  # A varied, never above mission.mavs
    check_truth(truth, {k: summary[k] for k in ("battery_returns", "joins", "swaps")})


def test_without_spares_the_plan_shrinks_and_the_mission_ends_when_none_is_left(tmp_path):
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    config = relief_config(tmp_path)
    with gcs_serve(logs, "--vehicles", "3", "--steps", "200", config=config) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            SPEEDUP,
            "--battery-minutes",
            "8",
            "--battery-charge",
            "2:0.85",
            "--battery-charge",
            "3:0.7",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
            config=config,
        ):
            code = gcs.wait(timeout=600)
    assert code == 0, gcs.stdout[-2000:] + gcs.stderr[-4000:]
    assert "no vehicle left in the plan (every battery spent, no spare left)" in gcs.stdout
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["battery_returns"] == 3 and summary["joins"] == 0 and summary["steps"] < 200, summary
    sizes = [len(r["sysids"]) for r in gcs.records("step")]
    assert sizes[0] == 3 and min(sizes) >= 1 and sizes == sorted(sizes, reverse=True), sizes
    check_truth(truth, summary)
