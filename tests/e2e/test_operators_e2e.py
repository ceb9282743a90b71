"""End to end, the operators' view: ``gcs serve --mqtt --http`` flying ``sim_vehicles spawn`` on loopback.

A real broker (Mosquitto, amqtt where it is missing) on a free port, real processes, a real MQTT
client (:class:`tests.mqtt_probe.Probe`) and headless Chromium.  Two missions:

* *commanded* (module fixture): the messages arrive and validate; the live map loads and shows the
  vehicles moving; set_alpha, malformed commands, pause/resume and land, each answered and each
  checked against the mission log; then ``gcs replay`` draws the recorded mission;
* *broker restart*: the broker goes away mid-mission and comes back; the flight never notices,
  the bridge reconnects, re-publishes the retained state and takes commands again (rtl ends it).
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cdp import Browser, chromium_path
from mqtt_broker import Broker
from mqtt_probe import Probe
from PIL import Image
from procs import read_until
from serve_harness import ENV, fleet, gcs_serve, read_truth
from waiting import until, wait_until

from gcs.bridges.messages import Layout, Metrics, Plan, Status, Tracks, VehicleReport

pytestmark = pytest.mark.browser

SPEEDUP = "10"
PREFIX = "e2e"
MAP = re.compile(r"live map on (http://[\d.]+:\d+/)")
DEPTH_RGB = {1: (0x6A, 0x3D, 0x9A), 2: (0x1F, 0x78, 0xB4), 3: (0x33, 0xA0, 0x2C), 4: (0xFF, 0x7F, 0x00)}


def gcs_prints(gcs, pattern: re.Pattern, timeout: float = 60.0) -> re.Match:
    """Read the GCS's stdout (after the harness saw 'listening') until ``pattern`` appears."""
    lines: list[str] = []
    try:
        return read_until(gcs.proc, pattern, f"gcs serve to print {pattern.pattern!r}", lines, timeout)
    finally:
        gcs.stdout += "".join(lines)


def steps_recorded(gcs) -> int:
    return len(gcs.records("step"))


def colour_pixels(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> int:
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    return int((np.abs(pixels - np.array(rgb, dtype=np.int16)) <= tol).all(axis=-1).sum())


async def look_at_the_map(browser: Browser, url: str, shot: Path) -> dict:
    """Open the page, read the vehicles twice (until one moved), take a screenshot."""
    js_positions = "Object.values(liveMapState.vehicles).map(v => [v.sysid, v.x, v.y])"
    async with browser:
        await browser.goto(url)
        await browser.wait_for("document.querySelectorAll('#vehicles tbody tr').length === 3", timeout=60)
        await browser.wait_for("liveMapState.layout !== null && liveMapState.tracks.length > 0", timeout=60)
        before = await browser.evaluate(js_positions)

        async def a_vehicle_moved() -> tuple[list, float] | None:
            after = await browser.evaluate(js_positions)
            moved = max(math.dist(a[1:], b[1:]) for a, b in zip(sorted(before), sorted(after)))
            return (after, moved) if moved > 5.0 else None

        after, moved = await until(
            a_vehicle_moved, "a vehicle to move more than 5 m on the page", 90, poll=0.5
        )
        depths = await browser.evaluate("Object.values(liveMapState.vehicles).map(v => v.depth)")
        summary = await browser.evaluate("document.getElementById('summary').textContent")
        png = (await browser.screenshot(shot)).read_bytes()
    return {
        "before": before,
        "after": after,
        "moved": moved,
        "depths": depths,
        "summary": summary,
        "png": png,
    }


@pytest.fixture(scope="module")
def commanded(tmp_path_factory):
    """One mission, commanded from start to end; every observation kept for the tests below."""
    d = tmp_path_factory.mktemp("commanded")
    obs: dict = {"dir": d}
    with contextlib.ExitStack() as stack:  # unwound in reverse: fleet, browser, gcs, probe, broker
        broker = Broker().start()
        stack.callback(broker.stop)
        probe = stack.enter_context(Probe(broker.port, PREFIX))
        gcs = stack.enter_context(
            gcs_serve(
                d,
                "--steps",
                "200",
                "--mqtt",
                f"mqtt://127.0.0.1:{broker.port}",
                "--mqtt-prefix",
                PREFIX,
                "--http",
                "127.0.0.1:0",
            )
        )
        url = gcs_prints(gcs, MAP).group(1)
        # Chromium starts before anything flies: its start-up takes both cores for a moment (the harness's
        # config also keeps the emulator's failsafes out of the way: serve_harness.TEST_TIMERS).
        browser = Browser()
        stack.callback(browser.stop)
        browser.wait_ready()
        stack.enter_context(
            fleet(
                "--count",
                "3",
                "--speedup",
                SPEEDUP,
                "--out",
                f"127.0.0.1:{gcs.port}",
                "--truth-log",
                str(d / "truth.jsonl"),
            )
        )
        probe.wait_for("metrics", Metrics, lambda m: m.step >= 1, timeout=240, what="of step 1")
        obs["map"] = asyncio.run(look_at_the_map(browser, url, d / "map.png"))

        # set_alpha: answered, and the next plan uses it
        mark = probe.mark()
        obs["alpha_result"] = probe.command("set_alpha", json.dumps({"alpha": 0.9, "request_id": "a1"}))
        obs["alpha_step"] = steps_recorded(gcs)
        obs["plan_after_alpha"] = probe.wait_for(
            "plan", Plan, lambda p: p.step > obs["alpha_step"], since=mark, timeout=90, what="after set_alpha"
        )

        # malformed or impossible commands: an error each, nothing changes
        obs["bad"] = [
            probe.command(v, p)
            for v, p in [
                ("set_alpha", json.dumps({"alpha": 7})),
                ("set_alpha", "{not json"),
                ("set_alpha", "{}"),
                ("explode", "{}"),
                ("land", json.dumps({"colour": "red"})),
                ("pause", "[1, 2]"),
                ("resume", ""),
            ]
        ]
        mark = probe.mark()
        obs["after_bad_step"] = steps_recorded(gcs)
        obs["plan_after_bad"] = probe.wait_for(
            "plan",
            Plan,
            lambda p: p.step > obs["after_bad_step"],
            since=mark,
            timeout=90,
            what="after the bad commands",
        )

        # pause: the steps stop, the vehicles hold in OFFBOARD without expiring streams
        obs["pause_result"] = probe.command("pause", json.dumps({"request_id": "p1"}))
        probe.wait_for("status", Status, lambda s: s.state == "paused", timeout=90, what="paused")
        paused_at = steps_recorded(gcs)
        mark = probe.mark()

        def held_a_while() -> bool:  # 8 states from each vehicle: >= 4 s of wall time at state_hz 2
            states = probe.models("vehicles/+/state", VehicleReport, since=mark)
            return all(sum(x.sysid == sysid for x in states) >= 8 for sysid in (1, 2, 3))

        wait_until(held_a_while, "eight vehicle states from each of the three while paused", timeout=120)
        obs["paused_steps"] = (paused_at, steps_recorded(gcs))
        obs["paused_states"] = probe.models("vehicles/+/state", VehicleReport, since=mark)
        obs["paused_metrics"] = probe.models("metrics", Metrics, since=mark)

        # resume: the steps go on
        obs["resume_result"] = probe.command("resume")
        mark = probe.mark()
        obs["resumed_metrics"] = probe.wait_for(
            "metrics", Metrics, lambda m: m.step >= paused_at, since=mark, timeout=90, what="after resume"
        )

        # land: ends the mission, everyone down, exit 0
        obs["land_result"] = probe.command("land", json.dumps({"request_id": "l1"}))
        obs["code"] = gcs.wait(timeout=300)
        obs["final_status"] = probe.wait_for(
            "status", Status, lambda s: s.state in ("done", "failed"), timeout=60, what="final"
        )
        obs["gcs"] = gcs
        obs["probe"] = probe
    return obs


def test_messages_arrive_and_validate_against_the_models(commanded):
    probe = commanded["probe"]
    (layout,) = probe.models("layout", Layout)[:1]
    assert (layout.length, layout.width, layout.eps) == (360.0, 360.0, 4)
    states = probe.models("vehicles/+/state", VehicleReport)
    assert {s.sysid for s in states} == {1, 2, 3}
    assert any(s.mode == "OFFBOARD" and s.armed and s.z > 50 for s in states)
    flying = [s for s in states if s.mode == "OFFBOARD"]
    # what the vehicle carries and how it is reached, as checked before take-off
    assert all(s.fence == "verified" and s.failsafe in ("ok", "fixed") for s in flying), flying[:1]
    assert all(len(s.routes) == 1 and s.routes[0].link.startswith("udp") and s.routes[0].best for s in flying)
    assert all(s.link_quality is not None and 0.0 <= s.link_quality <= 1.0 for s in flying)
    # each battery as the GCS believes it, and when it would send the vehicle home for it
    in_plan = [s for s in flying if s.relief == "plan"]
    assert in_plan and all(s.battery_source == "reported" and 0.0 < s.battery <= 1.0 for s in in_plan), (
        in_plan[:1]
    )
    # (none before the relief's first judgement of a vehicle, nor while its drain reads as nothing: an unknown
    # time home is published as unknown -- under two CPU hogs the first reports came before it)
    timed = [s for s in in_plan if s.return_in_s is not None]
    assert timed and all(s.return_in_s > 0 for s in timed), [s.return_in_s for s in in_plan]
    metrics = probe.models("metrics", Metrics)
    steps = [m.step for m in metrics]
    assert steps == sorted(steps) and len(steps) == len(commanded["gcs"].records("step"))
    assert all(0.0 <= m.g_t <= 1.0 and m.targets == 8 and m.mqtt_dropped == 0 for m in metrics)
    tracks = probe.models("targets", Tracks)
    assert len(tracks) == len(metrics) and all(len(t.targets) == 8 for t in tracks)
    plans = probe.models("plan", Plan)
    assert all({a.sysid for a in p.assignments} == {1, 2, 3} for p in plans)
    # the plan is what was flown next: plan of step t == nodes of step t + 1 in the mission log
    recs = {r["step"]: r for r in commanded["gcs"].records("step")}
    for p in plans:
        if p.step + 1 in recs:
            assert [a.node for a in p.assignments] == recs[p.step + 1]["nodes"]
    statuses = probe.models("status", Status)
    assert {"waiting", "takeoff", "flying", "paused", "landing", "done"} <= {s.state for s in statuses}


def test_live_map_loads_and_shows_the_vehicles_moving(commanded):
    seen = commanded["map"]
    assert seen["moved"] > 5.0, (seen["before"], seen["after"])
    assert "flying" in seen["summary"] and "tracked" in seen["summary"]
    png = seen["png"]
    # the footprints in their depth colours (alpha-blended on white) and the tracks in red
    present = {
        d: colour_pixels(png, rgb) + colour_pixels(png, tuple(int(c * 0.33 + 255 * 0.67) for c in rgb), 30)
        for d, rgb in DEPTH_RGB.items()
    }
    assert sum(present[d] > 500 for d in set(seen["depths"]) if d) >= 1, (seen["depths"], present)
    assert colour_pixels(png, (0xD6, 0x27, 0x28)) > 30, "tracks not drawn"


def test_set_alpha_is_answered_and_used_by_the_next_step(commanded):
    r = commanded["alpha_result"]
    assert r.ok and r.verb == "set_alpha" and r.request_id == "a1"
    assert commanded["plan_after_alpha"].alpha == 0.9
    steps = commanded["gcs"].records("step")
    assert steps[0]["alpha"] == 0.5 and steps[-1]["alpha"] == 0.9
    first = next(r for r in steps if r["alpha"] == 0.9)
    assert first["step"] <= commanded["alpha_step"] + 1  # the next step, or the one being observed


def test_malformed_commands_get_an_error_and_change_nothing(commanded):
    bad = commanded["bad"]
    assert [(r.verb, r.ok) for r in bad] == [
        ("set_alpha", False),
        ("set_alpha", False),
        ("set_alpha", False),
        ("explode", False),
        ("land", False),
        ("pause", False),
        ("resume", False),
    ]
    assert "less than or equal to 1" in bad[0].error and "malformed" in bad[1].error
    assert "alpha" in bad[2].error and "unknown command" in bad[3].error and "colour" in bad[4].error
    assert "JSON object" in bad[5].error and "not paused" in bad[6].error
    assert commanded["plan_after_bad"].alpha == 0.9  # alpha untouched, planning goes on, nobody landed
    ops = [r["verb"] for r in commanded["gcs"].records("operator")]
    assert ops == ["set_alpha", "pause", "resume", "land"]


def test_pause_holds_the_vehicles_with_live_streams_and_resume_goes_on(commanded):
    assert commanded["pause_result"].ok and commanded["resume_result"].ok
    before, after = commanded["paused_steps"]
    assert before == after  # no step while paused
    assert commanded["paused_metrics"] == []
    states = commanded["paused_states"]
    assert len(states) >= 3 * 4  # still reported, ~2 Hz each
    assert all(s.mode == "OFFBOARD" and s.armed and not s.landed for s in states)
    for sysid in (1, 2, 3):  # holding: each one stays where it was
        xyz = np.array([[s.x, s.y, s.z] for s in states if s.sysid == sysid])
        assert np.ptp(xyz, axis=0).max() < 3.0, (sysid, np.ptp(xyz, axis=0))
    gcs = commanded["gcs"]
    assert gcs.records("setpoint_expired") == []
    assert commanded["resumed_metrics"].step >= before


def test_land_ends_the_mission_with_everyone_down_and_exit_0(commanded):
    gcs = commanded["gcs"]
    assert commanded["land_result"].ok and commanded["land_result"].request_id == "l1"
    assert commanded["code"] == 0, gcs.stdout + gcs.stderr[-3000:]
    end = gcs.records("end")[-1]
    assert end["end_reason"] == "operator: land" and end["summary"]["setpoints_expired"] == 0
    assert end["summary"]["steps"] < 200
    assert commanded["final_status"].state == "done"
    _, ticks = read_truth(commanded["dir"] / "truth.jsonl")
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])
    assert "LAND" in {v["mode"] for r in ticks for v in r["vehicles"]}


def _replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", "replay", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
        check=False,
    )


def test_replay_draws_the_recorded_mission(commanded, tmp_path):
    d = commanded["dir"]
    out = _replay(
        str(d / "mission.jsonl"), "--out", str(tmp_path / "figs"), "--truth", str(d / "truth.jsonl")
    )
    assert out.returncode == 0, out.stderr
    for name in ("targets.png", "mavs.png", "g_t.png"):
        img = Image.open(tmp_path / "figs" / name)
        img.verify()
        img = Image.open(tmp_path / "figs" / name).convert("RGB")
        pixels = np.asarray(img)
        assert img.width >= 600 and img.height >= 400
        colours = {tuple(p) for p in pixels[::4, ::4].reshape(-1, 3)}
        assert len(colours) > 50, name  # lines in several colours, not a blank canvas
        assert (pixels.sum(axis=-1) < 600).mean() > 0.01, name  # a fair share of the canvas is drawn on
    # without the truth: the believed paths only
    out = _replay(str(d / "mission.jsonl"), "--out", str(tmp_path / "believed"))
    assert out.returncode == 0 and len(list((tmp_path / "believed").glob("*.png"))) == 3


def test_replay_refuses_bad_input_with_one_line_and_exit_2(commanded, tmp_path):
    d = commanded["dir"]
    for args in (
        [str(tmp_path / "missing.jsonl")],
        [str(d / "truth.jsonl")],
        [str(d / "mission.jsonl"), "--truth", str(d / "mission.jsonl")],
    ):
        out = _replay(*args, "--out", str(tmp_path / "x"))
        assert out.returncode == 2, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr, out.stderr


def test_broker_restart_mid_mission_loses_no_flight_control(tmp_path):
    broker = Broker().start()
    try:
        with (
            gcs_serve(
                tmp_path,
                "--steps",
                "200",
                "--mqtt",
                f"mqtt://127.0.0.1:{broker.port}",
                "--mqtt-prefix",
                PREFIX,
            ) as gcs,
            fleet(
                "--count",
                "3",
                "--speedup",
                SPEEDUP,
                "--out",
                f"127.0.0.1:{gcs.port}",
                "--truth-log",
                str(tmp_path / "truth.jsonl"),
            ),
        ):
            with Probe(broker.port, PREFIX) as probe:
                probe.wait_for("metrics", Metrics, lambda m: m.step >= 1, timeout=240, what="of step 1")
            broker.stop()  # no persistence: it forgets every retained message
            down_at = steps_recorded(gcs)
            gcs.wait_for_record("step", down_at + 2, timeout=180)  # planning goes on while the broker is away
            during = steps_recorded(gcs)
            broker.start()
            with Probe(broker.port, PREFIX) as probe:
                # the bridge reconnects by itself and restores the retained state on the new broker
                status = probe.wait_for("status", Status, timeout=90, what="after the restart")
                state = probe.wait_for(
                    "vehicles/+/state", VehicleReport, timeout=60, what="after the restart"
                )
                fresh = probe.wait_for(
                    "metrics", Metrics, lambda m: m.step > during, timeout=90, what="after the restart"
                )
                layout = probe.wait_for("layout", Layout, timeout=30, what="after the restart")
                rtl = probe.command("rtl", json.dumps({"request_id": "r1"}))  # commands work again
                code = gcs.wait(timeout=300)
    finally:
        broker.stop()
    assert during > down_at  # the mission went on planning while the broker was away
    assert status.state == "flying" and state.sysid in (1, 2, 3) and layout.eps == 4
    assert fresh.step > during
    assert rtl.ok and rtl.request_id == "r1"
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    end = gcs.records("end")[-1]
    assert end["end_reason"] == "operator: rtl" and end["summary"]["setpoints_expired"] == 0
    assert gcs.records("setpoint_expired") == []
    mqtt = json.loads((tmp_path / "summary.json").read_text())["bridges"]["mqtt"]
    assert mqtt["connects"] >= 2 and mqtt["dropped"] == 0
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    assert "RTL" in {v["mode"] for r in ticks for v in r["vehicles"]}
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])


@pytest.fixture(autouse=True, scope="module")
def _needs_chromium():
    assert chromium_path() is not None, "chromium is not installed: `make system-deps` installs it"
