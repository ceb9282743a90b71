"""The default adapter: raw MAVLink through our own link and pymavlink's codec.

PX4 and ArduPilot agree on the messages but not on the rules, so the differences live in a
:class:`AutopilotFlavour`, chosen from HEARTBEAT.autopilot:

* mode numbers: PX4 packs (main, sub) into custom_mode bits 16-31; ArduCopter numbers its modes;
* following external setpoints: PX4's OFFBOARD can only be entered while a setpoint stream is
  already arriving; ArduCopter's GUIDED is entered first and then accepts setpoints;
* take-off: PX4's NAV_TAKEOFF takes an AMSL altitude (param 7) in any mode and climbs in
  AUTO.TAKEOFF; ArduCopter needs GUIDED and armed and takes the altitude above home; a *generic*
  autopilot (HEARTBEAT.autopilot GENERIC: MAVSDK's server plugins, home-grown stacks) gets
  COMMAND_INT with an explicit MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, and if it refuses COMMAND_INT,
  COMMAND_LONG with the altitude above home -- misread as AMSL that is below the ground and the
  vehicle does not climb, the safe way to be wrong.  Every take-off is watched by the guard
  (:mod:`vehicles.adapters.takeoff_guard`) whatever the flavour;
* telemetry rates: both take SET_MESSAGE_INTERVAL; older ArduPilot only REQUEST_DATA_STREAM, so
  that is the fallback when the command is unsupported or unanswered (MAVSDK #2823).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from vehicles.adapters.base import AdapterError, Vehicle
from vehicles.commands import CommandError, CommandTimeout, CommandUnsupported, Requester
from vehicles.frames import Point, RegionFrame
from vehicles.link import MavLink
from vehicles.state import VehicleState, choose_flavour

log = logging.getLogger("gcs.adapter")

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
INT32_MAX = 2**31 - 1  # COMMAND_INT x/y "not given"
POSITION_ONLY = 0b0000_1111_1111_1000  # ignore velocity, acceleration, yaw and yaw rate (type_mask)

# Messages the mission reads, and the rate factor relative to telemetry_hz.
STREAMS = {
    33: 1.0,  # GLOBAL_POSITION_INT
    32: 1.0,  # LOCAL_POSITION_NED
    245: 0.2,  # EXTENDED_SYS_STATE
    1: 0.2,  # SYS_STATUS
    24: 0.2,  # GPS_RAW_INT
    242: 0.1,  # HOME_POSITION
}
# Streams an autopilot sends by default that the mission never reads: ATTITUDE, VFR_HUD, SYSTEM_TIME,
# POSITION_TARGET_LOCAL_NED, POSITION_TARGET_GLOBAL_INT (stopped only with gcs.unread_streams = "off").
UNREAD_STREAMS = (30, 74, 2, 85, 87)
STOP_STREAM = -1  # SET_MESSAGE_INTERVAL's "disable this message"
MAV_DATA_STREAM_ALL = 0
AUTOPILOT_VERSION_ID = 148


@dataclass(frozen=True)
class AutopilotFlavour:
    name: str
    modes: dict[str, int]  # mode name -> custom_mode as the HEARTBEAT reports it
    offboard_needs_stream: bool
    takeoff_needs_guided: bool
    takeoff_amsl: bool
    takeoff_command_int: bool = False  # COMMAND_INT with an explicit relative frame first

    def mode_params(self, mode: str) -> tuple[float, float, float]:
        """DO_SET_MODE params 1-3 for ``mode``."""
        custom = self.modes[mode]
        if self.px4_modes:
            return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom, 0

    @property
    def px4_modes(self) -> bool:
        """Whether custom_mode packs PX4's (main, sub) modes (PX4 and the generic stacks do)."""
        return self.name != "ardupilot"

    def mode_of(self, custom_mode: int) -> str | None:
        if self.px4_modes:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            if main == 6:
                return "offboard"
            custom_mode = (sub << 24) | (main << 16)
        for name, value in self.modes.items():
            if value == custom_mode:
                return name
        return None


def _px4(main: int, sub: int = 0) -> int:
    return (sub << 24) | (main << 16)


PX4 = AutopilotFlavour(
    "px4",
    {"offboard": _px4(6), "hold": _px4(4, 3), "land": _px4(4, 6), "rtl": _px4(4, 5), "takeoff": _px4(4, 2)},
    offboard_needs_stream=True,
    takeoff_needs_guided=False,
    takeoff_amsl=True,
)
ARDUCOPTER = AutopilotFlavour(
    "ardupilot",
    {"offboard": 4, "hold": 5, "land": 9, "rtl": 6, "brake": 17},  # GUIDED, LOITER, LAND, RTL, BRAKE
    offboard_needs_stream=False,
    takeoff_needs_guided=True,
    takeoff_amsl=False,
)
GENERIC = AutopilotFlavour(
    "generic",
    dict(PX4.modes),
    offboard_needs_stream=True,
    takeoff_needs_guided=False,
    takeoff_amsl=False,
    takeoff_command_int=True,
)
FLAVOURS = {"px4": PX4, "ardupilot": ARDUCOPTER, "generic": GENERIC}


class PymavlinkVehicle(Vehicle):
    """A vehicle flown with raw MAVLink commands and setpoints over the shared link."""

    name = "pymavlink"

    def __init__(self, state: VehicleState, frame: RegionFrame, link: MavLink, requester: Requester,
                 global_frame: bool = False) -> None:
        super().__init__(state, frame, global_frame)
        self.link, self.req = link, requester
        self.flavour = FLAVOURS[state.flavour]
        self.setpoints_sent = 0

    # ------------------------------------------------------------ telemetry
    async def prepare(self, telemetry_hz: float, stop_unread: bool = False) -> None:
        try:
            for msg_id, factor in STREAMS.items():
                interval_us = 1e6 / (telemetry_hz * factor)
                await self.req.command_long(self.sysid, MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us))
        except (CommandUnsupported, CommandTimeout) as exc:
            log.info("sysid %d: SET_MESSAGE_INTERVAL failed (%s); falling back to REQUEST_DATA_STREAM",
                     self.sysid, exc)
            d = self.link.dialect
            self.link.send(self.sysid, d.MAVLink_request_data_stream_message(
                self.sysid, 1, MAV_DATA_STREAM_ALL, round(telemetry_hz), 1))
        else:
            if stop_unread:
                await self._stop_unread()
        try:
            await self.req.request_message(self.sysid, AUTOPILOT_VERSION_ID, "AUTOPILOT_VERSION")
        except CommandError as exc:
            log.info("sysid %d: no AUTOPILOT_VERSION (%s)", self.sysid, exc)
        name, why = choose_flavour(self.state)
        self.flavour = FLAVOURS[name]
        log.warning("sysid %d: flavour %s (%s: %s)", self.sysid, name, self.state.flavour_setting, why)

    async def _stop_unread(self) -> None:
        """Ask the vehicle to stop what the mission never reads; a refusal only costs bandwidth."""
        stopped = []
        for msg_id in UNREAD_STREAMS:
            try:
                await self.req.command_long(self.sysid, MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, STOP_STREAM))
            except CommandError as exc:
                log.info("sysid %d: stream %d not stopped (%s)", self.sysid, msg_id, exc)
            else:
                stopped.append(msg_id)
        log.info("sysid %d: unread streams stopped: %s", self.sysid, stopped)

    # ------------------------------------------------------------- commands
    async def arm(self) -> None:
        await self.req.command_long(self.sysid, MAV_CMD_COMPONENT_ARM_DISARM, (1,))

    async def disarm(self) -> None:
        await self.req.command_long(self.sysid, MAV_CMD_COMPONENT_ARM_DISARM, (0,))

    async def set_mode(self, mode: str) -> None:
        if mode not in self.flavour.modes:
            raise AdapterError(f"sysid {self.sysid}: {self.flavour.name} has no mode {mode!r}")
        await self.req.command_long(self.sysid, MAV_CMD_DO_SET_MODE, self.flavour.mode_params(mode))

    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` above home, said the way this flavour cannot misread (see the module)."""
        nan = math.nan
        if self.flavour.takeoff_needs_guided:
            await self.set_mode("offboard")
        if self.flavour.takeoff_command_int:
            try:
                await self.req.command_int(self.sysid, MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                           (nan, 0, 0, nan), INT32_MAX, INT32_MAX, float(altitude_m))
                log.info("sysid %d: take-off to %.1f m above home (COMMAND_INT, relative frame)", self.sysid,
                         altitude_m)
                return
            except CommandUnsupported:
                log.warning("sysid %d: COMMAND_INT take-off unsupported; COMMAND_LONG with %.1f m above home",
                            self.sysid, altitude_m)
        if self.flavour.takeoff_amsl:
            home_alt = self.state.home[2] if self.state.home else self.frame.origin.alt
            alt = home_alt + altitude_m
        else:
            alt = altitude_m
        log.info("sysid %d: take-off, NAV_TAKEOFF param7 = %.1f m (%s)", self.sysid, alt,
                 "AMSL" if self.flavour.takeoff_amsl else "above home")
        await self.req.command_long(self.sysid, MAV_CMD_NAV_TAKEOFF, (nan, 0, 0, nan, nan, nan, alt))

    async def stop_climb(self) -> None:
        """The take-off guard tripped: stop where it is (PX4 HOLD, ArduCopter BRAKE) before the mission
        brings it down to its layer."""
        await self.set_mode("brake" if "brake" in self.flavour.modes else "hold")

    async def land(self) -> None:
        nan = math.nan
        try:
            await self.req.command_long(self.sysid, MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan))
        except (CommandUnsupported, CommandTimeout) as exc:
            # MAVSDK 4.1's ActionServer neither answers nor reports NAV_LAND; its LAND mode works.
            log.warning("sysid %d: NAV_LAND failed (%s); switching to the land mode instead", self.sysid, exc)
            await self.set_mode("land")

    async def return_to_launch(self) -> None:
        try:
            await self.req.command_long(self.sysid, MAV_CMD_NAV_RETURN_TO_LAUNCH)
        except (CommandUnsupported, CommandTimeout) as exc:
            log.warning("sysid %d: NAV_RETURN_TO_LAUNCH failed (%s); switching to the RTL mode instead",
                        self.sysid, exc)
            await self.set_mode("rtl")

    def in_offboard(self) -> bool:
        return self.flavour.mode_of(self.state.custom_mode) == "offboard"

    def mode_name(self) -> str:
        return self.flavour.mode_of(self.state.custom_mode) or f"custom {self.state.custom_mode:#x}"

    # ------------------------------------------------------------- setpoints
    def setpoint_message(self, p: Point) -> Any | None:
        d = self.link.dialect
        boot = self.state.time_boot_ms & 0xFFFFFFFF
        if self.global_frame:
            lat, lon, _ = self.frame.to_geodetic(p)
            rel = self.frame.relative_altitude(self.state, p)
            return d.MAVLink_set_position_target_global_int_message(
                boot, self.sysid, 1, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY,
                round(lat * 1e7), round(lon * 1e7), rel, 0, 0, 0, 0, 0, 0, 0, 0)
        ned = self.frame.to_local_ned(self.state, p)
        if ned is None:
            return None
        return d.MAVLink_set_position_target_local_ned_message(
            boot, self.sysid, 1, MAV_FRAME_LOCAL_NED, POSITION_ONLY, *ned, 0, 0, 0, 0, 0, 0, 0, 0)

    def goto(self, p: Point) -> bool:
        msg = self.setpoint_message(p)
        if msg is None:
            return False
        sent = self.link.send(self.sysid, msg)
        self.setpoints_sent += sent
        return sent
