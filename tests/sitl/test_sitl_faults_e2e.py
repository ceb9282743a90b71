"""ArduCopter SITL when the GCS dies: its own failsafe lands it inside the fence; a resumed GCS takes it back.

* kill -9 of ``gcs serve`` mid-mission, straight on TCP: nothing else speaks as the GCS, so after
  ArduCopter 4.0's fixed 5 s the failsafe the pre-flight set (FS_GCS_ENABLE 5, land) brings every vehicle
  down where it is -- inside the fence it carries -- and disarms it.  Watched by a client that sends no
  HEARTBEAT (sysid 254: its messages never count as the GCS's);
* kill -9 behind the forwarder (ArduPilot's own sim_vehicle.py layout, whose heartbeats keep the vehicles
  in GUIDED meanwhile), then ``gcs serve --resume``: the mission goes on from its journal, no second take-off.
* arming at real time (x1): refused with ArduPilot's own PreArm words while its EKF waits for the GPS, and
  the estimate of the vehicles' clock at 1.0 within 10 %.
"""

from __future__ import annotations

import signal
import socket
import time

import pytest
from sitl_flight import FORWARDER, TlogView, gcs_process
from sitl_harness import sitl, sitls
from waiting import wait_until

pytestmark = pytest.mark.sitl

FIELD, MARGIN = 360.0, 0.0  # the embedded default's region and geofence_margin_m


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Watcher:
    """A silent observer on a SITL's SERIAL0 (no HEARTBEAT): positions in the region frame, armed, mode."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil
        from sitl_flight import ORIGIN

        from gcs.fleet.frames import RegionFrame

        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=254, source_component=1)
        self.frame = RegionFrame(ORIGIN)
        self.track: list[tuple[float, float, float]] = []
        self.armed: bool | None = None
        self.mode: int | None = None

    def pump(self, seconds: float = 0.2) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and (m := self.conn.recv_match(blocking=True, timeout=0.05)) is not None:
            if m.get_type() == "GLOBAL_POSITION_INT" and m.lat and m.alt:
                self.track.append(self.frame.to_enu(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0))
            elif m.get_type() == "HEARTBEAT" and m.autopilot == 3:
                self.armed, self.mode = bool(m.base_mode & 128), int(m.custom_mode)

    def down(self) -> bool:
        self.pump()
        return self.armed is False and bool(self.track) and self.track[-1][2] < 1.0


def test_kill_9_mid_mission_the_autopilots_land_inside_their_fence(tmp_path):
    logs = tmp_path / "logs"
    with sitls(3, "4.0.7", speedup=5) as fleet:
        links = [a for s in fleet for a in ("--tcp", f"127.0.0.1:{s.port}")]
        with gcs_process(logs, links) as gcs:
            gcs.wait_for_record("step", timeout=300)
            gcs.proc.send_signal(signal.SIGKILL)
            gcs.proc.wait(10)
        watchers = [Watcher(s.port) for s in fleet]
        try:
            wait_until(
                lambda: all(w.down() for w in watchers),
                "every vehicle down and disarmed by its own failsafe",
                timeout=240,
                poll=0.0,
            )
            for s, w in zip(fleet, watchers, strict=True):
                assert s.alive, s.crashed()
                assert w.mode == 9, f"sysid {s.sysid}: mode {w.mode}, not LAND (FS_GCS_ENABLE 5)"
                outside = [
                    p
                    for p in w.track
                    if not (-MARGIN <= p[0] <= FIELD + MARGIN and -MARGIN <= p[1] <= FIELD + MARGIN)
                ]
                assert not outside, f"sysid {s.sysid} left its fence: {outside[:3]}"
        finally:
            for w in watchers:
                w.conn.close()


def test_kill_9_behind_the_forwarder_then_resume_finishes_the_mission(tmp_path):
    import subprocess
    import sys

    from procs import read_until, stop_process

    logs, port, steps = tmp_path / "logs", free_udp_port(), "3"
    with sitls(2, "4.0.7", speedup=5) as fleet:
        with gcs_process(logs, ["--udp", f"127.0.0.1:{port}"], "--vehicles", "2", "--steps", steps) as first:
            cmd = [
                sys.executable,
                str(FORWARDER),
                *(a for s in fleet for a in ("--tcp", f"127.0.0.1:{s.port}")),
                "--to",
                f"127.0.0.1:{port}",
            ]
            fwd = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            try:
                read_until(fwd, "forwarding", "the forwarder to connect", [], timeout=60)
                first.wait_for_record("state", timeout=300)
                first.proc.send_signal(signal.SIGKILL)
                first.proc.wait(10)
                killed = time.time()
                with gcs_process(logs, ["--udp", f"127.0.0.1:{port}"], "--resume", str(logs)) as again:
                    code = again.wait(400)
                assert code == 0, f"exit {code}\n{again.stdout[-2000:]}\n{again.stderr[-4000:]}"
            finally:
                stop_process(fwd, 5)
        for s in fleet:
            assert s.alive, s.crashed()
    view = TlogView.read(logs / "mission.tlog")
    takeoffs = [
        (t, m.target_system) for t, m in view.sent if m.get_type() == "COMMAND_LONG" and m.command == 22
    ]
    assert {s for _, s in takeoffs} == {1, 2} and all(t < killed for t, _ in takeoffs)  # no second take-off
    resumed = again.records("resumed")
    assert len(resumed) == 1 and resumed[0]["taken_back"] == [1, 2], resumed
    for s in (1, 2):
        assert view.armed_then_disarmed(s)
    assert view.non_finite_sent() == []


def test_at_real_time_arming_waits_for_the_ekf_with_its_own_words_and_the_clock_is_one(tmp_path):
    """x1: the GCS is up within a second of the SITL's boot, long before its EKF uses the GPS (~40 s): arming is
    refused with "PreArm: ..." and retried; with arm_timeout_s short of the EKF's readiness, the mission stops in
    pre-flight (exit 5) naming what the autopilot said, every vehicle still disarmed -- and the GCS's estimate of
    the vehicles' clock, from ArduPilot's own GLOBAL_POSITION_INT stamps, is 1.0 within 10 %."""
    config = tmp_path / "short.toml"
    from vehicles.core.config import LIVE_DEFAULT_CONFIG

    config.write_text(LIVE_DEFAULT_CONFIG.read_text().replace("[gcs]\n", "[gcs]\narm_timeout_s = 12.0\n", 1))
    logs = tmp_path / "logs"
    with sitl("4.0.7", 1, speedup=1) as vehicle:
        with gcs_process(
            logs, ["--tcp", f"127.0.0.1:{vehicle.port}"], "--vehicles", "1", "--config", str(config)
        ) as gcs:
            code = gcs.wait(180)
        assert vehicle.alive, vehicle.crashed()
    assert code == 5, f"exit {code}\n{gcs.stdout[-2000:]}\n{gcs.stderr[-3000:]}"
    out = gcs.stdout
    assert "not armed after 12 s" in out and "PreArm:" in out and "[gcs] arm_timeout_s" in out, out
    view = TlogView.read(logs / "mission.tlog")
    assert not any(a for _, a in view.armed[1][-3:])
    import json

    scale = json.loads((logs / "summary.json").read_text())["vehicle_clock"]["scale"]
    assert abs(scale - view.speed(1)) <= 0.1 * view.speed(1) and abs(scale - 1.0) < 0.1, (
        scale,
        view.speed(1),
    )
