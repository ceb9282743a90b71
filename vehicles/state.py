"""What the GCS knows about each vehicle, from its telemetry alone.

One :class:`VehicleState` per sysid, created on the first packet (skybrush's habit), updated by a
table from message type to method.  A watchdog on monotonic time marks vehicles lost after the
configured silence and found again when they speak; a ``time_boot_ms`` that went backwards means
the autopilot rebooted (its arming state, home and offboard mode are gone).  Two AUTOPILOT_VERSION
uids under one sysid are two devices sharing a sysid: warned about loudly.

:class:`VehicleClock` estimates how fast the vehicles' clock runs against ours (1 for a real
autopilot, K for an emulator at ``--speedup K``), from ``time_boot_ms`` against monotonic time, so
that rates and durations the config gives in vehicle seconds are kept in vehicle seconds.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from vehicles.inbound import InboundCheck

log = logging.getLogger("gcs.state")

# MAVLink constants used here (common.xml), kept local so state does not depend on a dialect object.
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_LANDED_STATE_NAMES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
REBOOT_BACKSTEP_MS = 2000  # time_boot_ms going back further than this is a reboot, not reordering


class LinkState(str, Enum):
    NEW = "new"
    OK = "ok"
    LOST = "lost"


class Event(str, Enum):
    DISCOVERED = "discovered"
    LOST = "lost"
    FOUND = "found"
    REBOOTED = "rebooted"
    UID_CONFLICT = "uid_conflict"


@dataclass
class VehicleState:
    """Latest telemetry of one vehicle; positions in the vehicle's own frames (see ``frames``)."""

    sysid: int
    autopilot: int | None = None
    vehicle_type: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    landed_state: int = 0
    lat: float | None = None  # deg
    lon: float | None = None
    alt_amsl: float | None = None  # m
    relative_alt: float | None = None  # m above home
    local_ned: tuple[float, float, float] | None = None  # LOCAL_POSITION_NED x, y, z
    velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home: tuple[float, float, float] | None = None  # HOME_POSITION lat, lon (deg), alt (m AMSL)
    home_local_ned: tuple[float, float, float] | None = None
    battery_remaining: float | None = None  # 0..1
    voltage: float | None = None
    gps_fix: int = 0
    satellites: int = 0
    sensors_health: int = 0
    sensors_enabled: int = 0
    time_boot_ms: int = 0
    uid: int | None = None
    last_heard: float = 0.0
    link: LinkState = LinkState.NEW
    messages: int = 0
    seq_lost: int = 0
    _last_seq: int | None = None
    reboots: int = 0
    statustext: str = ""
    target_echo: Any = None  # last POSITION_TARGET_* the vehicle echoed

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def in_air(self) -> bool:
        return self.landed_state in (2, 3, 4)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == 1

    @property
    def link_quality(self) -> float:
        """Share of this vehicle's packets that arrived, from its MAVLink sequence numbers."""
        total = self.messages + self.seq_lost
        return self.messages / total if total else 1.0

    @property
    def flavour(self) -> str:
        if self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
            return "ardupilot"
        return "px4"


class VehicleClock:
    """Vehicle seconds per wall second, from ``time_boot_ms`` progress (median over vehicles)."""

    MIN_WINDOW_S = 0.5

    def __init__(self, clock: Callable[[], float] = time.monotonic, fixed: float | None = None) -> None:
        self.clock = clock
        self.fixed = fixed
        self._first: dict[int, tuple[float, int]] = {}
        self._last: dict[int, int] = {}
        self._rates: dict[int, float] = {}

    def observe(self, sysid: int, time_boot_ms: int) -> None:
        now = self.clock()
        first = self._first.get(sysid)
        last = self._last.get(sysid, -1)
        self._last[sysid] = time_boot_ms
        if first is None or time_boot_ms + REBOOT_BACKSTEP_MS < last:  # new, or rebooted
            self._first[sysid] = (now, time_boot_ms)
            self._rates.pop(sysid, None)
            return
        dt = now - first[0]
        if dt >= self.MIN_WINDOW_S:
            self._rates[sysid] = (time_boot_ms - first[1]) / 1000.0 / dt

    @property
    def known(self) -> bool:
        return self.fixed is not None or bool(self._rates)

    @property
    def scale(self) -> float:
        if self.fixed is not None:
            return self.fixed
        if not self._rates:
            return 1.0
        rates = sorted(self._rates.values())
        return max(0.01, rates[len(rates) // 2])

    def wall(self, vehicle_seconds: float) -> float:
        """Wall seconds that ``vehicle_seconds`` of vehicle time take."""
        return vehicle_seconds / self.scale


class Fleet:
    """Every vehicle heard, by sysid; register :meth:`feed` as a link handler."""

    def __init__(
        self,
        link_timeout_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
        on_event: Callable[[Event, VehicleState], None] | None = None,
        vehicle_clock: VehicleClock | None = None,
    ) -> None:
        self.link_timeout_s = link_timeout_s
        self.clock = clock
        self.vehicles: dict[int, VehicleState] = {}
        self.on_event = on_event or (lambda e, v: None)
        self.vehicle_clock = vehicle_clock or VehicleClock(clock)
        self.events: list[tuple[float, Event, int]] = []
        self.detection_handlers: list[Callable[[int, Any], None]] = []
        self.inbound = InboundCheck()  # every field we read is checked before it is used
        self._table: dict[str, Callable[[VehicleState, Any], None]] = {
            "HEARTBEAT": self._heartbeat,
            "GLOBAL_POSITION_INT": self._global_position,
            "LOCAL_POSITION_NED": self._local_position,
            "EXTENDED_SYS_STATE": self._extended_sys_state,
            "SYS_STATUS": self._sys_status,
            "BATTERY_STATUS": self._battery_status,
            "GPS_RAW_INT": self._gps_raw,
            "HOME_POSITION": self._home_position,
            "AUTOPILOT_VERSION": self._autopilot_version,
            "STATUSTEXT": self._statustext,
            "POSITION_TARGET_LOCAL_NED": self._target_echo,
            "POSITION_TARGET_GLOBAL_INT": self._target_echo,
        }

    def _emit(self, event: Event, v: VehicleState) -> None:
        self.events.append((self.clock(), event, v.sysid))
        self.on_event(event, v)

    def feed(self, msg: Any) -> None:
        mtype = msg.get_type()
        sysid = msg.get_srcSystem()
        if mtype == "HEARTBEAT" and msg.type == MAV_TYPE_GCS:
            return  # another ground station, not a vehicle
        if not self.inbound.accept(msg):
            return  # dropped and counted (vehicles/inbound.py)
        v = self.vehicles.get(sysid)
        if v is None:
            if mtype != "HEARTBEAT":
                return  # a vehicle exists from its first heartbeat on
            v = self.vehicles[sysid] = VehicleState(sysid=sysid)
        now = self.clock()
        v.last_heard = now
        seq = msg.get_seq()
        if v._last_seq is not None:
            gap = (seq - v._last_seq - 1) % 256
            if gap < 128:  # larger gaps are reordering or a restart, not loss
                v.seq_lost += gap
        v._last_seq = seq
        v.messages += 1
        if v.link is LinkState.NEW:
            v.link = LinkState.OK
            self._emit(Event.DISCOVERED, v)
        elif v.link is LinkState.LOST:
            v.link = LinkState.OK
            log.warning("sysid %d: link back after loss", sysid)
            self._emit(Event.FOUND, v)
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None:
            if v.time_boot_ms and boot + REBOOT_BACKSTEP_MS < v.time_boot_ms:
                v.reboots += 1
                v.home = v.home_local_ned = None
                log.warning("sysid %d: rebooted (time_boot_ms %d -> %d)", sysid, v.time_boot_ms, boot)
                self._emit(Event.REBOOTED, v)
            v.time_boot_ms = boot
            self.vehicle_clock.observe(sysid, boot)
        handler = self._table.get(mtype)
        if handler is not None:
            handler(v, msg)
        elif mtype == "TARGET_RELATIVE":
            for h in self.detection_handlers:
                h(sysid, msg)

    def watchdog(self) -> list[VehicleState]:
        """Mark vehicles silent for longer than the timeout as lost; returns the newly lost."""
        now = self.clock()
        lost = []
        for v in self.vehicles.values():
            if v.link is LinkState.OK and now - v.last_heard > self.link_timeout_s:
                v.link = LinkState.LOST
                log.warning("sysid %d: link lost (silent %.1f s)", v.sysid, now - v.last_heard)
                lost.append(v)
                self._emit(Event.LOST, v)
        return lost

    def alive(self) -> list[VehicleState]:
        return [v for v in self.vehicles.values() if v.link is LinkState.OK]

    # ------------------------------------------------------------- handlers
    def _heartbeat(self, v: VehicleState, m: Any) -> None:
        v.autopilot, v.vehicle_type = m.autopilot, m.type
        v.base_mode, v.custom_mode, v.system_status = m.base_mode, m.custom_mode, m.system_status

    def _global_position(self, v: VehicleState, m: Any) -> None:
        v.lat, v.lon = m.lat / 1e7, m.lon / 1e7
        v.alt_amsl, v.relative_alt = m.alt / 1000.0, m.relative_alt / 1000.0

    def _local_position(self, v: VehicleState, m: Any) -> None:
        v.local_ned = (m.x, m.y, m.z)
        v.velocity_ned = (m.vx, m.vy, m.vz)

    def _extended_sys_state(self, v: VehicleState, m: Any) -> None:
        v.landed_state = m.landed_state

    def _sys_status(self, v: VehicleState, m: Any) -> None:
        v.sensors_health, v.sensors_enabled = m.onboard_control_sensors_health, m.onboard_control_sensors_enabled
        if m.battery_remaining >= 0:
            v.battery_remaining = m.battery_remaining / 100.0
        if m.voltage_battery not in (0, 65535):
            v.voltage = m.voltage_battery / 1000.0

    def _battery_status(self, v: VehicleState, m: Any) -> None:
        if m.battery_remaining >= 0:
            v.battery_remaining = m.battery_remaining / 100.0

    def _gps_raw(self, v: VehicleState, m: Any) -> None:
        v.gps_fix, v.satellites = m.fix_type, m.satellites_visible

    def _home_position(self, v: VehicleState, m: Any) -> None:
        v.home = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        v.home_local_ned = (m.x, m.y, m.z)

    def _autopilot_version(self, v: VehicleState, m: Any) -> None:
        uid = int(m.uid)
        if v.uid is not None and uid != v.uid and v.reboots == 0:
            log.error("SYSID CONFLICT: sysid %d reports two AUTOPILOT_VERSION uids (%x, %x): two devices "
                      "share this sysid", v.sysid, v.uid, uid)
            self._emit(Event.UID_CONFLICT, v)
        v.uid = uid

    def _statustext(self, v: VehicleState, m: Any) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")
        v.statustext = text.rstrip("\x00")
        log.info("sysid %d says: %s", v.sysid, v.statustext)

    def _target_echo(self, v: VehicleState, m: Any) -> None:
        v.target_echo = m


def distance(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return math.dist(a, b)
