"""``sim_vehicles camera`` as a process, fed by a scripted vehicle over UDP, read by a socket standing for the GCS.

What it must do beside any autopilot: detections of the vehicles it serves, as TARGET_RELATIVE from
MAV_COMP_ID_CAMERA under the vehicle's sysid (offsets from the position it used), with a HEARTBEAT of its
own; the world on the vehicle's clock (a silent vehicle makes no detections); bad input -- a sysid it does
not serve, a position outside the earth -- dropped and counted; Ctrl-C: exit 0, counters said, truth log
complete.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest
from procs import read_until, stop_process
from pymavlink.dialects.v20 import common as dialect
from serve_harness import ENV
from waiting import observe_quiet_for, wait_until

from vehicles.geodesy import Origin, local_to_global
from vehicles.mavlink import dialect as project_dialect

pytestmark = pytest.mark.e2e

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


class ScriptedVehicle:
    """An autopilot that only streams HEARTBEAT and GLOBAL_POSITION_INT, from one UDP socket."""

    def __init__(self, to: tuple[str, int]) -> None:
        self.sock, self.to = udp_socket(), to
        self.mav = {s: dialect.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 9)}
        self.boot0 = time.monotonic()

    def send(self, sysid: int, msg) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav[sysid])), self.to)

    def beat(self, sysid: int = 1, lat: float | None = None) -> None:
        boot = int((time.monotonic() - self.boot0) * 1000) + 1000
        self.send(
            sysid, dialect.MAVLink_heartbeat_message(2, 3, 128 | 1, 4, 4, 3)
        )  # ArduCopter, armed, GUIDED
        la, lo, al = local_to_global(ORIGIN, 180.0, 180.0, 104.0)  # over the field's centre at the root
        self.send(
            sysid,
            dialect.MAVLink_global_position_int_message(
                boot,
                int((lat if lat is not None else float(la)) * 1e7),
                int(float(lo) * 1e7),
                int(float(al) * 1000),
                104000,
                0,
                0,
                0,
                0,
            ),
        )


def test_the_camera_sees_for_the_vehicles_it_serves_and_refuses_the_rest(tmp_path):
    gcs = udp_socket()
    truth = tmp_path / "truth.jsonl"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        listen = probe.getsockname()[1]
    cmd = [
        sys.executable,
        "-m",
        "sim_vehicles.cli",
        "camera",
        "--udp",
        f"127.0.0.1:{listen}",
        "--sysids",
        "1",
        "--out",
        f"127.0.0.1:{gcs.getsockname()[1]}",
        "--truth-log",
        str(truth),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    lines: list[str] = []
    got: list = []
    parser = project_dialect.load().MAVLink(None)

    def pump() -> None:
        try:
            while True:
                data, _ = gcs.recvfrom(65536)
                got.extend(parser.parse_buffer(data) or [])
        except (TimeoutError, BlockingIOError):
            pass

    vehicle = ScriptedVehicle(("127.0.0.1", listen))
    try:
        read_until(proc, "camera: ready", "the camera to start", lines, timeout=60)

        def detections() -> list:
            vehicle.beat(1)
            vehicle.beat(9)  # not served: dropped and counted
            vehicle.beat(1, lat=95.0)  # no position on earth: dropped and counted
            pump()
            return [m for m in got if m.get_type() == "TARGET_RELATIVE"]

        wait_until(
            lambda: len(detections()) >= 8, "eight detections from sysid 1's camera", timeout=60, poll=0.1
        )
        dets = [m for m in got if m.get_type() == "TARGET_RELATIVE"]
        assert {(m.get_srcSystem(), m.get_srcComponent()) for m in dets} == {(1, 100)}
        assert all(m.frame == 2 for m in dets)  # LOCAL_OFFSET_NED: from the position the frame was taken at
        assert all(abs(m.x) <= 180.5 and abs(m.y) <= 180.5 for m in dets)  # within the root's footprint
        beats = [m for m in got if m.get_type() == "HEARTBEAT"]
        assert beats and all(m.type == 30 and m.autopilot == 8 and m.get_srcComponent() == 100 for m in beats)
        assert {m.get_srcSystem() for m in got} == {1}  # nothing for sysid 9
        # the vehicle falls silent: once its last position is older than STALE_S, no more detections
        observe_quiet_for(1.5, "the stale position to age past STALE_S", lambda: pump() and False)
        stale_from = len([m for m in got if m.get_type() == "TARGET_RELATIVE"])
        observe_quiet_for(
            2.0,
            "a detection from a stale position",
            lambda: pump() or len([m for m in got if m.get_type() == "TARGET_RELATIVE"]) > stale_from,
        )
    finally:
        stop_process(proc, 15, signal.SIGINT)
        vehicle.sock.close()
        gcs.close()
    rest = proc.stdout.read()
    assert proc.returncode == 0, "".join(lines) + rest
    report = json.loads(rest.split("camera: stopped: ", 1)[1].splitlines()[0])
    assert report["dropped_unknown_sysid"] >= 1 and report["dropped_bad_position"] >= 1, report
    assert report["detections_sent"] >= 8 and report["per_sysid"] == {"1": report["detections_sent"]}
    records = [json.loads(x) for x in truth.read_text().splitlines()]  # every line whole: the log was closed
    assert records[0]["header"]["sysids"] == [1] and records[-1]["tick"] == report["ticks"]
