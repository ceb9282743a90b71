"""Missions longer than a battery, end to end: planned returns, spares that relieve, A that changes in the air.

``sim_vehicles spawn --count 5 --battery-minutes 4 --battery-swap-seconds 20`` (a ground crew swaps the
pack of a vehicle that landed) and ``gcs serve --vehicles 3 --steps 20``: a mission several batteries
long at x10.  From the emulator's ground truth: at least two relief flights, no airborne vehicle ever
below its reserve minus 5 points, the separation kept throughout (returns and joins included), every
vehicle down and disarmed at the end.  Then: the GCS killed during a relief and ``--resume``d; and
without spares the plan shrinks and the mission ends, exit 0, once the last vehicle has gone home.
"""

from __future__ import annotations

import json
import signal
import time

import pytest
from serve_harness import DEMO, fleet, gcs_serve, min_separation, read_truth
from waiting import wait_until

from gcs.config import load_config

pytestmark = pytest.mark.e2e

SPEEDUP = "10"
BATTERY = ("--battery-minutes", "4", "--battery-swap-seconds", "20")


def relief_config(tmp_path):
    """The tests' demo field with the pads in a row near the south-west corner, clear of every node's hover points
    (at the field's centre they would lie under the root: returns and take-offs would wait on the vehicles above;
    the GCS warns about that)."""
    path = tmp_path / "relief.toml"
    path.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nspawn_x = 5.0\nspawn_y = 5.0\n", 1))
    return path


def battery_floor(ticks: list[dict]) -> float:
    """The lowest true battery of any airborne vehicle over the whole truth log."""
    return min(
        (v["battery"] for r in ticks for v in r["vehicles"] if v["pos"][2] > 0.5 and "battery" in v),
        default=1.0,
    )


def caught_out(gcs, resumed_wall: float) -> set[int]:
    """Vehicles the resumed GCS sent home (or down) at once: what the outage left of their packs."""
    return {
        r["sysid"]
        for r in gcs.records()
        if r.get("kind") in ("battery_return", "battery_land")
        and resumed_wall <= r["wall"] <= resumed_wall + 5.0
    }


def check_truth(
    truth, relief: dict, away: tuple[float, float] | None = None, caught: set[int] = frozenset()
) -> None:
    """The relief's bars from the ground truth.  ``away`` (wall times): while the GCS was dead the autopilots
    fly on their own failsafes (HOLD, then LAND on a low pack: from the root, 104 m up, a 4-minute pack may
    run flat on the way down), and a vehicle the GCS finds in the air on a drained pack flies home on what is
    left -- so from the crash until those are down the battery bar is not the GCS's to keep."""
    cfg = load_config(DEMO)  # (the relief config differs only in where the pads are)
    _, ticks = read_truth(truth)
    if away is not None:  # ... until the vehicles it found in the air are down: they were caught out by it
        first = next((r for r in ticks if r["wall"] >= away[1]), None)
        up = (
            {v["sysid"] for v in first["vehicles"] if v["pos"][2] > 0.5} & caught
            if first is not None
            else set()
        )
        for r in ticks:
            if r["wall"] >= away[1] and up:
                up -= {v["sysid"] for v in r["vehicles"] if v["pos"][2] <= 0.5 and not v["armed"]}
                away = (away[0], r["wall"])
    ours = [r for r in ticks if away is None or not away[0] <= r["wall"] <= away[1]]
    floor = battery_floor(ours)
    assert floor >= cfg.gcs.battery_reserve - 0.05, (
        f"an airborne vehicle's battery fell to {floor:.0%} ({relief})"
    )
    sep = min_separation(ticks)
    assert sep >= cfg.gcs.separation_m, f"separation {sep:.2f} m"
    last = ticks[-1]["vehicles"]
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in last), last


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


def test_a_gcs_killed_during_a_relief_flight_is_resumed_and_finishes(tmp_path):
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = relief_config(tmp_path)
    with fleet(
        "--count",
        "4",
        "--speedup",
        SPEEDUP,
        *BATTERY,
        "--out",
        f"127.0.0.1:{port}",
        "--truth-log",
        str(truth),
        config=config,
    ):
        with gcs_serve(
            logs, "--vehicles", "3", "--steps", "20", "--udp", f"127.0.0.1:{port}", config=config
        ) as first:

            def relief_after_a_step() -> bool:  # a spare on its way up, after a step was journalled
                states = first.records("state")
                return bool(states) and any(r["t"] > states[0]["t"] for r in first.records("launch"))

            wait_until(
                relief_after_a_step,
                "a relief launched after the first journalled step",
                timeout=300,
                poll=0.05,
            )
            first.proc.send_signal(signal.SIGKILL)
            killed = time.time()
            first.proc.wait(10)
        with gcs_serve(
            logs,
            "--vehicles",
            "3",
            "--steps",
            "20",
            "--udp",
            f"127.0.0.1:{port}",
            "--resume",
            str(logs),
            config=config,
        ) as again:
            code = again.wait(timeout=600)
    assert code == 0, again.stdout[-2000:] + again.stderr[-4000:]
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["resumed"] is not None and summary["steps"] == 20, summary
    back_at = again.records("resumed")[-1]["wall"]
    check_truth(truth, summary, away=(killed, back_at), caught=caught_out(again, back_at))


def _all_down(truth) -> bool:
    """Every vehicle on the ground and disarmed, in the truth log's latest tick."""
    lines = truth.read_text().splitlines() if truth.exists() else []
    for line in reversed(lines):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # the line being written
            continue
        if "tick" in rec:
            return all(not v["armed"] and v["pos"][2] < 0.6 for v in rec["vehicles"])
    return False


def test_a_gcs_away_until_every_autopilot_has_landed_resumes_with_the_swapped_packs(tmp_path):
    """Killed during a relief and away until every autopilot has landed its vehicle (HOLD, then its own
    low-battery LAND): ``--resume`` takes nobody back in the air, but the relief was at work, so the landed
    vehicles are its spares once their packs read full (the crew swaps them) -- the mission goes on and
    finishes its steps, where without a relief it would be refused (nothing to take back)."""
    truth, logs = tmp_path / "truth.jsonl", tmp_path / "logs"
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = relief_config(tmp_path)
    serve_args = ("--vehicles", "3", "--steps", "10", "--udp", f"127.0.0.1:{port}")
    with fleet(
        "--count",
        "4",
        "--speedup",
        SPEEDUP,
        *BATTERY,
        "--out",
        f"127.0.0.1:{port}",
        "--truth-log",
        str(truth),
        config=config,
    ):
        with gcs_serve(logs, *serve_args, config=config) as first:
            wait_until(
                lambda: bool(first.records("battery_return")) and bool(first.records("state")),
                "a return after the first journalled step",
                timeout=300,
                poll=0.05,
            )
            first.proc.send_signal(signal.SIGKILL)
            killed = time.time()
            first.proc.wait(10)
        wait_until(
            lambda: _all_down(truth), "every vehicle down and disarmed by its own autopilot", timeout=300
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
