"""What a PX4 multirotor streams, built from the autopilot's state at one simulated instant.

One builder per message, all with the signature ``build(v, now) -> message`` so that streaming
(at a rate SET_MESSAGE_INTERVAL can change) and REQUEST_MESSAGE (once, on demand) share them; a
builder answers None when the vehicle has nothing to say yet (ArduPilot before its EKF has an
origin: no local position, no home), and zeros where ArduPilot sends zeros then (GLOBAL_POSITION_INT).
Units are MAVLink's: degE7, mm, cm/s, centidegrees, NED; times are simulated (``now`` seconds
since the fleet booted; UNIX times are the fleet's boot epoch plus ``now``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

from sim_vehicles import battery_failsafe as bfs
from sim_vehicles.autopilot import Autopilot
from sim_vehicles.battery_gauge import Reading
from sim_vehicles.kinematics import attitude
from sim_vehicles.vehicle_udp import VehicleLink
from vehicles.geodesy import Origin, to_degE7


class Telemetered(Protocol):
    """What a builder reads of an emulated vehicle (:class:`sim_vehicles.vehicle.EmulatedVehicle` is one).

    A protocol, not the vehicle class itself: the vehicle calls the builders, so the builders naming
    the vehicle would make the two modules import each other.
    """

    ap: Autopilot
    mav: Any  # the dialect's MAVLink encoder of the vehicle's link
    link: VehicleLink
    origin: Origin
    uid: int
    home_geodetic: tuple[float, ...]
    local_origin: Any  # (3,) ENU of the local NED frame's origin in the fleet's frame (ArduPilot: home)
    local_origin_geodetic: tuple[float, ...]  # the same, WGS-84 (GPS_GLOBAL_ORIGIN)

    def geodetic(self, now: float) -> tuple[float, float, float]: ...

    def unix_usec(self, now: float) -> int: ...


MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
# MAV_SYS_STATUS_SENSOR bits a healthy PX4 quad reports
SENSORS = sum(
    (
        1, 2, 4, 8, 32,  # 3D gyro, accel, mag, absolute pressure, GPS
        0x400, 0x800, 0x1000,  # angular rate control, attitude stabilisation, yaw position
        0x2000, 0x4000, 0x8000,  # z/altitude control, x/y position control, motor outputs
        0x100000, 0x200000, 0x2000000,  # geofence (setpoints outside are refused), AHRS, battery
    )
)  # fmt: skip
PREARM_CHECK = 0x10000000
CAPABILITIES = (
    2 | 4 | 8 | 16 | 128 | 256 | 8192 | 16384
)  # PARAM_FLOAT, MISSION_INT, COMMAND_INT, BYTEWISE, SET_POS_*, MAVLINK2, MISSION_FENCE (as PX4 and ArduPilot)
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL
BATTERY_SENSOR = 0x2000000  # MAV_SYS_STATUS_SENSOR_BATTERY: absent when the vehicle has no battery monitor
UINT16_MAX, INT16_MAX = 65535, 32767


def _ms(now: float) -> int:
    return int(now * 1000.0) & 0xFFFFFFFF


def _us(now: float) -> int:
    return int(now * 1e6)


def heartbeat(v: Telemetered, now: float) -> Any:
    ap, f = v.ap, v.ap.flavour
    if f.status_from_land_detector:  # ArduCopter: a failsafe, else the land detector, armed or not
        flying = MAV_STATE_ACTIVE if ap.in_air else MAV_STATE_STANDBY
        status = MAV_STATE_CRITICAL if ap.in_failsafe else flying
    elif not ap.armed:
        status = MAV_STATE_STANDBY
    else:
        status = MAV_STATE_CRITICAL if ap.in_failsafe else MAV_STATE_ACTIVE
    return v.mav.heartbeat_encode(
        MAV_TYPE_QUADROTOR, f.autopilot, f.base_mode(ap.mode, ap.armed), f.custom_mode(ap.mode), status, 3
    )


def _battery_fields(r: Reading | None) -> tuple[int, int, int]:
    """(voltage mV, current cA, remaining %) as SYS_STATUS and BATTERY_STATUS carry them; unknown: 65535, -1, -1."""
    if r is None:
        return UINT16_MAX, -1, -1
    mv = UINT16_MAX if r.volts is None else min(UINT16_MAX - 1, int(round(r.volts * 1000)))
    ca = -1 if r.amps is None else min(INT16_MAX, int(round(r.amps * 100)))
    pct = -1 if r.remaining is None else int(round(r.remaining * 100))
    return mv, ca, pct


def sys_status(v: Telemetered, now: float) -> Any:
    ap = v.ap
    reading = ap.gauge.reading(ap.battery)
    sensors = SENSORS if reading is not None else SENSORS & ~BATTERY_SENSOR
    health = sensors | (PREARM_CHECK if ap.prearm_ok else 0)
    mv, ca, pct = _battery_fields(reading)
    drop = v.link.counters.dropped
    total = max(v.link.counters.rx_datagrams, 1)
    return v.mav.sys_status_encode(
        sensors | PREARM_CHECK,
        sensors | PREARM_CHECK,
        health,
        150,
        mv,
        ca,
        pct,
        min(10000, int(10000 * drop / total)),
        min(65535, drop),
        0,
        0,
        0,
        0,
    )


def battery_status(v: Telemetered, now: float) -> Any | None:
    """Battery 0, its pack voltage in the first cell (the rest unknown, as both stacks send a pack without cell
    monitoring); None when the vehicle has no battery monitor."""
    ap = v.ap
    reading = ap.gauge.reading(ap.battery)
    if reading is None:
        return None
    mv, ca, pct = _battery_fields(reading)
    time_s = reading.time_s if ap.flavour.reports_time_remaining and reading.time_s is not None else 0.0
    return v.mav.battery_status_encode(
        0,
        1,  # MAV_BATTERY_FUNCTION_ALL
        1,  # MAV_BATTERY_TYPE_LIPO
        INT16_MAX,  # temperature unknown
        [mv] + [UINT16_MAX] * 9,
        ca,
        -1 if reading.consumed_mah is None else int(round(reading.consumed_mah)),
        -1 if reading.energy_wh is None else int(round(reading.energy_wh * 36.0)),  # hJ
        pct,
        min(2**31 - 1, int(time_s)),
        bfs.charge_state(ap.battery_rules, ap.params, ap.battery, ap.bms),
    )


def gps_raw_int(v: Telemetered, now: float) -> Any:
    """A 3D fix; ArduPilot before its EKF uses the GPS: no fix before the origin, a 2D one after."""
    ap = v.ap
    if not ap.origin_set:
        return v.mav.gps_raw_int_encode(_us(now), 1, 0, 0, 0, 65535, 65535, 0, 0, 0)
    lat, lon, alt = v.geodetic(now)
    vel = ap.state.vel
    speed = math.hypot(vel[0], vel[1])
    cog = (math.degrees(math.atan2(vel[0], vel[1])) % 360.0) if speed > 0.2 else 0.0
    return v.mav.gps_raw_int_encode(
        _us(now),
        3 if ap.gps_ready else 2,
        to_degE7(lat),
        to_degE7(lon),
        int(alt * 1000),
        80,
        120,
        int(speed * 100),
        int(cog * 100),
        12,
    )


def global_position_int(v: Telemetered, now: float) -> Any:
    st = v.ap.state
    if not v.ap.origin_set:  # ArduPilot without an EKF origin: no position, all zeros
        hdg = int(_heading_deg(st.yaw) * 100) % 36000
        return v.mav.global_position_int_encode(_ms(now), 0, 0, 0, 0, 0, 0, 0, hdg)
    lat, lon, alt = v.geodetic(now)
    hdg = _heading_deg(st.yaw)
    rel = alt - v.home_geodetic[2]
    return v.mav.global_position_int_encode(
        _ms(now),
        to_degE7(lat),
        to_degE7(lon),
        int(round(alt * 1000)),
        int(round(rel * 1000)),
        int(round(st.vel[1] * 100)),  # north
        int(round(st.vel[0] * 100)),  # east
        int(round(-st.vel[2] * 100)),  # down
        int(hdg * 100) % 36000,
    )


def local_position_ned(v: Telemetered, now: float) -> Any | None:
    if not v.ap.origin_set:
        return None
    p, vel = v.ap.state.pos - v.local_origin, v.ap.state.vel
    return v.mav.local_position_ned_encode(
        _ms(now), float(p[1]), float(p[0]), float(-p[2]), float(vel[1]), float(vel[0]), float(-vel[2])
    )


def _heading_deg(yaw_enu: float) -> float:
    """ENU yaw (anti-clockwise from east) -> compass heading (clockwise from north), degrees."""
    return (90.0 - math.degrees(yaw_enu)) % 360.0


def ned_yaw(yaw_enu: float) -> float:
    """ENU yaw -> MAVLink yaw (rad, clockwise from north, in [-pi, pi))."""
    return (math.pi / 2.0 - yaw_enu + math.pi) % (2.0 * math.pi) - math.pi


def attitude_msg(v: Telemetered, now: float) -> Any:
    roll, pitch = attitude(v.ap.state)
    return v.mav.attitude_encode(_ms(now), roll, pitch, ned_yaw(v.ap.state.yaw), 0.0, 0.0, 0.0)


def extended_sys_state(v: Telemetered, now: float) -> Any:
    return v.mav.extended_sys_state_encode(0, v.ap.landed_state)


def home_position(v: Telemetered, now: float) -> Any | None:
    """Home, geodetic and in the local frame (ArduPilot's is its EKF origin, home: x, y, z are 0); None
    while unset."""
    if not v.ap.origin_set:
        return None
    lat, lon, alt = v.home_geodetic
    h = v.ap.home - v.local_origin
    return v.mav.home_position_encode(
        to_degE7(lat), to_degE7(lon), int(round(alt * 1000)), float(h[1]), float(h[0]), 0.0 - float(h[2]),
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _us(now),
    )  # fmt: skip


def gps_global_origin(v: Telemetered, now: float) -> Any | None:
    if not v.ap.origin_set:
        return None
    lat, lon, alt = v.local_origin_geodetic
    return v.mav.gps_global_origin_encode(to_degE7(lat), to_degE7(lon), int(round(alt * 1000)), _us(now))


def system_time(v: Telemetered, now: float) -> Any:
    # A MAVSDK-server vehicle (TelemetryServer.publish_unix_epoch_time) sends time_boot_ms = 0.
    return v.mav.system_time_encode(v.unix_usec(now), 0 if v.ap.flavour.system_time_boot_zero else _ms(now))


def vfr_hud(v: Telemetered, now: float) -> Any:
    st = v.ap.state
    speed = math.hypot(st.vel[0], st.vel[1])
    _, _, alt = v.geodetic(now)
    throttle = 50 if v.ap.armed and v.ap.in_air else 0
    return v.mav.vfr_hud_encode(speed, speed, int(_heading_deg(st.yaw)), throttle, alt, float(st.vel[2]))


def autopilot_version(v: Telemetered, now: float) -> Any:
    return v.mav.autopilot_version_encode(
        CAPABILITIES,
        v.ap.flavour.sw_version,
        v.ap.flavour.sw_version,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0x26AC,
        0x11,
        v.uid,
    )


def position_target(v: Telemetered, now: float) -> Any | None:
    """The echo of the setpoint being followed, in the form it was sent (local or global)."""
    sp = v.ap.setpoint
    if sp is None or not sp.echo:
        return None
    if sp.kind == "global":
        return v.mav.position_target_global_int_encode(_ms(now), **sp.echo)
    return v.mav.position_target_local_ned_encode(_ms(now), **sp.echo)


Builder = Callable[[Telemetered, float], Any]

# message id -> builder; what REQUEST_MESSAGE can produce and SET_MESSAGE_INTERVAL can schedule
BUILDERS: dict[int, Builder] = {
    0: heartbeat,
    1: sys_status,
    147: battery_status,
    24: gps_raw_int,
    33: global_position_int,
    32: local_position_ned,
    30: attitude_msg,
    245: extended_sys_state,
    242: home_position,
    49: gps_global_origin,
    2: system_time,
    74: vfr_hud,
    148: autopilot_version,
}
POSITION_TARGET_IDS = (85, 87)  # POSITION_TARGET_LOCAL_NED, POSITION_TARGET_GLOBAL_INT


def default_rates(emu: Any, streams_on_request: bool = False) -> dict[int, float]:
    """Message id -> default rate (Hz) of the streams a vehicle starts with (ArduPilot: HEARTBEAT only)."""
    if streams_on_request:
        return {0: emu.heartbeat_hz}
    return {
        0: emu.heartbeat_hz,
        1: emu.status_hz,
        147: emu.status_hz,
        245: emu.status_hz,
        74: emu.status_hz,
        2: emu.status_hz,
        24: emu.telemetry_hz,
        33: emu.telemetry_hz,
        32: emu.telemetry_hz,
        30: emu.telemetry_hz,
        242: emu.home_hz,
        85: emu.telemetry_hz,  # only while a local setpoint is followed
        87: emu.telemetry_hz,  # only while a global setpoint is followed
    }
