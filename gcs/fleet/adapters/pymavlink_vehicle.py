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
  (:mod:`gcs.fleet.adapters.takeoff_guard`) whatever the flavour;
* telemetry rates: both take SET_MESSAGE_INTERVAL; older ArduPilot only REQUEST_DATA_STREAM, so
  that is the fallback when the command is unsupported or unanswered (MAVSDK #2823).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.frames import Point, RegionFrame
from gcs.fleet.speeds import Speeds, vehicle_speeds
from gcs.fleet.state import MAV_PROTOCOL_CAPABILITY_COMMAND_INT, VehicleState, choose_flavour
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import CommandError, CommandTimeout, CommandUnsupported, Requester
from vehicles.protocols.telemetry_rates import request_streams
from vehicles.protocols.telemetry_rates import stop_unread as stop_unread_streams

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


# Where MAVLink documents NaN as "unchanged / use the current value" and PX4 reads it so (a 0 there would be
# a yaw to north, or the position 0 N 0 E): NAV_TAKEOFF and NAV_LAND params 4 (yaw), 5, 6 (latitude,
# longitude) and NAV_LAND 7 (ground altitude).  ArduCopter documents none: 4.0 aborts on a NaN in param 5 or
# 6 of any COMMAND_LONG, so it gets zeros (it reads neither).
PX4_NAN_PARAMS = frozenset(
    {
        (MAV_CMD_NAV_TAKEOFF, 4),
        (MAV_CMD_NAV_TAKEOFF, 5),
        (MAV_CMD_NAV_TAKEOFF, 6),
        (MAV_CMD_NAV_LAND, 4),
        (MAV_CMD_NAV_LAND, 5),
        (MAV_CMD_NAV_LAND, 6),
        (MAV_CMD_NAV_LAND, 7),
    }
)
MAVLINK_MSG_ID_SET_MODE = 11  # ArduPilot answers SET_MODE with a COMMAND_ACK for this "command"


@dataclass(frozen=True)
class AutopilotFlavour:
    name: str
    modes: dict[str, int]  # mode name -> custom_mode as the HEARTBEAT reports it
    offboard_needs_stream: bool
    takeoff_needs_guided: bool
    takeoff_amsl: bool
    takeoff_command_int: bool = False  # COMMAND_INT with an explicit relative frame first
    nan_params: frozenset[tuple[int, int]] = frozenset()  # (command, param 1..7) where NaN means unchanged

    def unset(self, command: int, param: int) -> float:
        """The value of a parameter the GCS leaves to the vehicle: NaN where documented as such, else 0."""
        return math.nan if (command, param) in self.nan_params else 0.0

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
    nan_params=PX4_NAN_PARAMS,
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
    nan_params=PX4_NAN_PARAMS,
)
FLAVOURS = {"px4": PX4, "ardupilot": ARDUCOPTER, "generic": GENERIC}


class PymavlinkVehicle(Vehicle):
    """A vehicle flown with raw MAVLink commands and setpoints over the shared link."""

    name = "pymavlink"

    def __init__(
        self,
        state: VehicleState,
        frame: RegionFrame,
        link: MavLink,
        requester: Requester,
        global_frame: bool = False,
    ) -> None:
        super().__init__(state, frame, global_frame)
        self.link, self.req = link, requester
        self.flavour = FLAVOURS[state.flavour]
        self.setpoints_sent = 0
        self.setpoints_refused = 0  # non-finite setpoints never sent
        self.mode_by_message = (
            False  # DO_SET_MODE unsupported here (ArduCopter 3.5): the SET_MODE message instead
        )

    # ------------------------------------------------------------ telemetry
    async def prepare(self, telemetry_hz: float, stop_unread: bool = False) -> None:
        how = await request_streams(self.req, self.sysid, telemetry_hz)
        if stop_unread and how == "interval":
            log.info(
                "sysid %d: unread streams stopped: %s",
                self.sysid,
                await stop_unread_streams(self.req, self.sysid),
            )
        try:
            await self.req.autopilot_version(self.sysid)
        except CommandError as exc:
            log.info("sysid %d: no AUTOPILOT_VERSION (%s)", self.sysid, exc)
        name, why = choose_flavour(self.state)
        self.flavour = FLAVOURS[name]
        log.warning("sysid %d: flavour %s (%s: %s)", self.sysid, name, self.state.flavour_setting, why)

    # ------------------------------------------------------------- commands
    async def arm(self) -> None:
        await self.req.command_long(self.sysid, MAV_CMD_COMPONENT_ARM_DISARM, (1,))

    async def disarm(self) -> None:
        await self.req.command_long(self.sysid, MAV_CMD_COMPONENT_ARM_DISARM, (0,))

    async def guided_speeds(self, wanted: dict[str, float | None]) -> Speeds:
        return await vehicle_speeds(self.req, self.sysid, self.flavour.name, wanted, self.req.timeout_s)

    async def prepare_takeoff(self) -> None:
        if self.flavour.takeoff_needs_guided and not self.in_offboard():
            await self.set_mode("offboard")

    async def set_mode(self, mode: str) -> None:
        if mode not in self.flavour.modes:
            raise AdapterError(f"sysid {self.sysid}: {self.flavour.name} has no mode {mode!r}")
        if not self.mode_by_message:
            try:
                await self.req.command_long(self.sysid, MAV_CMD_DO_SET_MODE, self.flavour.mode_params(mode))
                return
            except CommandUnsupported:
                if self.flavour.name != "ardupilot":
                    raise
                log.info("sysid %d: DO_SET_MODE unsupported; the SET_MODE message instead", self.sysid)
        d = self.link.dialect
        msg = d.MAVLink_set_mode_message(
            self.sysid, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.flavour.modes[mode]
        )
        await self.req.acknowledged(self.sysid, msg, MAVLINK_MSG_ID_SET_MODE)
        self.mode_by_message = True

    def _command_int_declared(self) -> bool:
        """Whether the vehicle may take COMMAND_INT: unknown (no AUTOPILOT_VERSION) counts as yes, to be tried."""
        s = self.state
        return s.uid is None or bool(s.capabilities & MAV_PROTOCOL_CAPABILITY_COMMAND_INT)

    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` above home, said the way this flavour cannot misread (see the module)."""
        f = self.flavour
        if f.takeoff_needs_guided and not self.in_offboard():
            await self.set_mode("offboard")
        if f.takeoff_command_int and self._command_int_declared():
            try:
                await self.req.command_int(
                    self.sysid,
                    MAV_CMD_NAV_TAKEOFF,
                    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    (0.0, 0.0, 0.0, f.unset(MAV_CMD_NAV_TAKEOFF, 4)),
                    INT32_MAX,
                    INT32_MAX,
                    float(altitude_m),
                    nan_ok=f.nan_params,
                )
                log.info(
                    "sysid %d: take-off to %.1f m above home (COMMAND_INT, relative frame)",
                    self.sysid,
                    altitude_m,
                )
                return
            except (CommandUnsupported, CommandTimeout) as exc:  # unanswered in one encoding: the other one
                log.warning(
                    "sysid %d: COMMAND_INT take-off %s; COMMAND_LONG with %.1f m above home",
                    self.sysid,
                    "unsupported" if isinstance(exc, CommandUnsupported) else "unanswered",
                    altitude_m,
                )
        if f.takeoff_amsl:
            home_alt = self.state.home[2] if self.state.home else self.frame.origin.alt
            alt = home_alt + altitude_m
        else:
            alt = altitude_m
        log.info(
            "sysid %d: take-off, NAV_TAKEOFF param7 = %.1f m (%s)",
            self.sysid,
            alt,
            "AMSL" if f.takeoff_amsl else "above home",
        )
        cmd = MAV_CMD_NAV_TAKEOFF
        await self.req.command_long(
            self.sysid,
            cmd,
            (0, 0, 0, f.unset(cmd, 4), f.unset(cmd, 5), f.unset(cmd, 6), alt),
            nan_ok=f.nan_params,
        )

    async def stop_climb(self) -> None:
        """The take-off guard tripped: stop where it is (PX4 HOLD, ArduCopter BRAKE) before the mission
        brings it down to its layer."""
        await self.set_mode("brake" if "brake" in self.flavour.modes else "hold")

    async def land(self) -> None:
        f, cmd = self.flavour, MAV_CMD_NAV_LAND
        try:
            await self.req.command_long(
                self.sysid, cmd, (0, 0, 0, *(f.unset(cmd, i) for i in (4, 5, 6, 7))), nan_ok=f.nan_params
            )
        except (CommandUnsupported, CommandTimeout) as exc:
            # MAVSDK 4.1's ActionServer neither answers nor reports NAV_LAND; its LAND mode works.
            log.warning("sysid %d: NAV_LAND failed (%s); switching to the land mode instead", self.sysid, exc)
            await self.set_mode("land")

    async def return_to_launch(self) -> None:
        try:
            await self.req.command_long(self.sysid, MAV_CMD_NAV_RETURN_TO_LAUNCH)
        except (CommandUnsupported, CommandTimeout) as exc:
            log.warning(
                "sysid %d: NAV_RETURN_TO_LAUNCH failed (%s); switching to the RTL mode instead",
                self.sysid,
                exc,
            )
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
                boot,
                self.sysid,
                1,
                MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                POSITION_ONLY,
                round(lat * 1e7),
                round(lon * 1e7),
                rel,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        ned = self.frame.to_local_ned(self.state, p)
        if ned is None:
            return None
        return d.MAVLink_set_position_target_local_ned_message(
            boot, self.sysid, 1, MAV_FRAME_LOCAL_NED, POSITION_ONLY, *ned, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def goto(self, p: Point) -> bool:
        if not all(
            math.isfinite(c) for c in p
        ):  # never a NaN into the vehicle's arithmetic (ArduCopter aborts)
            self.setpoints_refused += 1
            return False
        msg = self.setpoint_message(p)
        if msg is None:
            return False
        sent = self.link.send(self.sysid, msg)
        self.setpoints_sent += sent
        return sent
