"""Serial telemetry radios and several links per vehicle, end to end (real processes, real pseudo-terminals).

``sim_vehicles spawn --serial`` gives every vehicle a radio on a pseudo-terminal shaped like a
57600-baud SiK link (air rate in simulated time, bounded buffer, scheduled fades); ``gcs serve
--serial PATH:57600`` opens it as it would open ``/dev/ttyUSB0``.
"""

from __future__ import annotations

import json
import re
import signal
import socket

import pytest
from faults_harness import proxy
from serve_harness import fleet, gcs_serve, read_truth

pytestmark = pytest.mark.e2e

SPEEDUP = "5"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def radio_paths(f) -> list[str]:
    paths = re.findall(r"on serial (\S+) at", "".join(f.lines))
    assert len(paths) == 3, "".join(f.lines)
    return paths


def serial_args(paths: list[str]) -> list[str]:
    return [a for p in paths for a in ("--serial", f"{p}:57600")]


def test_udp_and_radio_per_vehicle_survive_a_radio_fade_without_a_link_loss(tmp_path):
    port = free_udp_port()
    truth = tmp_path / "truth.jsonl"
    # The radios fade for 6 wall seconds (30 vehicle seconds) once the mission has planned twice: mid-mission.
    with fleet(
        "--count",
        "3",
        "--speedup",
        SPEEDUP,
        "--out",
        f"127.0.0.1:{port}",
        "--serial",
        "--serial-fade-on-signal",
        "6",
        "--truth-log",
        str(truth),
    ) as f:
        with gcs_serve(
            tmp_path, "--steps", "10", "--udp", f"127.0.0.1:{port}", *serial_args(radio_paths(f))
        ) as gcs:
            gcs.wait_for_record("step", count=2, timeout=240)
            f.proc.send_signal(signal.SIGUSR1)
            code = gcs.wait(timeout=300)
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    lost = [r for r in gcs.records("link") if r.get("event") == "lost"]
    assert lost == [], lost
    routes = gcs.records("route")
    for sysid in (1, 2, 3):
        events = [r["event"] for r in routes if r["sysid"] == sysid and r["link"].startswith("serial")]
        assert "silent" in events and events[-1] == "heard", (sysid, routes)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["link"]["duplicates_dropped"] > 1000  # both links carried the same frames
    assert all(len(summary["routes"][str(s)]) == 2 for s in (1, 2, 3)), summary["routes"]
    _, ticks = read_truth(truth)
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])


def test_udp_and_radio_per_vehicle_survive_losing_the_udp_link_without_a_link_loss(tmp_path):
    gcs_port = free_udp_port()
    truth = tmp_path / "truth.jsonl"
    with proxy(gcs_port, "--outage-on-signal", "6") as net:  # the UDP link: the proxy cuts it on SIGUSR1
        with fleet(
            "--count",
            "3",
            "--speedup",
            SPEEDUP,
            "--out",
            f"127.0.0.1:{net.port}",
            "--serial",
            "--truth-log",
            str(truth),
        ) as f:
            with gcs_serve(
                tmp_path, "--steps", "8", "--udp", f"127.0.0.1:{gcs_port}", *serial_args(radio_paths(f))
            ) as gcs:
                gcs.wait_for_record("step", count=2, timeout=240)
                net.outage()  # 6 wall seconds without UDP, three times the link timeout
                code = gcs.wait(timeout=300)
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    assert [r for r in gcs.records("link") if r.get("event") == "lost"] == []
    routes = gcs.records("route")
    for sysid in (1, 2, 3):
        events = [r["event"] for r in routes if r["sysid"] == sysid and r["link"].startswith("udp")]
        assert "silent" in events and events[-1] == "heard", (sysid, routes)
    _, ticks = read_truth(truth)
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in ticks[-1]["vehicles"])
    for sysid in (
        1,
        2,
        3,
    ):  # the setpoints kept coming over the radio: offboard from the start to the landing
        modes = [next(v["mode"] for v in r["vehicles"] if v["sysid"] == sysid) for r in ticks]
        flown = modes[modes.index("OFFBOARD") : modes.index("LAND")]
        assert set(flown) == {"OFFBOARD"}, (sysid, sorted(set(flown)))


def test_a_mission_over_one_57600_baud_radio_per_vehicle_completes(tmp_path):
    stats = tmp_path / "fleet-stats.json"
    with fleet("--count", "3", "--speedup", SPEEDUP, "--serial-only", "--stats", str(stats)) as f:
        with gcs_serve(tmp_path, "--steps", "4", *serial_args(radio_paths(f))) as gcs:
            code = gcs.wait(timeout=300)
        f.stop()
    assert code == 0, gcs.stdout + gcs.stderr[-3000:]
    s = json.loads(stats.read_text())
    sim_s = s["sim_time"]
    for sysid, r in s["radios"].items():
        down, up = r["tx_bytes"] / sim_s, r["rx_bytes"] / sim_s
        # 57600 baud, 8N1: 5760 bytes per (simulated) second each way; the mission must fit with room to spare.
        assert 0 < down < 0.6 * 5760 and 0 < up < 0.2 * 5760, (sysid, down, up)
        assert r["dropped_overflow"] <= 0.01 * r["tx_frames"], (sysid, r)
