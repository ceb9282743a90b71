"""A real fleet process, a real pymavlink client over loopback UDP: heartbeats, arm, takeoff, OFFBOARD.

Everything is simulated 10x faster than the wall clock (--speedup 10), so a flight of ~10
simulated seconds takes about one wall second when the machine keeps up (under load the emulator's
time dilates, so every wait below is a condition with a deadline of many times the nominal time).
The offboard-loss failsafe is not what these tests are about, and a client streaming every 50 ms
of wall time can be descheduled for longer than COM_OF_LOSS_T / 10 on a busy machine, so the config
sets it to 60 simulated seconds (6 wall seconds); tests/e2e/test_emulator_failsafes.py tests the failsafe.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from emulator_harness import AGILE, emulator_config, flying

from sim_vehicles.testing import MavClient, spawn_fleet

pytestmark = pytest.mark.e2e

SPEEDUP = 10.0
ORIGIN_ALT = 488.0
# offboard_loss_timeout (COM_OF_LOSS_T) must not fire here: see above
EMULATOR = {**AGILE, "offboard_loss_timeout": 60.0, "land_speed": 3.0}
TARGETS = {"count": 5, "speed": 2.0}
# MAV_CMD / MAV_RESULT / PX4 modes used below
ARM, TAKEOFF, DO_SET_MODE = 400, 22, 176
ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3
OFFBOARD_MAIN, AUTO_MAIN, LOITER_SUB = 6, 4, 3
STREAMED = (
    "SYS_STATUS",
    "BATTERY_STATUS",
    "GPS_RAW_INT",
    "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED",
    "ATTITUDE",
)
STREAMED += ("EXTENDED_SYS_STATE", "HOME_POSITION", "VFR_HUD", "SYSTEM_TIME")
IGNORE_VEL_ACC_YAW = 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048


def main_mode(hb) -> int:
    return (hb.custom_mode >> 16) & 0xFF


def sub_mode(hb) -> int:
    return (hb.custom_mode >> 24) & 0xFF


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    client = MavClient()
    with flying(tmp, client, emulator_config(tmp, EMULATOR, TARGETS), SPEEDUP, 2, first_sysid=7) as proc:
        yield proc, client
    client.close()


WAIT = 30.0  # wall seconds for anything that takes a few simulated seconds (x10 speedup: 10-100x margin)


def stream_setpoints(
    client: MavClient, sysid: int, make, until, what: str, timeout: float = 60.0, period: float = 0.05
):
    """Send ``make()`` every ``period`` wall seconds until ``until()`` returns something truthy."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        client.send(sysid, make())
        client.pump(period)
        result = until()
        if result:
            return result
    hb = client.last("HEARTBEAT", sysid)
    mode = None if hb is None else (main_mode(hb), sub_mode(hb))
    raise TimeoutError(f"{what}: not reached within {timeout:.0f} s of streaming setpoints (mode {mode})")


def test_every_vehicle_is_a_distinct_px4_quadrotor(fleet):
    proc, client = fleet
    assert set(proc.ports) == {7, 8}
    assert len(set(proc.ports.values())) == 2, "each vehicle has its own socket"
    for sysid in (7, 8):
        hb = client.latest("HEARTBEAT", sysid)
        assert (hb.type, hb.autopilot, hb.get_srcComponent()) == (2, 12, 1)  # QUADROTOR, PX4, autopilot
        assert hb.base_mode & 1, "custom mode enabled"
        assert client.raw_first_byte[sysid] == 0xFD, "MAVLink 2 on the wire"
        assert client.addr[sysid][1] == proc.ports[sysid]
        for mtype in STREAMED:
            client.latest(mtype, sysid)


def test_simulated_time_runs_at_the_speedup(fleet):
    _, client = fleet
    first = client.latest("GLOBAL_POSITION_INT", 7)
    t0 = time.monotonic()
    client.pump(1.0)  # a measurement window, not a synchronisation
    last = client.latest("GLOBAL_POSITION_INT", 7)
    wall = time.monotonic() - t0
    ratio = (last.time_boot_ms - first.time_boot_ms) / 1000.0 / wall
    # never faster than asked; slower only as far as the machine makes time dilate (a stall is not skipped)
    assert 0.05 * SPEEDUP < ratio < 1.2 * SPEEDUP, ratio


def test_commands_for_another_system_are_ignored(fleet):
    _, client = fleet
    mark = client.mark()
    # an ARM addressed to sysid 8, sent to vehicle 7's socket (as MAVSDK does on a shared port)
    client.send(7, client.mav.command_long_encode(8, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
    # a barrier: vehicle 7 answers this one after it has handled (and dropped) the one before
    assert client.command(7, 31000, 1, 2, 3, timeout=WAIT) == UNSUPPORTED
    assert not [
        m
        for n, m in client.inbox
        if n > mark and m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == 7 and m.command == ARM
    ], "vehicle 7 must not answer a command for vehicle 8"
    assert not client.latest("HEARTBEAT", 7).base_mode & 128, "still disarmed"


def test_arm_takeoff_offboard_and_arrive(fleet):
    _, client = fleet
    sysid = 7
    home = client.latest("HOME_POSITION", sysid)
    # OFFBOARD needs a setpoint stream first, as on PX4
    assert client.command(sysid, DO_SET_MODE, 1, OFFBOARD_MAIN, 0) == DENIED
    assert client.command(sysid, ARM, 1) == ACCEPTED
    assert client.latest("HEARTBEAT", sysid).base_mode & 128
    assert (
        client.command(sysid, TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, home.altitude / 1000 + 20)
        == ACCEPTED
    )
    client.wait("GLOBAL_POSITION_INT", sysid, pred=lambda m: m.relative_alt > 19_500, timeout=WAIT)
    hb = client.wait("HEARTBEAT", sysid, pred=lambda m: sub_mode(m) == LOITER_SUB, timeout=WAIT)
    assert main_mode(hb) == AUTO_MAIN, "takeoff ends in HOLD"

    start = client.latest("LOCAL_POSITION_NED", sysid)
    goal = (start.x + 30.0, start.y + 40.0, -25.0)  # north, east, down

    def setpoint():
        return client.mav.set_position_target_local_ned_encode(
            0, sysid, 1, 1, IGNORE_VEL_ACC_YAW, *goal, 0, 0, 0, 0, 0, 0, 0, 0
        )

    mark = client.mark()
    stream_setpoints(client, sysid, setpoint, lambda: client.received > mark + 5, "a stream arriving")
    client.send(sysid, setpoint())
    assert client.command(sysid, DO_SET_MODE, 1, OFFBOARD_MAIN, 0) == ACCEPTED

    def arrived():
        m = client.latest("LOCAL_POSITION_NED", sysid)
        return m if math.dist((m.x, m.y, m.z), goal) < 1.0 and math.hypot(m.vx, m.vy, m.vz) < 0.3 else None

    stream_setpoints(client, sysid, setpoint, arrived, "at the goal, stopped")  # it arrives and stops there
    hb = client.latest("HEARTBEAT", sysid)
    assert main_mode(hb) == OFFBOARD_MAIN
    echo = client.wait("POSITION_TARGET_LOCAL_NED", sysid, timeout=WAIT)
    assert (echo.x, echo.y, echo.z) == pytest.approx(goal, abs=1e-3)
    assert echo.type_mask == IGNORE_VEL_ACC_YAW
    # the other vehicle never moved
    other = client.latest("GLOBAL_POSITION_INT", 8)
    assert other.relative_alt < 100 and not client.latest("HEARTBEAT", 8).base_mode & 128


def test_global_setpoint_relative_alt(fleet):
    _, client = fleet
    sysid = 7
    here = client.latest("GLOBAL_POSITION_INT", sysid)
    lat, lon = here.lat + 2000, here.lon - 3000  # ~22 m north, ~23 m west
    mask = IGNORE_VEL_ACC_YAW

    def setpoint():
        return client.mav.set_position_target_global_int_encode(
            0, sysid, 1, 6, mask, lat, lon, 30.0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def arrived():
        m = client.latest("GLOBAL_POSITION_INT", sysid)
        ok = abs(m.lat - lat) < 100 and abs(m.lon - lon) < 150 and abs(m.relative_alt - 30_000) < 500
        return m if ok else None

    stream_setpoints(client, sysid, setpoint, arrived, "at the global setpoint")
    echo = client.wait("POSITION_TARGET_GLOBAL_INT", sysid, timeout=WAIT)
    assert (echo.lat_int, echo.lon_int, echo.coordinate_frame) == (lat, lon, 6)
    assert echo.alt == pytest.approx(30.0)


def test_command_int_velocity_yaw_setpoints_and_land(fleet):
    """Vehicle 8: COMMAND_INT takeoff and reposition, a velocity + yaw setpoint, DO_SET_MODE LAND."""
    _, client = fleet
    sysid = 8
    assert client.command(sysid, ARM, 1) == ACCEPTED
    here = client.latest("GLOBAL_POSITION_INT", sysid)
    mark = client.mark()
    # MAV_CMD_NAV_TAKEOFF as COMMAND_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: z is above home
    client.send(
        sysid, client.mav.command_int_encode(sysid, 1, 6, TAKEOFF, 0, 0, 0, 0, 0, math.nan, 0, 0, 15.0)
    )
    assert (
        client.wait("COMMAND_ACK", sysid, pred=lambda m: m.command == TAKEOFF, after=mark).result == ACCEPTED
    )
    client.wait("GLOBAL_POSITION_INT", sysid, pred=lambda m: m.relative_alt > 14_500, timeout=WAIT)
    client.wait("HEARTBEAT", sysid, pred=lambda m: sub_mode(m) == LOITER_SUB, timeout=WAIT)
    # MAV_CMD_DO_REPOSITION (192) as COMMAND_INT: fly there and hold, as PX4 does
    lat, lon = here.lat + 1500, here.lon
    mark = client.mark()
    client.send(
        sysid, client.mav.command_int_encode(sysid, 1, 6, 192, 0, 0, -1, 0, 0, math.nan, lat, lon, 20.0)
    )
    assert client.wait("COMMAND_ACK", sysid, pred=lambda m: m.command == 192, after=mark).result == ACCEPTED
    client.wait(
        "GLOBAL_POSITION_INT", sysid, timeout=WAIT,
        pred=lambda m: abs(m.lat - lat) < 50 and abs(m.relative_alt - 20_000) < 300,
    )  # fmt: skip
    # velocity north at 4 m/s with the nose east (yaw 90 deg): only vx, vy, vz and yaw are used
    mask = 1 | 2 | 4 | 64 | 128 | 256 | 2048

    def setpoint():
        return client.mav.set_position_target_local_ned_encode(
            0, sysid, 1, 1, mask, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, math.pi / 2, 0
        )

    mark = client.mark()
    stream_setpoints(client, sysid, setpoint, lambda: client.received > mark + 5, "a stream arriving")
    assert client.command(sysid, DO_SET_MODE, 1, OFFBOARD_MAIN, 0) == ACCEPTED

    def cruising():
        p, a = client.latest("LOCAL_POSITION_NED", sysid), client.latest("ATTITUDE", sysid)
        return (
            abs(p.vx - 4.0) < 0.05
            and abs(p.vy) < 0.05
            and abs(p.vz) < 0.05
            and abs(a.yaw - math.pi / 2) < 0.01
        )

    stream_setpoints(client, sysid, setpoint, cruising, "cruising north at 4 m/s, nose east")
    # LAND by DO_SET_MODE (AUTO.LAND): down to the ground, then disarmed (COM_DISARM_LAND)
    mark = client.mark()
    assert client.command(sysid, DO_SET_MODE, 1, AUTO_MAIN, 6) == ACCEPTED
    client.wait(
        "EXTENDED_SYS_STATE", sysid, pred=lambda m: m.landed_state == 4, after=mark, timeout=WAIT
    )  # landing
    client.wait("HEARTBEAT", sysid, pred=lambda m: not m.base_mode & 128, after=mark, timeout=WAIT)
    assert client.latest("GLOBAL_POSITION_INT", sysid).relative_alt < 100


def test_unknown_command_is_unsupported(fleet):
    _, client = fleet
    assert client.command(7, 31000, 1, 2, 3) == UNSUPPORTED  # MAV_CMD_USER_1


def test_fleet_stops_cleanly_on_sigint(tmp_path: Path):
    client = MavClient()
    with spawn_fleet("--out", client.out, "--speedup", "5", tmp=tmp_path, count=1) as proc:
        client.wait_heartbeats({1})
        code = proc.stop()
    client.close()
    assert code == 0
    assert "Traceback" not in proc.stderr
    assert proc.stats()["vehicles"]["1"]["tx_messages"] > 0
