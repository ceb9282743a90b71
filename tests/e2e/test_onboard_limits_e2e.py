"""Defence in depth, end to end: the GCS is killed mid-mission and the vehicles protect themselves.

Real processes on loopback: ``gcs serve`` uploads the fence and sets the failsafe policy of
config/demo.toml (on GCS loss: hold after the offboard timeout, land after ``gcs_loss_timeout_s``),
flies, and is killed with SIGKILL at step 2.  A rogue client, also an output of the fleet, then
tries to lead every vehicle out of the fence.  From the emulator's ground truth: every vehicle
holds, then lands by itself, ends on the ground disarmed, and none ever leaves the fence.
"""

from __future__ import annotations

import re
import signal
import time

import pytest
from serve_harness import DEMO, TruthTail, fleet, gcs_serve, read_truth
from waiting import wait_until

from gcs.config import load_config
from sim_vehicles.testing import MavClient, local_setpoint

pytestmark = pytest.mark.e2e

SPEEDUP = "10"
OFFBOARD = 6 << 16  # PX4 custom_mode main mode 6


def _wait_truth(path, cond, timeout, what):
    """Until the truth log's ticks satisfy ``cond``: the ticks (a line being written counts as not yet)."""

    world = TruthTail(path)

    def ticks_if():
        ticks = world.ticks()
        return ticks if ticks and cond(ticks) else None

    return wait_until(ticks_if, what, timeout, poll=0.2)


def test_killed_gcs_leaves_vehicles_that_hold_land_and_stay_in_the_fence(tmp_path):
    # The policy under test: hold when the setpoints stop, land 60 vehicle seconds (6 s here) after our last
    # heartbeat; the GCS sets it on the vehicles before take-off, whatever they booted with.
    text = DEMO.read_text()
    for key, value in (("gcs_loss_timeout_s", "60.0"), ("datalink_loss_timeout", "60")):
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.MULTILINE)
        assert n == 1, key
    config = tmp_path / "killed.toml"
    config.write_text(text)
    cfg = load_config(config)
    truth = tmp_path / "truth.jsonl"
    rogue = MavClient(sysid=200)
    try:
        with gcs_serve(tmp_path, "--steps", "20", config=config) as gcs:
            with fleet(
                "--count",
                "3",
                "--speedup",
                SPEEDUP,
                "--out",
                f"127.0.0.1:{gcs.port}",
                "--out",
                rogue.out,
                "--truth-log",
                str(truth),
                config=config,
            ):
                onboard = gcs.wait_for_record("onboard", count=3, timeout=120)
                assert all(r["fence"] == "verified" and not r["problems"] for r in onboard), onboard
                gcs.wait_for_record("step", count=2, timeout=180)
                gcs.proc.send_signal(signal.SIGKILL)
                gcs.proc.wait(10)
                rogue.wait_heartbeats({1, 2, 3}, timeout=20)
                # The rogue streams, for 3 wall seconds (30 vehicle s at --speedup 10), a point 30 m west of the
                # region (inside the emulator's own 50 m rectangle, outside the uploaded fence) and asks for
                # OFFBOARD, without a heartbeat of its own (which would keep the vehicles' datalink alive).
                end = time.monotonic() + 3.0
                while time.monotonic() < end:
                    for sysid in (1, 2, 3):
                        rogue.send(sysid, local_setpoint(rogue, sysid, 180.0, -30.0, -50.0))
                        rogue.send(sysid, rogue.mav.set_mode_encode(sysid, 1, OFFBOARD))
                    rogue.pump(0.1)
                ticks = _wait_truth(
                    truth,
                    lambda t: all(v["pos"][2] == 0.0 and not v["armed"] for v in t[-1]["vehicles"]),
                    120,
                    "every vehicle on the ground and disarmed",
                )
    finally:
        rogue.close()
    m = cfg.gcs.geofence_margin_m
    worst = max(
        max(
            -v["pos"][0] - m,
            v["pos"][0] - cfg.region.length - m,
            -v["pos"][1] - m,
            v["pos"][1] - cfg.region.width - m,
        )
        for r in ticks
        for v in r["vehicles"]
    )
    assert worst <= 0.5, f"a vehicle left the fence by {worst:.1f} m"
    for sysid in (1, 2, 3):
        modes = [next(v["mode"] for v in r["vehicles"] if v["sysid"] == sysid) for r in ticks]
        after = modes[max(i for i, mode in enumerate(modes) if mode == "OFFBOARD") :]
        seen = [mode for i, mode in enumerate(after) if i == 0 or after[i - 1] != mode]
        assert "LAND" in seen and seen.index("LAND") > 0, f"sysid {sysid}: modes after the kill {seen}"
        assert "HOLD" in seen[: seen.index("LAND")], f"sysid {sysid}: no hold before the landing: {seen}"


def test_differing_failsafe_parameters_are_refused_with_a_table_and_nothing_flies(tmp_path):
    text = DEMO.read_text().replace('on_mismatch = "fix"', 'on_mismatch = "refuse"')
    assert 'on_mismatch = "refuse"' in text
    config = tmp_path / "refuse.toml"
    config.write_text(text)
    truth = tmp_path / "truth.jsonl"
    with gcs_serve(tmp_path, "--steps", "2", config=config) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            SPEEDUP,
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(truth),
            config=config,
        ):
            code = gcs.wait(timeout=120)
    out = gcs.stdout + gcs.stderr
    assert code == 5, out[-3000:]
    # The emulator boots with NAV_DLL_ACT = 2 (RTL); the policy says land (3): one row per vehicle.
    assert out.count("NAV_DLL_ACT") >= 3 and "DIFFERS" in out and "GCS lost: land" in out, out[-3000:]
    _, ticks = read_truth(truth)
    assert not any(v["armed"] for r in ticks for v in r["vehicles"])


def test_an_ardupilot_that_would_ignore_our_heartbeat_is_reported(tmp_path):
    """ArduPilot's GCS failsafe counts only SYSID_MYGCS's heartbeats: a GCS of another sysid is refused, saying so."""
    text = (
        DEMO.read_text()
        .replace('on_mismatch = "fix"', 'on_mismatch = "refuse"')
        .replace("[gcs]\n", "[gcs]\nsysid = 250\n", 1)
    )
    assert "sysid = 250" in text
    config = tmp_path / "ardupilot.toml"
    config.write_text(text)
    with gcs_serve(tmp_path, "--steps", "2", config=config) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            SPEEDUP,
            "--autopilot",
            "ardupilot",
            "--out",
            f"127.0.0.1:{gcs.port}",
            config=config,
        ):
            code = gcs.wait(timeout=120)
    out = gcs.stdout + gcs.stderr
    assert code == 5, out[-3000:]
    assert out.count("SYSID_MYGCS") >= 3 and "the only sysid whose heartbeat counts" in out, out[-3000:]
    assert "FENCE_ENABLE" in out and "FS_GCS_ENABLE" in out  # ArduPilot's own names, not PX4's


def test_a_restarted_gcs_refuses_an_airborne_fleet_and_says_why(tmp_path):
    """Without --resume a GCS restarted mid-mission does not take a flying fleet: exit 5, why, and how to resume."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    with gcs_serve(first, "--steps", "20", "--udp", f"127.0.0.1:{port}") as gcs:
        with fleet("--count", "3", "--speedup", SPEEDUP, "--out", f"127.0.0.1:{port}"):
            # The journal's first state, not the step record: a kill between the two (load 7.9 once) leaves
            # nothing to resume, and the GCS then rightly names no log dir.
            gcs.wait_for_record("state", count=1, timeout=180)
            gcs.proc.send_signal(signal.SIGKILL)
            gcs.proc.wait(10)
            with gcs_serve(second, "--steps", "2", "--udp", f"127.0.0.1:{port}") as again:
                code = again.wait(timeout=120)
    out = again.stdout + again.stderr
    assert code == 5, out[-3000:]
    assert "already armed or in the air" in out and "not taken over" in out, out[-3000:]
    assert f"gcs serve --resume {first}`" in out, out[-3000:]  # the journal beside its own log dir
