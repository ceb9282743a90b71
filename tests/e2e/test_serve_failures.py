"""End to end, when things go wrong or another adapter flies: a vehicle killed mid-mission, SIGINT
mid-mission, and the same mission through the MAVSDK adapter.  Real processes on loopback."""

from __future__ import annotations

import itertools
import json
import signal
import socket
import time

import pytest
from pymavlink import mavutil
from serve_harness import DEMO, fleet, gcs_serve, min_separation, read_truth

from gcs.config import load_config

pytestmark = pytest.mark.e2e


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _attack(port: int) -> None:
    """20 garbage datagrams, then 5 HEARTBEATs from a new socket that claims to be sysid 1."""
    from pymavlink.dialects.v20 import common as dialect

    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(20):
            s.sendto(bytes([0xFD, 9, 0, 0, i]) + b"\xff" * 7, ("127.0.0.1", port))  # torn MAVLink 2 frames
        for _ in range(5):
            s.sendto(
                bytes(dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)), ("127.0.0.1", port)
            )
            time.sleep(0.01)  # pacing of the attacker's heartbeats, not a synchronisation


def test_vehicle_killed_mid_mission_is_detected_in_time_and_the_rest_carry_on(tmp_path):
    """Sysids 1-2 in one emulator process, sysid 3 in another that is SIGKILLed after the first step."""
    other = tmp_path / "other.toml"  # same world (config and seed), vehicle 3 starts 10 m further east
    other.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nspawn_x = 195.0\n"))
    steps = 5
    timeout = load_config(DEMO).gcs.link_timeout_s
    with gcs_serve(tmp_path, "--steps", str(steps)) as gcs:
        out = f"127.0.0.1:{gcs.port}"
        with fleet(
            "--count", "2", "--speedup", "10", "--out", out, "--truth-log", str(tmp_path / "truth.jsonl")
        ):
            with fleet(
                "--count", "1", "--sysid-start", "3", "--speedup", "10", "--out", out, config=other
            ) as victim:
                gcs.wait_for_record("step", 1, timeout=180)
                killed_at = time.time()
                victim.kill()
                lost = gcs.wait_for_record("link", timeout=90)
                code = gcs.wait(timeout=300)
    lost = [r for r in gcs.records("link") if r["event"] == "lost"]
    assert [r["sysid"] for r in lost] == [3]
    assert lost[0]["wall"] - killed_at <= timeout + 1.0  # detected within the configured timeout
    records = gcs.records("step")
    assert len(records) == steps  # the mission carried on to the end
    after = [r for r in records if r["wall"] > lost[0]["wall"]]
    assert after and all(r["sysids"] == [1, 2] for r in after)  # re-planned without the lost vehicle
    left = gcs.records("left")
    assert left and left[0]["sysid"] == 3
    assert (
        code == 3 and "sysid 3 lost" in gcs.stdout
    )  # not everyone is known to be down: non-zero, with the reason
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])  # 1 and 2 landed


def test_sigint_mid_mission_lands_everyone_and_exits_cleanly(tmp_path):
    """Also flies the other frame and the other step policy: global setpoints, a plan every period_s."""
    with gcs_serve(tmp_path, "--steps", "100", "--frame", "global", "--step-policy", "period") as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(tmp_path / "truth.jsonl"),
        ):
            gcs.wait_for_record("step", 1, timeout=180)
            _attack(gcs.port)  # garbage and a second device claiming sysid 1, mid-mission
            gcs.wait_for_record("step", 2, timeout=180)
            gcs.proc.send_signal(signal.SIGINT)
            code = gcs.wait(timeout=180)
    assert code == 0, gcs.stderr[-2000:]
    link = json.loads((tmp_path / "summary.json").read_text())["link"]
    assert link["dropped_bad"] >= 20 and link["dropped_hijack"] >= 5 and link["hijack_warnings"] >= 1
    assert "SYSID CONFLICT" in gcs.stderr
    assert "Traceback" not in gcs.stderr
    end = gcs.records("end")[-1]
    assert end["end_reason"] == "SIGINT" and end["summary"]["steps"] < 100
    period = load_config(DEMO).gcs.period_s
    instants = [r["vehicle_time"] for r in gcs.records("step")]
    assert all(b - a >= period - 0.5 for a, b in itertools.pairwise(instants))  # one plan per period
    conn = mavutil.mavlink_connection(str(tmp_path / "mission.tlog"))
    kinds = set()
    while (
        m := conn.recv_match(type=["SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"])
    ) is not None:
        kinds.add((m.get_type(), m.coordinate_frame))
    assert kinds == {("SET_POSITION_TARGET_GLOBAL_INT", 6)}  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT only
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])
    assert min_separation(ticks) >= load_config(DEMO).gcs.separation_m


def test_same_mission_through_the_mavsdk_adapter(tmp_path):
    mavsdk_port = free_udp_port()
    steps = 3
    with gcs_serve(
        tmp_path,
        "--steps",
        str(steps),
        "--adapter",
        "mavsdk",
        "--mavsdk-url",
        f"udpin://127.0.0.1:{mavsdk_port}",
    ) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--out",
            f"127.0.0.1:{mavsdk_port}",
            "--truth-log",
            str(tmp_path / "truth.jsonl"),
        ):
            code = gcs.wait(timeout=300)
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    assert gcs.records("vehicles")[0]["adapters"] == {"1": "mavsdk", "2": "mavsdk", "3": "mavsdk"}
    assert len(gcs.records("step")) == steps
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    modes = {v["mode"] for r in ticks for v in r["vehicles"]}
    assert "OFFBOARD" in modes  # MAVSDK's Offboard plugin flew the plan
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])
    assert min_separation(ticks) >= load_config(DEMO).gcs.separation_m
    # Setpoints went through MAVSDK's own socket, not ours: our tlog has the vehicles' echoes only.
    conn = mavutil.mavlink_connection(str(tmp_path / "mission.tlog"))
    ours = echoes = 0
    while (
        m := conn.recv_match(type=["SET_POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_LOCAL_NED"])
    ) is not None:
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            ours += 1
        else:
            echoes += 1
    assert ours == 0 and echoes > 0


def test_vehicle_silent_then_heard_again_rejoins_the_plan(tmp_path):
    """Sysid 3's emulator process is frozen (SIGSTOP) past the link timeout, then resumed (SIGCONT)."""
    other = tmp_path / "other.toml"
    other.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nspawn_x = 195.0\n"))
    retake = (
        tmp_path / "retake.toml"
    )  # its failsafe held it meanwhile: taking it back is the operator's choice
    retake.write_text(DEMO.read_text().replace("[gcs]\n", "[gcs]\nretake_control = true\n"))
    with gcs_serve(tmp_path, "--steps", "200", config=retake) as gcs:
        out = f"127.0.0.1:{gcs.port}"
        with fleet(
            "--count", "2", "--speedup", "10", "--out", out, "--truth-log", str(tmp_path / "truth.jsonl")
        ):
            with fleet(
                "--count", "1", "--sysid-start", "3", "--speedup", "10", "--out", out, config=other
            ) as frozen:
                gcs.wait_for_record("step", 1, timeout=180)
                frozen.proc.send_signal(signal.SIGSTOP)
                gcs.wait_for_record("left", timeout=90)
                n = len(gcs.records("step"))
                gcs.wait_for_record("step", n + 1, timeout=90)  # the mission goes on without it
                frozen.proc.send_signal(signal.SIGCONT)
                gcs.wait_for_record("rejoined", timeout=90)
                n = len(gcs.records("step"))
                gcs.wait_for_record("step", n + 2, timeout=180)
                gcs.proc.send_signal(signal.SIGINT)
                code = gcs.wait(timeout=240)
    events = [(r["event"], r["sysid"]) for r in gcs.records("link")]
    assert ("lost", 3) in events and ("found", 3) in events
    steps = gcs.records("step")
    left_at = gcs.records("left")[0]["wall"]
    back_at = gcs.records("rejoined")[0]["wall"]
    assert any(r["sysids"] == [1, 2] for r in steps if left_at < r["wall"] < back_at)
    history = [
        (r["kind"], r.get("event") or r.get("reason"), r.get("sysid"), r.get("sysids"))
        for r in gcs.records()
        if r["kind"] in ("link", "left", "rejoined", "step")
    ]
    assert steps[-1]["sysids"] == [1, 2, 3], history  # planned with it again
    assert code == 0, gcs.stdout + gcs.stderr[-2000:]  # and everyone, sysid 3 included, landed


def test_failed_preflight_flies_nothing_and_says_why(tmp_path):
    low = tmp_path / "low.toml"  # the emulator boots with 10 % charge; the GCS wants 20 %
    low.write_text(DEMO.read_text().replace("[emulator]\n", "[emulator]\nbattery_initial = 0.1\n"))
    with gcs_serve(tmp_path, config=low) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(tmp_path / "truth.jsonl"),
            config=low,
        ):
            code = gcs.wait(timeout=180)
    assert code == 5, gcs.stdout
    assert "battery 10% < 25% (the larger of [gcs] min_battery = 0.2 and battery_reserve = 0.25" in gcs.stdout
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    assert not any(v["armed"] for r in ticks for v in r["vehicles"])


def test_a_vehicle_without_a_believable_battery_is_refused_under_battery_unknown_refuse(tmp_path):
    strict = tmp_path / "strict.toml"  # sysid 2 has no battery monitor; the GCS will not estimate one
    strict.write_text(DEMO.read_text().replace("[gcs]\n", '[gcs]\nbattery_unknown = "refuse"\n', 1))
    with gcs_serve(tmp_path, config=strict) as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--battery-fault",
            "2:none",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(tmp_path / "truth.jsonl"),
            config=strict,
        ):
            code = gcs.wait(timeout=180)
    assert code == 5, gcs.stdout
    assert 'sysid 2: no believable battery report (None) and [gcs] battery_unknown = "refuse"' in gcs.stdout
    assert "sysid 1: no believable" not in gcs.stdout and "sysid 3: no believable" not in gcs.stdout
    _, ticks = read_truth(tmp_path / "truth.jsonl")
    assert not any(v["armed"] for r in ticks for v in r["vehicles"])
