"""``sim_vehicles spawn --autopilot ardupilot`` where real ArduCopter (SITL 4.0.7 and 3.5.7) differs from PX4.

Real processes on loopback, one rule per test, each on a vehicle of its own: streams only on request
(REQUEST_DATA_STREAM groups, SET_MESSAGE_INTERVAL; HOME_POSITION once when home is set, x, y, z = 0),
the abort on a NaN ArduCopter 4.0 traps, mode replies, the wait for the GPS before arming, the
auto-disarm, HEARTBEAT.system_status from the land detector, and WPNAV_* speeds in cm/s.  Times of
vehicle events are read from GLOBAL_POSITION_INT.time_boot_ms (simulated), so the assertions hold at
any speed-up.
"""

from __future__ import annotations

import math

import pytest
from emulator_harness import AGILE, emulator_config, flying
from waiting import observe_quiet_for

from sim_vehicles.testing import MavClient

pytestmark = pytest.mark.e2e

NAN = math.nan
SPEEDUP = 5.0
TAKEOFF, LAND, RTL, DO_SET_MODE = 22, 21, 20, 176
ARM_DISARM, GET_HOME, GET_INTERVAL, SET_INTERVAL, REQUEST_MESSAGE = 400, 410, 510, 511, 512
GUIDED, LOITER, RTL_MODE, LAND_MODE = 4, 5, 6, 9
ACCEPTED, UNSUPPORTED, FAILED = 0, 3, 4
STANDBY, ACTIVE, CRITICAL = 3, 4, 5
POSITION, EXTENDED_STATUS, EXTRA1, EXTRA3, ALL = 6, 2, 10, 12, 0
ARMED = 128
ON_GROUND, IN_AIR = 1, 2  # MAV_LANDED_STATE
POSITION_ONLY = 0x0FF8  # type_mask: velocity, acceleration, yaw and yaw rate ignored
FRAME_LOCAL_NED, FRAME_GLOBAL_RELATIVE_ALT_INT = 1, 6
BOOT_ONLY = {"HEARTBEAT", "STATUSTEXT"}


@pytest.fixture(scope="module")
def ardupilot(tmp_path_factory):
    """Six ArduCopters, each test on one of its own; heartbeats at 5 Hz to see state changes quickly."""
    tmp = tmp_path_factory.mktemp("ardupilot")
    client = MavClient()
    cfg = emulator_config(tmp, {**AGILE, "heartbeat_hz": 5.0})
    with flying(tmp, client, cfg, SPEEDUP, 6, "--autopilot", "ardupilot"):
        yield client
    client.close()


# ------------------------------------------------------------------ helpers
def ask(client: MavClient, sysid: int, stream: int, hz: int, start: int = 1) -> None:
    """REQUEST_DATA_STREAM (no answer), then a round trip so that the request has been handled."""
    client.send(sysid, client.mav.request_data_stream_encode(sysid, 1, stream, hz, start))
    assert client.command(sysid, GET_INTERVAL, 0) == ACCEPTED


def quiet(client: MavClient, sysid: int, seconds: float, what: str, bad) -> None:
    """A quiet window: no message of ``sysid`` received after now satisfies ``bad``."""
    mark = client.mark()

    def seen() -> bool:
        client.pump(0.0)
        return any(bad(m) for n, m in client.inbox if n > mark and m.get_srcSystem() == sysid)

    observe_quiet_for(seconds, what, seen)


def set_mode_message(client: MavClient, sysid: int, base: int, custom: int) -> int:
    """The SET_MODE message; ArduPilot's answer is a COMMAND_ACK for command 11."""
    mark = client.mark()
    client.send(sysid, client.mav.set_mode_encode(sysid, base, custom))
    ack = client.wait("COMMAND_ACK", sysid, pred=lambda m: m.command == 11, after=mark, timeout=10)
    return int(ack.result)


def param(client: MavClient, sysid: int, name: str, value: float | None = None) -> float:
    """PARAM_SET (when ``value`` is given) or PARAM_REQUEST_READ; the value the vehicle reports."""
    mark = client.mark()
    if value is None:
        client.send(sysid, client.mav.param_request_read_encode(sysid, 1, name.encode(), -1))
    else:
        client.send(sysid, client.mav.param_set_encode(sysid, 1, name.encode(), value, 9))
    return client.wait(
        "PARAM_VALUE", sysid, pred=lambda m: m.param_id == name, after=mark, timeout=10
    ).param_value


def boot_s(client: MavClient, sysid: int, after: int = 0) -> float:
    """The vehicle's clock (s) from the next GLOBAL_POSITION_INT after ``after``."""
    return client.wait("GLOBAL_POSITION_INT", sysid, after=after, timeout=10).time_boot_ms / 1000.0


def heartbeat(client: MavClient, sysid: int, pred, what: str, timeout: float = 30.0):
    """The next HEARTBEAT of ``sysid`` that satisfies ``pred``; the failure names ``what`` and the last one."""
    try:
        return client.wait("HEARTBEAT", sysid, pred=pred, after=client.mark(), timeout=timeout)
    except TimeoutError as exc:
        last = client.last("HEARTBEAT", sysid)
        raise AssertionError(
            f"sysid {sysid}: no HEARTBEAT with {what} within {timeout} s: last {last}"
        ) from exc


def positions(client: MavClient, sysid: int, after: int) -> list:
    """The GLOBAL_POSITION_INTs of ``sysid`` received after inbox entry ``after``."""
    return [
        m
        for n, m in client.inbox
        if n > after and m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == sysid
    ]


def guided_and_armed(client: MavClient, sysid: int) -> None:
    assert client.command(sysid, DO_SET_MODE, 1, GUIDED) == ACCEPTED
    assert client.command(sysid, ARM_DISARM, 1) == ACCEPTED
    heartbeat(client, sysid, lambda m: m.base_mode & ARMED, "armed")


def take_off(client: MavClient, sysid: int, altitude: float) -> None:
    """NAV_TAKEOFF reads only param 7 (m above home): NaN in the others it ignores (5 and 6 it must not see).

    Done when EXTENDED_SYS_STATE says IN_AIR: a target sent while it still says TAKEOFF is not flown."""
    assert client.command(sysid, SET_INTERVAL, 245, 50_000) == ACCEPTED
    mark = client.mark()
    assert client.command(sysid, TAKEOFF, NAN, NAN, 0, NAN, 0, 0, altitude) == ACCEPTED
    client.wait("EXTENDED_SYS_STATE", sysid, pred=lambda m: m.landed_state == IN_AIR, after=mark, timeout=60)


def command_at(client: MavClient, sysid: int, command: int, *params: float) -> tuple[int, int]:
    """COMMAND_LONG; its result and where its COMMAND_ACK is in the inbox."""
    client.command(sysid, command, *params)
    n, ack = next(
        (n, m)
        for n, m in reversed(client.inbox)
        if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == sysid and m.command == command
    )
    return int(ack.result), n


# ------------------------------------------------------------------ 1. streams on request
def test_nothing_streams_but_heartbeat_until_a_ground_station_asks(ardupilot):
    client, s = ardupilot, 1
    quiet(client, s, 1.5, "telemetry nobody asked for", lambda m: m.get_type() not in BOOT_ONLY)
    groups = {
        POSITION: {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"},
        EXTENDED_STATUS: {"SYS_STATUS", "GPS_RAW_INT"},
        EXTRA3: {"BATTERY_STATUS", "SYSTEM_TIME"},
        EXTRA1: {"ATTITUDE"},
    }
    asked: set[str] = set()
    for stream, types in groups.items():
        mark = client.mark()
        ask(client, s, stream, 10)
        asked |= types
        for t in types:
            client.wait(t, s, after=mark, timeout=10)
        quiet(
            client,
            s,
            0.5,
            f"more than stream {stream} asked for",
            lambda m: m.get_type() not in asked | BOOT_ONLY | {"COMMAND_ACK", "MESSAGE_INTERVAL"},  # noqa: B023
        )
    # every group: VFR_HUD (EXTRA2) too, but EXTENDED_SYS_STATE and HOME_POSITION are in none
    mark = client.mark()
    ask(client, s, ALL, 10)
    client.wait("VFR_HUD", s, after=mark, timeout=10)
    quiet(
        client,
        s,
        1.0,
        "a message of no stream group",
        lambda m: m.get_type() in ("EXTENDED_SYS_STATE", "HOME_POSITION"),
    )
    assert client.command(s, SET_INTERVAL, 245, 100_000) == ACCEPTED  # EXTENDED_SYS_STATE at 10 Hz, by itself
    assert client.wait("EXTENDED_SYS_STATE", s, after=client.mark(), timeout=10).landed_state == ON_GROUND
    # rate 0 stops one group; start_stop 0 all of them; what SET_MESSAGE_INTERVAL asked for goes on
    ask(client, s, POSITION, 0)
    quiet(
        client, s, 1.0, "positions after their group stopped", lambda m: m.get_type() == "GLOBAL_POSITION_INT"
    )
    client.wait("SYS_STATUS", s, after=client.mark(), timeout=10)
    ask(client, s, ALL, 10, start=0)
    quiet(
        client,
        s,
        1.0,
        "a group's message after all stopped",
        lambda m: m.get_type() in ("SYS_STATUS", "ATTITUDE"),
    )
    client.wait("EXTENDED_SYS_STATE", s, after=client.mark(), timeout=10)


def test_home_position_once_when_set_on_request_and_at_the_local_origin(ardupilot):
    client, s = ardupilot, 2
    assert client.seen.get((s, "HOME_POSITION")) == 1  # sent once, when home was set at boot; never streamed
    ask(client, s, POSITION, 10)
    here = client.wait("GLOBAL_POSITION_INT", s, after=client.mark(), timeout=10)
    local = client.wait("LOCAL_POSITION_NED", s, after=client.mark(), timeout=10)
    for how in ((GET_HOME,), (REQUEST_MESSAGE, 242)):
        mark = client.mark()
        assert client.command(s, *how) == ACCEPTED
        home = client.wait("HOME_POSITION", s, after=mark, timeout=10)
        assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)  # ArduPilot's local frame is its EKF origin: home
        assert (home.latitude, home.longitude, home.altitude) == (here.lat, here.lon, here.alt)
    assert max(abs(local.x), abs(local.y), abs(local.z)) < 0.01  # on the ground at home = the local origin
    assert client.seen[(s, "HOME_POSITION")] == 3


# ------------------------------------------------------------------ 3. modes
def test_refused_modes_are_unsupported_and_set_mode_is_answered_for_command_11(ardupilot):
    client, s = ardupilot, 3
    assert client.command(s, DO_SET_MODE, 1, 99) == UNSUPPORTED
    assert set_mode_message(client, s, 1, GUIDED) == ACCEPTED
    heartbeat(client, s, lambda m: m.custom_mode == GUIDED, "GUIDED")
    assert set_mode_message(client, s, 0, LOITER) == FAILED  # no MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert set_mode_message(client, s, 1, 99) == UNSUPPORTED
    assert client.latest("HEARTBEAT", s).custom_mode == GUIDED
    assert client.command(s, DO_SET_MODE, 1, LOITER) == ACCEPTED
    heartbeat(client, s, lambda m: m.custom_mode == LOITER, "LOITER")


# ------------------------------------------------------------------ 4. pre-arm readiness
def test_no_arming_position_or_home_before_the_ekf_uses_the_gps(tmp_path):
    client, s, prearm, speedup = MavClient(), 1, 90.0, 10.0
    cfg = emulator_config(tmp_path, {**AGILE, "prearm_seconds": prearm})

    def at(n: int) -> float:  # the vehicle's clock when inbox entry n came: the next position's
        return boot_s(client, s, n)

    try:
        with flying(tmp_path, client, cfg, speedup, 1, "--autopilot", "ardupilot"):
            ask(client, s, POSITION, 10)
            early = client.wait("GLOBAL_POSITION_INT", s, after=client.mark(), timeout=10)
            assert early.time_boot_ms < prearm / 3 * 1000, "asked for positions only after the EKF origin"
            assert (early.lat, early.lon, early.alt, early.relative_alt) == (0, 0, 0, 0)  # no origin: zeros
            assert (s, "LOCAL_POSITION_NED") not in client.seen and (s, "HOME_POSITION") not in client.seen
            assert client.command(s, GET_HOME) == FAILED
            assert client.command(s, DO_SET_MODE, 1, GUIDED) == ACCEPTED  # any mode, disarmed
            mark = client.mark()
            assert client.command(s, ARM_DISARM, 1) == FAILED
            text = client.wait(
                "STATUSTEXT", s, pred=lambda m: m.text.startswith("PreArm"), after=mark, timeout=10
            )
            assert (text.severity, text.text) == (2, "PreArm: Need 3D Fix")
            # the EKF origin at a third: home is set, HOME_POSITION sent once by itself, positions real
            home = client.wait("HOME_POSITION", s, timeout=60)
            n = next(k for k, m in reversed(client.inbox) if m is home)
            assert at(n) == pytest.approx(prearm / 3, abs=0.2)
            after = client.wait("GLOBAL_POSITION_INT", s, after=n, timeout=10)
            assert (after.lat, after.lon, after.alt) == (home.latitude, home.longitude, home.altitude)
            assert client.command(s, GET_HOME) == ACCEPTED
            assert client.command(s, ARM_DISARM, 1) == FAILED  # an origin is not yet a GPS in use
            ready = client.wait(
                "STATUSTEXT", s, pred=lambda m: m.text == "EKF3 IMU0 is using GPS", timeout=60
            )
            n = next(k for k, m in reversed(client.inbox) if m is ready)
            assert at(n) == pytest.approx(prearm, abs=0.2)
            assert client.command(s, ARM_DISARM, 1) == ACCEPTED
            prearms = [
                at(k)
                for k, m in client.inbox
                if k > mark
                and m.get_type() == "STATUSTEXT"
                and m.get_srcSystem() == s
                and m.text.startswith("PreArm")
            ]
            unprompted = [t for t in prearms if abs(t - 30.0) < 0.2 or abs(t - 60.0) < 0.2]
            assert len(prearms) == 4 and len(unprompted) == 2, prearms  # 2 refusals, and every 30 s by itself
    finally:
        client.close()


# ------------------------------------------------------------------ 5. auto-disarm
def test_armed_on_the_ground_it_disarms_itself_after_disarm_delay(ardupilot):
    client, s = ardupilot, 4
    ask(client, s, POSITION, 20)
    assert param(client, s, "DISARM_DELAY") == 10.0
    for delay in (10.0, 4.0):
        assert param(client, s, "DISARM_DELAY", delay) == delay
        assert client.command(s, DO_SET_MODE, 1, GUIDED) == ACCEPTED
        result, n = command_at(client, s, ARM_DISARM, 1)
        assert result == ACCEPTED
        armed_at = boot_s(client, s, n)
        said = client.wait(
            "STATUSTEXT", s, pred=lambda m: m.text == "Disarming motors", after=client.mark(), timeout=60
        )
        n = next(n for n, m in reversed(client.inbox) if m is said)
        assert boot_s(client, s, n) - armed_at == pytest.approx(delay, abs=0.3)
        heartbeat(client, s, lambda m: not m.base_mode & ARMED, "disarmed")
    assert param(client, s, "DISARM_DELAY", 0.0) == 0.0  # 0: never
    guided_and_armed(client, s)
    quiet(
        client,
        s,
        12.0 / SPEEDUP,
        "an auto-disarm with DISARM_DELAY 0",
        lambda m: m.get_type() == "STATUSTEXT" and m.text == "Disarming motors",
    )
    assert client.command(s, ARM_DISARM, 0) == ACCEPTED


# ------------------------------------------------------------------ 6. system_status, 8. take-off
def test_system_status_follows_the_land_detector_and_a_failsafe(ardupilot):
    client, s = ardupilot, 5
    heartbeat(
        client, s, lambda m: m.system_status == STANDBY and not m.base_mode & ARMED, "STANDBY, disarmed"
    )
    guided_and_armed(client, s)
    heartbeat(client, s, lambda m: m.system_status == STANDBY and m.base_mode & ARMED, "STANDBY, armed")
    ask(client, s, POSITION, 10)
    take_off(client, s, 8.0)
    assert client.latest("GLOBAL_POSITION_INT", s).relative_alt == pytest.approx(8000, abs=300)
    heartbeat(client, s, lambda m: m.system_status == ACTIVE and m.custom_mode == GUIDED, "ACTIVE in GUIDED")
    client.heartbeat(
        s
    )  # one GCS heartbeat (sysid 255 = SYSID_MYGCS), then silence: FS_GCS_TIMEOUT later, RTL
    heartbeat(
        client, s, lambda m: m.system_status == CRITICAL and m.custom_mode == RTL_MODE, "CRITICAL in RTL"
    )


# ------------------------------------------------------------------ 7. speeds
def test_wpnav_speeds_are_the_configs_in_cm_per_s_and_param_set_changes_them(ardupilot):
    client, s = ardupilot, 6
    expected = {
        "WPNAV_SPEED": 1500.0,
        "WPNAV_SPEED_UP": 1000.0,
        "WPNAV_SPEED_DN": 1000.0,
        "WPNAV_ACCEL": 800.0,
        "WPNAV_ACCEL_Z": 800.0,
        "LAND_SPEED": 70.0,
    }  # AGILE's m/s x 100; land_speed's default 0.7 m/s
    assert {name: param(client, s, name) for name in expected} == expected
    mark = client.mark()
    client.send(s, client.mav.param_request_read_encode(s, 1, b"MPC_XY_VEL_MAX", -1))
    assert "Unknown parameter MPC_XY_VEL_MAX" in client.wait("STATUSTEXT", s, after=mark, timeout=10).text
    for name, value in (
        ("WPNAV_SPEED_UP", 200.0),
        ("WPNAV_SPEED", 300.0),
        ("WPNAV_SPEED_DN", 300.0),
        ("LAND_SPEED", 150.0),
    ):
        assert param(client, s, name, value) == value
    ask(client, s, POSITION, 20)
    guided_and_armed(client, s)
    mark = client.mark()
    take_off(client, s, 15.0)
    climb = [-m.vz for m in positions(client, s, mark)]
    assert max(climb) == pytest.approx(200, abs=5)  # cm/s: WPNAV_SPEED_UP
    # a position target 60 m north, sent once (ArduPilot flies it without a stream), at WPNAV_SPEED
    start = client.latest("GLOBAL_POSITION_INT", s)
    mark = client.mark()
    client.send(
        s,
        client.mav.set_position_target_global_int_encode(
            0,
            s,
            1,
            FRAME_GLOBAL_RELATIVE_ALT_INT,
            POSITION_ONLY,
            start.lat + 5400,
            start.lon,
            15.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        ),
    )
    client.wait(
        "GLOBAL_POSITION_INT",
        s,
        pred=lambda m: m.lat > start.lat + 5350 and abs(m.vx) < 20,
        after=mark,
        timeout=60,
    )
    across = [math.hypot(m.vx, m.vy) for m in positions(client, s, mark)]
    assert max(across) == pytest.approx(300, abs=8)  # cm/s: WPNAV_SPEED
    # 8. NAV_LAND reads no parameter (NaN in all it ignores): down where it is, WPNAV_SPEED_DN then LAND_SPEED
    here = client.latest("GLOBAL_POSITION_INT", s)
    mark = client.mark()
    assert client.command(s, LAND, NAN, NAN, NAN, NAN, 0, 0, NAN) == ACCEPTED
    touch = client.wait("GLOBAL_POSITION_INT", s, pred=lambda m: m.relative_alt <= 50, after=mark, timeout=60)
    down = [(m.relative_alt, m.vz) for m in positions(client, s, mark)]
    assert max(vz for alt, vz in down if alt > 11_000) == pytest.approx(300, abs=8)
    assert max(vz for alt, vz in down if 1000 < alt < 9000) == pytest.approx(150, abs=8)
    assert abs(touch.lat - here.lat) < 50 and abs(touch.lon - here.lon) < 50  # 0.5 m: where it was
    # 5. LAND disarms at touchdown (about 0.4 s; PX4's COM_DISARM_LAND would be 2 s, DISARM_DELAY 10)
    said = client.wait("STATUSTEXT", s, pred=lambda m: m.text == "Disarming motors", after=mark, timeout=30)
    n = next(n for n, m in reversed(client.inbox) if m is said)
    assert boot_s(client, s, n) - touch.time_boot_ms / 1000.0 == pytest.approx(0.4, abs=0.15)
    hb = heartbeat(client, s, lambda m: not m.base_mode & ARMED, "disarmed")
    assert hb.system_status == STANDBY and hb.custom_mode == LAND_MODE  # it stays in LAND


# ------------------------------------------------------------------ 2. NaN
def test_a_nan_where_arducopter_4_traps_it_kills_that_vehicle_for_good(tmp_path):
    client = MavClient()
    cfg = emulator_config(tmp_path, {**AGILE, "heartbeat_hz": 5.0})
    alive = 5
    try:
        with flying(tmp_path, client, cfg, SPEEDUP, 5, "--autopilot", "ardupilot") as proc:
            # harmless where ArduCopter ignores it: LAND's params 1-4 and 7, a GUIDED target's ignored fields,
            # and any target outside GUIDED (not read at all)
            assert client.command(1, LAND, NAN, NAN, NAN, NAN, 0, 0, NAN) == ACCEPTED
            assert client.command(2, DO_SET_MODE, 1, GUIDED) == ACCEPTED
            client.send(
                2,
                client.mav.set_position_target_local_ned_encode(
                    0,
                    2,
                    1,
                    FRAME_LOCAL_NED,
                    POSITION_ONLY,
                    1.0,
                    1.0,
                    -2.0,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                    NAN,
                ),
            )
            assert client.command(2, GET_INTERVAL, 0) == ACCEPTED
            home = client.wait("HOME_POSITION", 3, timeout=10)  # the one sent at boot
            alt_nan = client.mav.set_position_target_global_int_encode(
                0,
                3,
                1,
                FRAME_GLOBAL_RELATIVE_ALT_INT,
                POSITION_ONLY,
                home.latitude,
                home.longitude,
                NAN,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            assert client.command(3, DO_SET_MODE, 1, LOITER) == ACCEPTED
            client.send(3, alt_nan)
            assert client.command(3, GET_INTERVAL, 0) == ACCEPTED
            assert client.command(3, DO_SET_MODE, 1, GUIDED) == ACCEPTED
            # fatal where it traps: param 5 or 6 of any COMMAND_LONG, a used target field, take-off's altitude
            client.send(1, client.mav.command_long_encode(1, 1, RTL, 0, 0, 0, 0, 0, 0, NAN, 0))
            client.send(
                2,
                client.mav.set_position_target_local_ned_encode(
                    0, 2, 1, FRAME_LOCAL_NED, POSITION_ONLY, NAN, 1.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0
                ),
            )
            client.send(3, alt_nan)
            client.send(4, client.mav.command_long_encode(4, 1, TAKEOFF, 0, 0, 0, 0, 0, 0, 0, NAN))
            # the other vehicle's answer: the fleet has handled all four (sent before, on the same loop)
            assert client.command(alive, GET_INTERVAL, 0) == ACCEPTED
            mark = client.mark()
            for sysid in (1, 2, 3, 4):  # not even an ARM is answered
                client.send(
                    sysid, client.mav.command_long_encode(sysid, 1, ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                )

            def crashed_spoke() -> bool:
                client.pump(0.0)
                return any(m.get_srcSystem() != alive for n, m in client.inbox if n > mark)

            observe_quiet_for(
                15.0 / SPEEDUP, "a word from a crashed autopilot", crashed_spoke
            )  # 15 heartbeats
            assert client.wait("HEARTBEAT", alive, after=mark, timeout=10)  # the fleet itself lives on
    finally:
        client.close()
    errors = sorted(line for line in proc.stderr.splitlines() if "Floating point exception" in line)
    assert errors == [
        f"sim_vehicles.vehicle: sysid {s}: Floating point exception - aborting (NaN in {why})"
        for s, why in (
            (1, "COMMAND_LONG 20 param 6"),
            (2, "SET_POSITION_TARGET_LOCAL_NED x"),
            (3, "SET_POSITION_TARGET_GLOBAL_INT alt"),
            (4, "COMMAND_LONG 22 param 7"),
        )
    ]


# ------------------------------------------------------------------ the other flavours keep PX4's rules
def test_px4_streams_unasked_arms_at_once_and_reads_nan_as_unset(tmp_path):
    client = MavClient()
    cfg = emulator_config(tmp_path, {**AGILE, "prearm_seconds": 600.0})  # ArduPilot's alone
    try:
        with flying(tmp_path, client, cfg, SPEEDUP, 1):
            client.wait("GLOBAL_POSITION_INT", 1, pred=lambda m: m.lat != 0, timeout=10)
            client.wait("EXTENDED_SYS_STATE", 1, timeout=10)
            assert client.command(1, ARM_DISARM, 1) == ACCEPTED
            assert client.command(1, LAND, 0, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED
            assert client.command(1, ARM_DISARM, 0) == ACCEPTED
            heartbeat(client, 1, lambda m: not m.base_mode & ARMED, "disarmed")
    finally:
        client.close()
