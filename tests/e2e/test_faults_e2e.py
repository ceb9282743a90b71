"""End to end through the impairment proxy: the demo mission on a lossy link, and a total outage.

Real processes on loopback: ``gcs serve`` <- ``sim_vehicles proxy`` <- ``sim_vehicles spawn``.  The
emulator runs at ``--speedup 5``: the proxy's 50 ms are then 0.25 s of vehicle time (at 10 they
would be half a second, more than a field radio adds), and the proxy carries ~600 datagrams/s.
"""

from __future__ import annotations

import itertools
import re
from concurrent.futures import ThreadPoolExecutor

import pytest
from faults_harness import fly, impairment_args
from serve_harness import DEMO

from gcs.config import load_config

pytestmark = pytest.mark.e2e

SPEEDUP = 5.0
STEPS = 6


def test_demo_mission_through_20_percent_loss_scores_like_the_lossless_run(tmp_path):
    seed = 3
    # the twins fly side by side (their own processes and ports): half the wall time, and the same load on both
    with ThreadPoolExecutor(2) as pool:
        clean_run = pool.submit(fly, tmp_path / "lossless", seed, STEPS, None, speedup=SPEEDUP)
        lossy_run = pool.submit(fly, tmp_path / "lossy", seed, STEPS, impairment_args(0.2), speedup=SPEEDUP)
        clean, lossy = clean_run.result(), lossy_run.result()
    for run in (clean, lossy):
        assert run.code == 0, run.stdout + run.stderr[-3000:]
        assert len(run.kind("step")) == STEPS
    up, down = lossy.proxy_stats["up"], lossy.proxy_stats["down"]
    for d in (up, down):  # the impairment really happened, both ways
        assert 0.15 < d["lost"] / d["received"] < 0.25 and d["reordered"] > 0.05 * d["received"]
    g_clean, g_lossy = clean.evaluate()["steps"]["g"], lossy.evaluate()["steps"]["g"]
    assert abs(g_lossy - g_clean) <= 0.05, (g_lossy, g_clean)
    assert not [r for r in lossy.kind("link") if r["event"] == "lost"]  # 20 % loss is not a lost link
    assert lossy.kind("end")[-1]["summary"]["lost"] == []
    assert lossy.min_separation() >= load_config(DEMO).gcs.separation_m
    _, ticks = lossy.truth()
    steps = lossy.kind("step")
    flight = [r for r in ticks if steps[0]["vehicle_time"] <= r["t"] <= steps[-1]["vehicle_time"]]
    modes = {v["mode"] for r in flight for v in r["vehicles"]}
    assert modes == {"OFFBOARD"}, modes  # the streams kept every autopilot's offboard timeout fed
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])


def outage_config(tmp_path, outage_s: float):
    """The demo config with the link sized for outages of ``outage_s`` wall seconds at ``SPEEDUP``.

    The GCS's ``link_timeout_s`` (wall) and the autopilot's COM_OF_LOSS_T and COM_DL_LOSS_T (vehicle
    seconds) are set above the outage with margin: the vehicles keep flying to their last setpoint
    (each one a hover point in its own layer and column), and nobody is declared lost.  With the
    demo's 2 s link timeout the same outage makes every vehicle leave the plan: see docs/faults.md.
    """
    sized = 2.4 * outage_s * SPEEDUP  # vehicle seconds
    text = DEMO.read_text()
    for key, value in (
        ("offboard_loss_timeout", f"{sized:.1f}"),
        ("datalink_loss_timeout", str(int(sized))),
        ("offboard_loss_timeout_s", f"{sized:.1f}"),
        ("gcs_loss_timeout_s", f"{int(sized)}.0"),
        ("link_timeout_s", f"{2.0 * outage_s:.1f}"),
    ):
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.MULTILINE)
        assert n == 1, f"{key} not found once in {DEMO}"
    path = tmp_path / "outage.toml"
    path.write_text(text)
    return path


def test_five_second_total_outage_mid_mission_is_survived_without_a_landing(tmp_path):
    outage_s = 5.0
    cfg_path = outage_config(tmp_path, outage_s)
    marks: dict = {}

    def mid_mission(gcs, px):
        marks["before"] = len(gcs.wait_for_record("step", 2, timeout=120))
        px.outage()
        marks["sent_at_step"] = marks["before"]

    run = fly(
        tmp_path / "run",
        5,
        STEPS,
        impairment_args(0.0, reorder=0.0, delay_ms=20, jitter_ms=10) + ["--outage-on-signal", str(outage_s)],
        speedup=SPEEDUP,
        config=cfg_path,
        during=mid_mission,
    )
    assert run.code == 0, run.stdout + run.stderr[-3000:]
    assert len(run.kind("step")) == STEPS  # carried on to the normal end
    up, down = run.proxy_stats["up"], run.proxy_stats["down"]
    # the outage was total and long: >= 4 s of telemetry (3 vehicles, >= 10 msg/s each at x5) dropped
    assert up["outage"] > 4.0 * 3 * 10 * SPEEDUP and down["outage"] > 0
    assert not [r for r in run.kind("link") if r["event"] == "lost"]
    _, ticks = run.truth()
    steps = run.kind("step")
    first, last = steps[0]["vehicle_time"], steps[-1]["vehicle_time"]
    flight = [r for r in ticks if first <= r["t"] <= last]
    modes = {v["mode"] for r in flight for v in r["vehicles"]}
    assert modes == {"OFFBOARD"}, modes  # no failsafe, no LAND, no RTL while the plan was flown
    cfg = load_config(cfg_path)
    lowest = min(v["pos"][2] for r in flight for v in r["vehicles"])
    assert (
        lowest > cfg.tree_geometry().z0 - cfg.gcs.arrive_tolerance_m - 1.0
    )  # nobody sank towards the ground
    gaps = [b["vehicle_time"] - a["vehicle_time"] for a, b in itertools.pairwise(steps)]
    assert max(gaps) >= outage_s * SPEEDUP  # one step spanned the outage (vehicle seconds)
    assert run.min_separation() >= cfg.gcs.separation_m
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])
