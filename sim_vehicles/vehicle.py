"""One emulated vehicle on the wire: MAVLink messages in, autopilot calls, MAVLink out.

Why this layer exists: it is the only place that knows both MAVLink and the autopilot, so the
autopilot stays a plain state machine and the link stays a plain socket.  It drops what is not
for this vehicle (target_system / target_component of another vehicle: MAVSDK and others send
every vehicle's commands to every address on a shared port), answers every command with a
COMMAND_ACK, serves PX4's parameter protocol and the mission protocol for an on-board fence
(:mod:`sim_vehicles.mission_store`; plain missions are refused), turns setpoints into goals,
and runs the telemetry streams on simulated time (:mod:`sim_vehicles.streams`).

An ArduPilot that meets a NaN where 4.0's SITL traps it dies here: it logs the floating point
exception and never sends or answers again, as the crashed autopilot process would.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from sim_vehicles import px4, telemetry
from sim_vehicles.autopilot import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    UNSUPPORTED,
    WARNING,
    Autopilot,
    Setpoint,
)
from sim_vehicles.camera import Detection
from sim_vehicles.kinematics import Goal
from sim_vehicles.mission_store import MissionStore
from sim_vehicles.streams import Schedule
from sim_vehicles.vehicle_udp import VehicleLink
from vehicles.geodesy import Origin, global_to_local, local_to_global
from vehicles.mavlink.hostport import Address
from vehicles.protocols.fence import Polygon

log = logging.getLogger("sim_vehicles.vehicle")

MAV_TYPE_GCS = 6
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_BODY_NED = 5, 6, 8
RELATIVE_FRAMES = {FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT}
GLOBAL_FRAMES = {FRAME_GLOBAL, FRAME_GLOBAL_INT} | RELATIVE_FRAMES
# POSITION_TARGET_TYPEMASK
IGN_X, IGN_Y, IGN_Z, IGN_VX, IGN_VY, IGN_VZ, IGN_YAW, IGN_YAW_RATE = 1, 2, 4, 8, 16, 32, 1024, 2048
IGN_ACC = 64 | 128 | 256
TARGET_OBS_FRAME_LOCAL_NED = 0
LANDING_TARGET_TYPE_VISION_OTHER = 3

# MAV_CMD
CMD_RTL, CMD_LAND, CMD_TAKEOFF, CMD_DO_SET_MODE, CMD_DO_REPOSITION = 20, 21, 22, 176, 192
CMD_ARM_DISARM, CMD_GET_HOME, CMD_GET_INTERVAL, CMD_SET_INTERVAL = 400, 410, 510, 511
CMD_REQUEST_MESSAGE, CMD_REQUEST_CAPABILITIES = 512, 520
MSG_SET_MODE = 11  # ArduPilot's COMMAND_ACK.command for the SET_MODE message
# fields a SET_POSITION_TARGET_* shares with its POSITION_TARGET_* echo
_ECHO_COMMON = ("coordinate_frame", "type_mask", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
ECHO_LOCAL = ("x", "y", "z", *_ECHO_COMMON)
ECHO_GLOBAL = ("lat_int", "lon_int", "alt", *_ECHO_COMMON)


@dataclass
class Command:
    """COMMAND_LONG and COMMAND_INT in one shape: params 1-7 and the sender."""

    command: int
    p: tuple[float, ...]  # params 1..7 (index 0..6); COMMAND_INT x/y already in degrees
    relative_alt: bool  # whether p[6] is above home (COMMAND_INT relative frames)
    src: tuple[int, int]
    amsl_alt: bool | None = None  # COMMAND_INT said AMSL (True); COMMAND_LONG said nothing (False)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _int(value: float) -> int:
    """A command parameter as an integer; NaN (MAVLink's "unset") and infinities are 0."""
    return int(value) if math.isfinite(value) else 0


class EmulatedVehicle:
    """A PX4 quadrotor as a ground station sees it, over one :class:`VehicleLink`."""

    def __init__(
        self,
        dialect: ModuleType,
        ap: Autopilot,
        origin: Origin,
        outs: list[Address],
        rates: dict[int, float],
        epoch0: float,
        uid: int,
    ) -> None:
        self.d = dialect
        self.ap = ap
        self.sysid = ap.sysid
        self.origin = origin
        self.epoch0 = epoch0
        self.uid = uid
        self.link = VehicleLink(dialect, ap.sysid, outs, self.handle)
        self.mav = self.link.mav
        self.now = 0.0
        self.home_geodetic = tuple(float(v) for v in local_to_global(origin, *ap.home))
        # ArduPilot's local NED frame is its EKF origin, where it booted: home; PX4's here, the fleet's origin
        home_local = ap.flavour.local_origin_at_home
        self.local_origin = ap.home.copy() if home_local else np.zeros(3)
        fleet_origin = (origin.lat, origin.lon, origin.alt)
        self.local_origin_geodetic = self.home_geodetic if home_local else fleet_origin
        self._geo_cache: tuple[float, tuple[float, float, float]] | None = None
        self.streams = Schedule(rates, ap.flavour.stream_groups)
        self.home_sent = False  # ArduPilot sends HOME_POSITION once when home is set
        self.crashed = False  # the autopilot died (ArduPilot on a NaN): silent for good
        self.handlers: dict[str, Callable[[Any], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_setpoint_global,
            "SET_MODE": self._on_set_mode,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_REQUEST_LIST": lambda m: self.missions.on_request_list(m, self._src),
            "MISSION_REQUEST_INT": lambda m: self.missions.on_request_item(m, self._src),
            "MISSION_REQUEST": lambda m: self.missions.on_request_item(m, self._src),
            "MISSION_CLEAR_ALL": lambda m: self.missions.on_clear_all(m, self._src),
            "MISSION_COUNT": lambda m: self.missions.on_count(m, self._src, self.now),
            "MISSION_ITEM_INT": lambda m: self.missions.on_item(m, self._src, self.now),
            "TIMESYNC": self._on_timesync,
        }
        self._src: tuple[int, int] = (0, 0)
        self.missions = MissionStore(self.mav, self.send, on_fence=self._fence_uploaded)

    # ------------------------------------------------------------------ helpers
    def geodetic(self, now: float) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the vehicle now; computed once per tick (pymap3d is not free)."""
        if self._geo_cache is None or self._geo_cache[0] != now:
            lat, lon, alt = local_to_global(self.origin, *self.ap.state.pos)
            self._geo_cache = (now, (float(lat), float(lon), float(alt)))
        return self._geo_cache[1]

    def unix_usec(self, now: float) -> int:
        return int((self.epoch0 + now) * 1e6)

    def send(self, msg: Any) -> None:
        if not self.crashed:
            self.link.send(msg)

    def abort(self, why: str) -> None:
        """The autopilot process dies of a floating point exception: nothing is sent or answered any more."""
        log.error("sysid %d: Floating point exception - aborting (%s)", self.sysid, why)
        self.crashed = True

    def statustext(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    # ------------------------------------------------------------------ time
    def tick(self, now: float, dt: float) -> None:
        """One world tick: :meth:`advance`, then :meth:`publish`."""
        self.advance(now, dt)
        self.publish(now)

    def advance(self, now: float, dt: float) -> None:
        """The autopilot moves to ``now``; its events go out (and ArduPilot's home, once it has one)."""
        if self.crashed:
            return
        self.now = now
        self.ap.tick(now, dt)
        self.missions.tick(now)
        self._flush_events()
        if self.ap.flavour.streams_on_request and not self.home_sent and self.ap.origin_set:
            self.home_sent = True
            for builder in (telemetry.home_position, telemetry.gps_global_origin):
                self.send(builder(self, now))

    def set_geodetic(self, now: float, lat: float, lon: float, alt: float) -> None:
        """Hand in this tick's WGS-84 position (the fleet converts all vehicles in one pymap3d call)."""
        self._geo_cache = (now, (lat, lon, alt))

    def publish(self, now: float) -> None:
        """Send every stream that is due at ``now``."""
        if self.crashed:
            return
        for msgid in self.streams.due(now):
            self._send_stream(msgid, now)

    def _send_stream(self, msgid: int, now: float) -> None:
        if msgid in telemetry.POSITION_TARGET_IDS:
            sp = self.ap.setpoint
            if (
                self.ap.mode is px4.Mode.OFFBOARD
                and sp is not None
                and sp.echo
                and (msgid == 87) == (sp.kind == "global")
            ):
                self.send(telemetry.position_target(self, now))
            return
        builder = telemetry.BUILDERS.get(msgid)
        msg = None if builder is None else builder(self, now)
        if msg is not None:
            self.send(msg)

    def _flush_events(self) -> None:
        events, self.ap.events = self.ap.events, []
        for severity, text in events:
            self.statustext(severity, text)

    def send_detections(self, detections: list[Detection], now: float) -> None:
        """One camera frame: a TARGET_RELATIVE per detection, in the vehicle's local NED frame."""
        usec = self.unix_usec(now)
        east0, north0 = float(self.local_origin[0]), float(self.local_origin[1])
        for det in detections:
            self.send(
                self.mav.target_relative_encode(
                    usec,
                    det.target,
                    TARGET_OBS_FRAME_LOCAL_NED,
                    det.y - north0,  # north
                    det.x - east0,  # east
                    0.0,  # down: targets move on the ground (local z = 0)
                    [det.std, det.std, 0.0],
                    math.nan,  # orientation is not measured
                    [0.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 0.0],
                    LANDING_TARGET_TYPE_VISION_OTHER,
                )
            )

    # ------------------------------------------------------------------ dispatch
    def _for_me(self, msg: Any) -> bool:
        """Whether a targeted message addresses this vehicle (0 = broadcast), else drop and count."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, 1):
            self.link.counters.dropped_other_system += 1
            return False
        return True

    def handle(self, msg: Any, addr: Address) -> None:
        if self.crashed or not self._for_me(msg):
            return
        handler = self.handlers.get(msg.get_type())
        if handler is None:
            return
        self._src = (msg.get_srcSystem(), msg.get_srcComponent())
        handler(msg)
        self._flush_events()

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    # ------------------------------------------------------------------ messages
    def _on_heartbeat(self, msg: Any) -> None:
        if msg.type == MAV_TYPE_GCS:
            self.ap.gcs_heartbeat(self.now, self._src[0])

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulated) clock in ns
            self.send(self.mav.timesync_encode(int(self.now * 1e9), msg.ts1))

    def _on_set_mode(self, msg: Any) -> None:
        """SET_MODE; ArduPilot answers it with a COMMAND_ACK for "command" 11: FAILED without the custom-mode
        flag, UNSUPPORTED for a mode it does not have or refuses."""
        f = self.ap.flavour
        if f.set_mode_acked and not msg.base_mode & px4.FLAG_CUSTOM_MODE_ENABLED:
            self._ack(MSG_SET_MODE, FAILED, self._src)
            return
        mode = f.decode(msg.custom_mode, packed=True)
        result = f.refused_mode if mode is None else self._mode_result(self.ap.set_mode(mode, self.now))
        if f.set_mode_acked:
            self._ack(MSG_SET_MODE, result, self._src)

    def _mode_result(self, result: int) -> int:
        """A refused mode change as the flavour reports it (ArduPilot: UNSUPPORTED)."""
        return self.ap.flavour.refused_mode if result == DENIED else result

    def _on_request_data_stream(self, msg: Any) -> None:
        """REQUEST_DATA_STREAM: ArduPilot's stream groups (no answer); PX4 has none and ignores it."""
        start = bool(msg.start_stop)
        self.streams.request_group(msg.req_stream_id, float(msg.req_message_rate), start, self.now)

    def _on_command_long(self, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        for n in self.ap.flavour.nan_fatal(msg.command):
            if math.isnan(p[n - 1]):
                self.abort(f"NaN in COMMAND_LONG {msg.command} param {n}")
                return
        self._command(Command(msg.command, p, False, self._src, amsl_alt=False))

    def _on_command_int(self, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        if msg.command in (CMD_SET_INTERVAL, CMD_GET_INTERVAL, CMD_REQUEST_MESSAGE):
            p = p[:4] + (float(msg.x), float(msg.y), msg.z)  # these carry plain numbers in x/y
        self._command(
            Command(
                msg.command,
                p,
                msg.frame in RELATIVE_FRAMES,
                self._src,
                amsl_alt=msg.frame not in RELATIVE_FRAMES,
            )
        )

    def _command(self, cmd: Command) -> None:
        try:
            result = self._execute(cmd)
        except Exception:  # a bug here must still answer, or the sender retries forever
            log.exception("sysid %d: command %d failed", self.sysid, cmd.command)
            result = FAILED
        if result is not None:
            self._ack(cmd.command, result, cmd.src)

    def _execute(self, cmd: Command) -> int | None:
        ap, p = self.ap, cmd.p
        c = cmd.command
        if c == CMD_ARM_DISARM:
            force = _int(p[1]) == FORCE_MAGIC
            return ap.arm(force) if _int(round(p[0])) == 1 else ap.disarm(force)
        if c == CMD_TAKEOFF:
            alt = p[6]
            relative = cmd.relative_alt or (cmd.amsl_alt is False and self.ap.flavour.takeoff_long_relative)
            if _finite(alt) and not relative:
                alt = alt - self.home_geodetic[2]
            return ap.takeoff(alt if _finite(alt) else None, self.now)
        if c == CMD_LAND:
            return ap.land()
        if c == CMD_RTL:
            return ap.return_to_launch()
        if c == CMD_DO_SET_MODE:
            if not _int(p[0]) & px4.FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED
            mode = self.ap.flavour.decode(_int(p[1]), _int(p[2]))
            if mode is None:
                ap.say(WARNING, f"Mode {_int(p[1])}.{_int(p[2])} not available")
                return UNSUPPORTED
            return self._mode_result(ap.set_mode(mode, self.now))
        if c == CMD_DO_REPOSITION:
            return self._reposition(cmd)
        if c == CMD_SET_INTERVAL:
            msgid, interval_us = _int(p[0]), p[1] if math.isfinite(p[1]) else 0.0
            if msgid not in telemetry.BUILDERS and msgid not in telemetry.POSITION_TARGET_IDS:
                return UNSUPPORTED
            self.streams.set_interval_us(msgid, interval_us, self.now)
            return ACCEPTED
        if c == CMD_GET_INTERVAL:
            msgid = _int(p[0])
            self._ack(c, ACCEPTED, cmd.src)
            self.send(self.mav.message_interval_encode(msgid, self.streams.interval_us(msgid)))
            return None
        if c in (CMD_REQUEST_MESSAGE, CMD_GET_HOME, CMD_REQUEST_CAPABILITIES):
            msgid = {CMD_GET_HOME: 242, CMD_REQUEST_CAPABILITIES: 148}.get(c, _int(p[0]))
            builder = telemetry.BUILDERS.get(msgid)
            if builder is None:
                return UNSUPPORTED
            msg = builder(self, self.now)
            if msg is None:  # nothing to say yet (ArduPilot's home before its EKF origin)
                return FAILED
            self._ack(c, ACCEPTED, cmd.src)
            self.send(msg)
            return None
        return UNSUPPORTED

    def _reposition(self, cmd: Command) -> int:
        """DO_REPOSITION (QGroundControl's "go to location"): fly there in HOLD, as PX4 does."""
        lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
        if not _finite(lat, lon):
            return DENIED
        x, y, _ = global_to_local(self.origin, lat, lon, self.origin.alt)
        if not _finite(alt):
            z = float(self.ap.pos[2])
        else:
            z = alt if cmd.relative_alt else alt - self.origin.alt
        target = np.array([float(x), float(y), float(z)])
        why = self.ap.current_fence().violation(target, self.ap.home)
        if why is not None:
            self.ap.say(2, f"Geofence: reposition {why}")
            return DENIED
        if not self.ap.armed or not self.ap.in_air:
            return DENIED
        self.ap.set_mode(px4.Mode.HOLD, self.now)
        self.ap.hold_at = target
        return ACCEPTED

    # ------------------------------------------------------------------ setpoints
    def _on_setpoint_local(self, msg: Any) -> None:
        if msg.coordinate_frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            self.ap.say(WARNING, f"Setpoint frame {msg.coordinate_frame} unsupported")
            return
        if self._killed_by_nan(msg, ("x", "y", "z")):
            return
        tm = msg.type_mask
        yaw_now = self.ap.state.yaw
        pos_xy = pos_z = vel_xy = None
        o = self.local_origin
        if msg.coordinate_frame == FRAME_LOCAL_NED:
            if not tm & (IGN_X | IGN_Y) and _finite(msg.x, msg.y):
                pos_xy = np.array([msg.y + o[0], msg.x + o[1]])
            if not tm & IGN_Z and _finite(msg.z):
                pos_z = -float(msg.z) + float(o[2])
        if not tm & (IGN_VX | IGN_VY) and _finite(msg.vx, msg.vy):
            if msg.coordinate_frame == FRAME_BODY_NED:  # forward/right of the nose -> east/north
                c, s = math.cos(yaw_now), math.sin(yaw_now)
                vel_xy = np.array([c * msg.vx + s * msg.vy, s * msg.vx - c * msg.vy])
            else:
                vel_xy = np.array([msg.vy, msg.vx])
        echo = {name: getattr(msg, name) for name in ECHO_LOCAL}
        self._offer(self._goal(msg, pos_xy, pos_z, vel_xy), "local", echo)

    def _on_setpoint_global(self, msg: Any) -> None:
        if msg.coordinate_frame not in GLOBAL_FRAMES:
            self.ap.say(WARNING, f"Setpoint frame {msg.coordinate_frame} unsupported")
            return
        if self._killed_by_nan(msg, ("alt",)):
            return
        tm = msg.type_mask
        pos_xy = pos_z = vel_xy = None
        if not tm & (IGN_X | IGN_Y):
            x, y, _ = global_to_local(self.origin, msg.lat_int / 1e7, msg.lon_int / 1e7, self.origin.alt)
            pos_xy = np.array([float(x), float(y)])
        if not tm & IGN_Z and _finite(msg.alt):
            pos_z = (
                float(msg.alt)
                if msg.coordinate_frame in RELATIVE_FRAMES
                else float(msg.alt) - self.origin.alt
            )
        if not tm & (IGN_VX | IGN_VY) and _finite(msg.vx, msg.vy):
            vel_xy = np.array([msg.vy, msg.vx])
        echo = {name: getattr(msg, name) for name in ECHO_GLOBAL}
        self._offer(self._goal(msg, pos_xy, pos_z, vel_xy), "global", echo)

    def _killed_by_nan(self, msg: Any, position: tuple[str, ...]) -> bool:
        """Whether a NaN in a field this GUIDED target uses killed the autopilot (ArduPilot 4.0; see abort).

        ArduPilot reads a target only in GUIDED, drops one that uses acceleration unread, and ignores a group
        of fields (position, velocity, yaw, yaw rate) when any of its type_mask bits is set."""
        ap = self.ap
        if not ap.flavour.nan_aborts or ap.mode not in (px4.Mode.OFFBOARD, px4.Mode.TAKEOFF):
            return False
        tm = msg.type_mask
        if not tm & IGN_ACC:
            return False
        groups = (
            (IGN_X | IGN_Y | IGN_Z, position),
            (IGN_VX | IGN_VY | IGN_VZ, ("vx", "vy", "vz")),
            (IGN_YAW, ("yaw",)),
            (IGN_YAW_RATE, ("yaw_rate",)),
        )
        for bits, names in groups:
            for name in names if not tm & bits else ():
                if math.isnan(getattr(msg, name)):
                    self.abort(f"NaN in {msg.get_type()} {name}")
                    return True
        return False

    @staticmethod
    def _goal(msg: Any, pos_xy: np.ndarray | None, pos_z: float | None, vel_xy: np.ndarray | None) -> Goal:
        """A SET_POSITION_TARGET_* as a goal: the horizontal part decoded by its frame's handler; the
        vertical velocity and the yaw are the same in both frames (NED: down and clockwise from north)."""
        tm = msg.type_mask
        vel_z = -float(msg.vz) if not tm & IGN_VZ and _finite(msg.vz) else None
        yaw_enu = math.pi / 2.0 - msg.yaw if not tm & IGN_YAW and _finite(msg.yaw) else None
        rate = -msg.yaw_rate if not tm & IGN_YAW_RATE and _finite(msg.yaw_rate) and yaw_enu is None else None
        return Goal(
            pos_xy=pos_xy,
            vel_xy=None if pos_xy is not None else vel_xy,
            pos_z=pos_z,
            vel_z=None if pos_z is not None else vel_z,
            yaw=yaw_enu,
            yaw_rate=rate,
        )

    def _offer(self, goal: Goal, kind: str, echo: dict[str, Any]) -> None:
        ap = self.ap
        target = None
        if goal.pos_xy is not None or goal.pos_z is not None:
            here = ap.pos
            xy = goal.pos_xy if goal.pos_xy is not None else here[:2]
            z = goal.pos_z if goal.pos_z is not None else float(here[2])
            target = np.array([xy[0], xy[1], z])
        ap.offer_setpoint(Setpoint(goal, self.now, kind, echo), target)

    # ------------------------------------------------------------------ parameters
    def _param_value(self, index: int) -> Any:
        params = self.ap.flavour.params
        spec = params[index]
        value = self.ap.flavour.encode_param(spec.kind, self.ap.params[spec.name])
        return self.mav.param_value_encode(spec.name.encode(), value, spec.kind, len(params), index)

    def _on_param_request_list(self, msg: Any) -> None:
        for i in range(len(self.ap.flavour.params)):
            self.send(self._param_value(i))

    def _on_param_request_read(self, msg: Any) -> None:
        if msg.param_index >= 0:
            index = msg.param_index if msg.param_index < len(self.ap.flavour.params) else None
        else:
            index = self.ap.flavour.param_index.get(px4.param_id(msg.param_id))
        if index is None:  # PX4 stays silent for unknown parameters; say why on STATUSTEXT
            self.ap.say(WARNING, f"Unknown parameter {px4.param_id(msg.param_id)}")
            return
        self.send(self._param_value(index))

    def _on_param_set(self, msg: Any) -> None:
        name = px4.param_id(msg.param_id)
        index = self.ap.flavour.param_index.get(name)
        if index is None:
            self.ap.say(WARNING, f"Unknown parameter {name}")
            return
        spec = self.ap.flavour.params[index]
        value = self.ap.flavour.decode_param(spec.kind, msg.param_value)
        slack = 1e-6 * max(1.0, abs(spec.low), abs(spec.high))  # the value came as a float32
        ok = (
            name not in px4.READ_ONLY
            and math.isfinite(value)
            and spec.low - slack <= value <= spec.high + slack
            and (spec.allowed is None or int(value) in spec.allowed)
        )
        if ok:
            self.ap.params[name] = float(int(value)) if spec.kind == px4.INT32 else value
        else:
            self.ap.say(WARNING, f"{name}: {value:g} refused ({spec.low:g}..{spec.high:g})")
        self.send(self._param_value(index))  # the value now in force, changed or not

    # ------------------------------------------------------------------ missions
    def _fence_uploaded(self, polygons: list[Polygon]) -> None:
        """A FENCE mission was accepted: enforce it in the local frame from now on (empty = back to the config's)."""
        local = []
        for poly in polygons:
            lat, lon = np.array(poly.vertices).T
            east, north, _ = global_to_local(self.origin, lat, lon, self.origin.alt)
            local.append(
                Polygon(tuple(zip(np.atleast_1d(north).tolist(), np.atleast_1d(east).tolist(), strict=True)))
            )
        self.ap.fence_polygons = tuple(local)
        self.ap.say(
            6, f"Geofence: {len(local)} polygon(s) uploaded" if local else "Geofence: uploaded fence cleared"
        )
