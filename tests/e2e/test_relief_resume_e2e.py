"""A GCS killed in a mission longer than a battery, and ``--resume``d: during a relief flight it finishes its
steps; away until every autopilot has landed (its own failsafes), the landed vehicles are its spares once the
crew has swapped their packs.  The bars are the relief's own, from the emulator's ground truth
(tests/support/relief_harness.py), with the time the GCS was away left to the autopilots.
"""

from __future__ import annotations

import json
import signal
import time

import pytest
from relief_harness import caught_out, check_truth, relief_fleet
from serve_harness import TruthTail, gcs_serve
from waiting import wait_until

pytestmark = pytest.mark.e2e


def killed_when(gcs, cond, what: str) -> float:
    """``kill -9`` of the GCS as soon as ``cond()`` holds; the wall time of the kill."""
    wait_until(cond, what, timeout=300, poll=0.05)
    gcs.proc.send_signal(signal.SIGKILL)
    killed = time.time()
    gcs.proc.wait(10)
    return killed


def test_a_gcs_killed_during_a_relief_flight_is_resumed_and_finishes(tmp_path):
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    with relief_fleet(tmp_path, 4) as (_, port, config):
        serve_args = ("--vehicles", "3", "--steps", "20", "--udp", f"127.0.0.1:{port}")
        with gcs_serve(logs, *serve_args, config=config) as first:

            def relief_after_a_step() -> bool:  # a spare on its way up, after a step was journalled
                states = first.records("state")
                return bool(states) and any(r["t"] > states[0]["t"] for r in first.records("launch"))

            killed = killed_when(
                first, relief_after_a_step, "a relief launched after the first journalled step"
            )
        with gcs_serve(logs, *serve_args, "--resume", str(logs), config=config) as again:
            code = again.wait(timeout=600)
    assert code == 0, again.stdout[-2000:] + again.stderr[-4000:]
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["resumed"] is not None and summary["steps"] == 20, summary
    back_at = again.records("resumed")[-1]["wall"]
    check_truth(truth, summary, away=(killed, back_at), caught=caught_out(again, back_at))


def test_a_gcs_away_until_every_autopilot_has_landed_resumes_with_the_swapped_packs(tmp_path):
    """Killed during a relief and away until every autopilot has landed its vehicle (HOLD, then its own
    low-battery LAND): ``--resume`` takes nobody back in the air, but the relief was at work, so the landed
    vehicles are its spares once their packs read full (the crew swaps them) -- the mission goes on and
    finishes its steps, where without a relief it would be refused (nothing to take back)."""
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    with relief_fleet(tmp_path, 4) as (_, port, config):
        serve_args = ("--vehicles", "3", "--steps", "10", "--udp", f"127.0.0.1:{port}")
        with gcs_serve(logs, *serve_args, config=config) as first:
            killed = killed_when(
                first,
                lambda: bool(first.records("battery_return")) and bool(first.records("state")),
                "a return after the first journalled step",
            )
        world = TruthTail(truth)
        wait_until(
            world.all_down, "every vehicle down and disarmed by its own autopilot", timeout=300, poll=0.2
        )
        with gcs_serve(logs, *serve_args, "--resume", str(logs), config=config) as again:
            code = again.wait(timeout=600)
    assert code == 0, again.stdout[-2000:] + again.stderr[-4000:]
    summary = json.loads((logs / "summary.json").read_text())
    resumed = again.records("resumed")[-1]
    assert summary["resumed"] is not None and resumed["taken_back"] == [], resumed  # nobody was in the air
    assert summary["steps"] == 10, summary
    joins = [r for r in again.records("join") if r["wall"] > resumed["wall"]]
    assert joins, "no spare joined after the resume"
    check_truth(truth, summary, away=(killed, resumed["wall"]), caught=caught_out(again, resumed["wall"]))
