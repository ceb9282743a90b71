"""What the GCS knows about each vehicle, from its telemetry alone.

One :class:`VehicleState` per sysid, created on the first HEARTBEAT of its *autopilot component*
(the component whose HEARTBEAT has ``autopilot != MAV_AUTOPILOT_INVALID``), updated by a table
from message type to method.  Why per component: a system is more than its autopilot -- a camera,
a gimbal, a companion computer speak under the same sysid, and their HEARTBEATs must not make
armed/offboard flicker nor keep a silent autopilot "alive" (ArduPilot's GCS failsafe has the same
trap, dronekit-python #947).  So only the autopilot component sets mode, armed, state and
liveness; every other component is tracked in :attr:`VehicleState.components`, and what it sends
is ignored except its detections and its STATUSTEXT.

A watchdog on monotonic time marks vehicles lost after the configured silence and found again when
they speak.  A reboot is never one message: the autopilot's own ``GLOBAL_POSITION_INT.time_boot_ms``
going back *and* evidence that it restarted -- a silence before the stamp went back, or a HEARTBEAT
reporting MAV_STATE_BOOT/UNINIT -- or, with no such evidence, the stamps staying on the new time
base for :data:`BACKSTEP_PERSIST` messages (then the clock is re-based, and it is logged, but no
reboot is declared).  Two AUTOPILOT_VERSION uids under one sysid are two devices sharing a sysid:
warned about loudly.

:class:`~vehicles.clock.VehicleClock` (re-exported here) estimates how fast the vehicles' clock runs
against ours, from that same family of stamps only.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from gcs.fleet.inbound import InboundCheck
from vehicles.clock import CLOCK_MESSAGE, VehicleClock

log = logging.getLogger("gcs.state")

# MAVLink constants used here (common.xml), kept local so state does not depend on a dialect object.
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_UNINIT, MAV_STATE_BOOT, MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 0, 1, 3, 4
AIRBORNE_ALT_M = 1.0  # armed and higher than this above home: airborne (when nothing better says)
MAV_LANDED_STATE_NAMES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
MAX_EVENTS = 10_000  # the newest events kept; events_total counts them all
REBOOT_BACKSTEP_MS = 2000  # time_boot_ms going back further than this may be a reboot; less is reordering
REBOOT_GAP_S = 1.0  # wall seconds of autopilot silence before a back-step that make it a reboot
HOME_ALT_TOLERANCE_M = 5.0  # HOME_POSITION vs GLOBAL_POSITION_INT (alt - relative_alt) disagreement
BACKSTEP_PERSIST = 10  # back-stepped stamps in a row (no other evidence) after which the time base moved


@dataclass
class Component:
    """One MAVLink component of a system, as its HEARTBEAT describes it."""

    compid: int
    type: int = 0
    autopilot: int = MAV_AUTOPILOT_INVALID
    base_mode: int = 0
    system_status: int = 0
    last_heard: float = 0.0
    messages: int = 0
    last_seq: int | None = None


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
    home_pending: tuple[float, float, float, tuple[float, float, float]] | None = (
        None  # until the next position
    )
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
    prearm_text: str = ""  # the autopilot's last "PreArm: ..." / "Arm: ..." STATUSTEXT (why it will not arm)
    target_echo: Any = None  # last POSITION_TARGET_* the vehicle echoed
    autopilot_compid: int | None = None
    components: dict[int, Component] = field(default_factory=dict)  # every component heard, autopilot too
    ignored_from_components: int = 0  # telemetry from non-autopilot components, not used
    detection_sources: dict[int, int] = field(default_factory=dict)  # compid -> TARGET_RELATIVE received
    capabilities: int = 0  # AUTOPILOT_VERSION.capabilities (MAV_PROTOCOL_CAPABILITY bits)
    flight_sw_version: int = 0
    flavour_setting: str = "auto"  # [gcs] flavour(s) for this sysid
    home_alt_corrected: int = (
        0  # HOME_POSITION altitudes replaced by GLOBAL_POSITION_INT's (see _home_position)
    )
    _backsteps: int = 0
    _backstep_evidence: bool = False

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def in_air(self) -> bool:
        """EXTENDED_SYS_STATE's word where the vehicle sends it; otherwise the evidence (:meth:`airborne`)."""
        if self.landed_state:
            return self.landed_state in (2, 3, 4)
        return self.airborne()

    @property
    def on_ground(self) -> bool:
        if self.landed_state:
            return self.landed_state == 1
        return not self.airborne()

    def airborne(self) -> bool:
        """Airborne from evidence, for an autopilot without EXTENDED_SYS_STATE (ArduCopter 3.5; 4.0 until asked).

        Disarmed is on the ground.  Armed: ArduPilot's HEARTBEAT.system_status follows its land detector
        (STANDBY landed, ACTIVE flying; CRITICAL in a failsafe, either); otherwise, and for any other
        stack, more than :data:`AIRBORNE_ALT_M` above home."""
        if not self.armed:
            return False
        if self.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA and self.system_status in (
            MAV_STATE_STANDBY,
            MAV_STATE_ACTIVE,
        ):
            return self.system_status == MAV_STATE_ACTIVE
        return self.relative_alt is not None and self.relative_alt > AIRBORNE_ALT_M

    @property
    def landed_description(self) -> str:
        if self.landed_state:
            return f"landed_state {MAV_LANDED_STATE_NAMES.get(self.landed_state, self.landed_state)}"
        return f"{'airborne' if self.airborne() else 'on the ground'} by evidence (no EXTENDED_SYS_STATE)"

    @property
    def link_quality(self) -> float:
        """Share of this vehicle's packets that arrived, from its MAVLink sequence numbers."""
        total = self.messages + self.seq_lost
        return self.messages / total if total else 1.0

    @property
    def flavour(self) -> str:
        """The flavour the GCS speaks to this vehicle: the configured one, or what ``auto`` decides."""
        return choose_flavour(self)[0]


class Fleet:
    """Every vehicle heard, by sysid; register :meth:`feed` as a link handler."""

    def __init__(
        self,
        link_timeout_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
        on_event: Callable[[Event, VehicleState], None] | None = None,
        vehicle_clock: VehicleClock | None = None,
        flavour_for: Callable[[int], str] = lambda sysid: "auto",
    ) -> None:
        self.flavour_for = flavour_for
        self.link_timeout_s = link_timeout_s
        self.clock = clock
        self.vehicles: dict[int, VehicleState] = {}
        self.on_event = on_event or (lambda e, v: None)
        self.vehicle_clock = vehicle_clock or VehicleClock(clock)
        self.events: deque[tuple[float, Event, int]] = deque(maxlen=MAX_EVENTS)  # bounded
        self.events_total = 0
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
        self.events_total += 1
        self.on_event(event, v)

    def feed(self, msg: Any) -> None:
        mtype = msg.get_type()
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype == "HEARTBEAT" and msg.type == MAV_TYPE_GCS:
            return  # another ground station, not a vehicle
        if not self.inbound.accept(msg):
            return  # dropped and counted (gcs/fleet/inbound.py)
        v = self.vehicles.get(sysid)
        if v is None:
            if mtype != "HEARTBEAT" or msg.autopilot == MAV_AUTOPILOT_INVALID:
                return  # a vehicle exists from its autopilot's first heartbeat on
            v = self.vehicles[sysid] = VehicleState(sysid=sysid, flavour_setting=self.flavour_for(sysid))
        now = self.clock()
        comp = self._component(v, msg, compid, now)
        if mtype == "HEARTBEAT":
            comp.type, comp.autopilot = msg.type, msg.autopilot
            comp.base_mode, comp.system_status = msg.base_mode, msg.system_status
            if v.autopilot_compid is None and msg.autopilot != MAV_AUTOPILOT_INVALID:
                v.autopilot_compid = compid
                log.info(
                    "sysid %d: autopilot is component %d (autopilot %d, type %d)",
                    sysid,
                    compid,
                    msg.autopilot,
                    msg.type,
                )
        if compid != v.autopilot_compid:
            # A camera, gimbal or companion computer: tracked in v.components, never the vehicle's state.
            if mtype == "TARGET_RELATIVE":
                self._detection_source(v, compid)
                for h in self.detection_handlers:
                    h(sysid, msg)
            elif mtype == "STATUSTEXT":
                self._statustext(v, msg, compid)
            elif mtype != "HEARTBEAT":
                v.ignored_from_components += 1
            return
        silent = now - v.last_heard if v.last_heard else 0.0
        v.last_heard = now
        v.messages += 1
        if v.link is LinkState.NEW:
            v.link = LinkState.OK
            self._emit(Event.DISCOVERED, v)
        elif v.link is LinkState.LOST:
            v.link = LinkState.OK
            v._backstep_evidence = True  # it was silent: a back-step now may well be a reboot
            log.warning("sysid %d: link back after loss", sysid)
            self._emit(Event.FOUND, v)
        if silent > REBOOT_GAP_S:
            v._backstep_evidence = True
        if mtype == CLOCK_MESSAGE:
            self._clock_stamp(v, int(msg.time_boot_ms))
        handler = self._table.get(mtype)
        if handler is not None:
            handler(v, msg)
        elif mtype == "TARGET_RELATIVE":
            self._detection_source(v, compid)
            for h in self.detection_handlers:
                h(sysid, msg)

    def _detection_source(self, v: VehicleState, compid: int) -> None:
        """Count where a vehicle's detections come from (its autopilot, or a camera or companion computer)."""
        if compid not in v.detection_sources:
            comp = v.components.get(compid)
            log.info(
                "sysid %d: detections from component %d (%s)",
                v.sysid,
                compid,
                "its autopilot"
                if compid == v.autopilot_compid
                else f"MAV_TYPE {comp.type if comp is not None else 'unknown'}, not the autopilot",
            )
        v.detection_sources[compid] = v.detection_sources.get(compid, 0) + 1

    def _component(self, v: VehicleState, msg: Any, compid: int, now: float) -> Component:
        """Count the packet against its own component (MAVLink sequence numbers are per component)."""
        comp = v.components.get(compid)
        if comp is None:
            comp = v.components[compid] = Component(compid)
            if v.components and len(v.components) > 1:
                log.info("sysid %d: component %d heard (tracked apart from the autopilot)", v.sysid, compid)
        seq = msg.get_seq()
        if comp.last_seq is not None and compid == v.autopilot_compid:
            gap = (seq - comp.last_seq - 1) % 256
            if gap < 128:  # larger gaps are reordering or a restart, not loss
                v.seq_lost += gap
        comp.last_seq = seq
        comp.last_heard = now
        comp.messages += 1
        return comp

    def _clock_stamp(self, v: VehicleState, boot: int) -> None:
        """One stamp of the autopilot's own monotonic clock family: reboots, then the vehicle clock."""
        if boot <= 0:
            self.vehicle_clock.observe(v.sysid, boot)  # refused and counted there
            return
        if v.time_boot_ms and boot + REBOOT_BACKSTEP_MS < v.time_boot_ms:
            v._backsteps += 1
            if v._backstep_evidence or v.system_status in (MAV_STATE_UNINIT, MAV_STATE_BOOT):
                v.reboots += 1
                v.home = v.home_local_ned = None
                log.warning(
                    "sysid %d: rebooted (time_boot_ms %d -> %d after %s)",
                    v.sysid,
                    v.time_boot_ms,
                    boot,
                    "a silence" if v._backstep_evidence else f"system_status {v.system_status}",
                )
                self._emit(Event.REBOOTED, v)
            elif v._backsteps >= BACKSTEP_PERSIST:
                log.warning(
                    "sysid %d: time_boot_ms moved back to %d for %d messages with no other sign of a "
                    "reboot (no silence, status %d): new time base, not a reboot",
                    v.sysid,
                    boot,
                    v._backsteps,
                    v.system_status,
                )
            else:
                return  # one odd stamp (or a few) is not a reboot: wait for more evidence
            v._backsteps = 0
            v._backstep_evidence = False
            v.time_boot_ms = boot
            self.vehicle_clock.restart(v.sysid)
            self.vehicle_clock.observe(v.sysid, boot)
            return
        v._backsteps = 0
        v._backstep_evidence = False
        v.time_boot_ms = max(v.time_boot_ms, boot)
        self.vehicle_clock.observe(v.sysid, boot)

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
        if v.autopilot is not None and m.autopilot != v.autopilot:
            log.warning("sysid %d: HEARTBEAT.autopilot changed %d -> %d", v.sysid, v.autopilot, m.autopilot)
        v.autopilot, v.vehicle_type = m.autopilot, m.type
        v.base_mode, v.custom_mode, v.system_status = m.base_mode, m.custom_mode, m.system_status

    def _global_position(self, v: VehicleState, m: Any) -> None:
        if (m.lat == 0 and m.lon == 0) or (m.alt == 0 and m.relative_alt == 0):
            return  # ArduPilot before its EKF has an origin sends zeros: no position yet (not 0 N 0 E, not 0 m AMSL)
        v.lat, v.lon = m.lat / 1e7, m.lon / 1e7
        v.alt_amsl, v.relative_alt = m.alt / 1000.0, m.relative_alt / 1000.0
        if v.home_pending is not None:
            self._check_home(v)

    def _local_position(self, v: VehicleState, m: Any) -> None:
        v.local_ned = (m.x, m.y, m.z)
        v.velocity_ned = (m.vx, m.vy, m.vz)

    def _extended_sys_state(self, v: VehicleState, m: Any) -> None:
        v.landed_state = m.landed_state

    def _sys_status(self, v: VehicleState, m: Any) -> None:
        v.sensors_health, v.sensors_enabled = (
            m.onboard_control_sensors_health,
            m.onboard_control_sensors_enabled,
        )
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
        """Home is taken once the *next* GLOBAL_POSITION_INT has checked its altitude (:meth:`_check_home`):
        a position from before home was set (ArduCopter 3.5 reports relative_alt = alt until then) is no
        measurement to judge it by.  With no position at all yet, it is taken for now, and judged by the first."""
        v.home_pending = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0, (m.x, m.y, m.z))
        if v.alt_amsl is None:  # no position yet: taken for now, judged by the first one
            v.home, v.home_local_ned = v.home_pending[:3], v.home_pending[3]

    def _check_home(self, v: VehicleState) -> None:
        lat, lon, alt, local = v.home_pending  # type: ignore[misc]
        v.home_pending = None
        # Cross-check with GLOBAL_POSITION_INT (alt - relative_alt is home's AMSL altitude): MAVSDK 4.1's
        # TelemetryServer.publish_home sends the *relative* altitude (0) here, and a local origin 488 m too low
        # turns every local setpoint into a climb.
        measured = v.alt_amsl - v.relative_alt  # type: ignore[operator]
        if abs(alt - measured) > HOME_ALT_TOLERANCE_M:
            if not v.home_alt_corrected:
                log.error(
                    "sysid %d: HOME_POSITION.altitude %.1f m disagrees with GLOBAL_POSITION_INT "
                    "(alt - relative_alt = %.1f m); using the latter",
                    v.sysid,
                    alt,
                    measured,
                )
            v.home_alt_corrected += 1
            alt = measured
        v.home = (lat, lon, alt)
        v.home_local_ned = local

    def _autopilot_version(self, v: VehicleState, m: Any) -> None:
        uid = int(m.uid)
        if v.uid is not None and uid != v.uid and v.reboots == 0:
            log.error(
                "SYSID CONFLICT: sysid %d reports two AUTOPILOT_VERSION uids (%x, %x): two devices "
                "share this sysid",
                v.sysid,
                v.uid,
                uid,
            )
            self._emit(Event.UID_CONFLICT, v)
        v.uid = uid
        v.capabilities = int(m.capabilities)
        v.flight_sw_version = int(m.flight_sw_version)

    def _statustext(self, v: VehicleState, m: Any, compid: int | None = None) -> None:
        text = (m.text if isinstance(m.text, str) else bytes(m.text).decode(errors="replace")).rstrip("\x00")
        if compid is None:
            v.statustext = text
            if text.startswith(("PreArm", "Arm:")):
                v.prearm_text = text
            log.info("sysid %d says: %s", v.sysid, text)
        else:
            log.info("sysid %d component %d says: %s", v.sysid, compid, text)

    def _target_echo(self, v: VehicleState, m: Any) -> None:
        v.target_echo = m


def distance(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return math.dist(a, b)


AUTOPILOT_NAMES = {0: "GENERIC", 3: "ARDUPILOTMEGA", 12: "PX4", 8: "INVALID"}
MAV_PROTOCOL_CAPABILITY_COMMAND_INT = 8
FLAVOUR_NAMES = ("px4", "ardupilot", "generic")


def choose_flavour(v: VehicleState) -> tuple[str, str]:
    """(flavour, why): the configured flavour, or what ``auto`` reads from HEARTBEAT and AUTOPILOT_VERSION.

    ``auto``: HEARTBEAT.autopilot ARDUPILOTMEGA -> ardupilot, PX4 -> px4; anything else (GENERIC:
    MAVSDK's server plugins, home-grown stacks) -> generic, which uses PX4's mode encoding (what
    MAVSDK's ActionServer reports) but takes nothing about the take-off altitude for granted.
    AUTOPILOT_VERSION adds what the autopilot says it can do (COMMAND_INT), used to pick the take-off.
    """
    if v.flavour_setting != "auto":
        return v.flavour_setting, "configured"
    name = AUTOPILOT_NAMES.get(v.autopilot if v.autopilot is not None else -1, str(v.autopilot))
    why = f"HEARTBEAT.autopilot = {name}"
    if v.uid is not None:
        sw = v.flight_sw_version
        why += (
            f", AUTOPILOT_VERSION sw {sw >> 24 & 0xFF}.{sw >> 16 & 0xFF}.{sw >> 8 & 0xFF}, COMMAND_INT "
            f"{'yes' if v.capabilities & MAV_PROTOCOL_CAPABILITY_COMMAND_INT else 'no'}"
        )
    else:
        why += ", no AUTOPILOT_VERSION"
    if v.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot", why
    if v.autopilot == MAV_AUTOPILOT_PX4:
        return "px4", why
    return "generic", why
