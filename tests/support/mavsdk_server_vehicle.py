"""A test vehicle whose MAVLink side we did not write: MAVSDK 4.x's autopilot-side server plugins.

Why: our emulator speaks MAVLink the way we understood PX4; a GCS tested only against it learns
our misunderstandings.  Here every byte on the wire is produced and parsed by MAVSDK (C++), as in
a vehicle built on ``mavsdk.asyncio`` with ``ComponentType.AUTOPILOT``: HEARTBEAT with
``autopilot = MAV_AUTOPILOT_GENERIC`` and PX4 custom modes (ActionServer), telemetry from
TelemetryServer (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, HOME_POSITION, SYS_STATUS,
EXTENDED_SYS_STATE, GPS_RAW_INT, BATTERY_STATUS, and SYSTEM_TIME with ``time_boot_ms = 0`` from
``publish_unix_epoch_time``), parameters from ParamServer.  Only the physics is ours: a point
that flies toward its goal at bounded speeds, in real time.

``python tests/support/mavsdk_server_vehicle.py --count 3 --gcs 127.0.0.1:PORT --truth PATH`` runs N
vehicles (one Mavsdk instance each, sysids 1..N) until SIGINT/SIGTERM; ``--truth`` writes the
true states in the emulator's truth-log shape.  It prints ``ready`` once all are publishing.

The gaps of the server plugins met on the way (worked around here only, written down in
docs/open-world.md): see :data:`GAPS`.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from vehicles.geodesy import Origin, local_to_global

GAPS = {
    "offboard": "no server plugin receives SET_POSITION_TARGET_*: read with MavlinkDirectServer.subscribe_message",
    "takeoff_altitude": "ActionServer.subscribe_takeoff reports a bool, not the altitude: NAV_TAKEOFF is taken "
    "with MavlinkDirectServer.subscribe_command and acknowledged by hand",
    "land_detect": "nothing lands or disarms by itself: the vehicle reports landed state and disarms in code",
    "armed_echo": "ActionServer.set_armed_state is delivered again on subscribe_arm_disarm as a forced "
    "arm/disarm: the vehicle ignores arm events that change nothing",
    "internal_modes": "modes reached by the vehicle itself (HOLD after take-off) must be set with "
    "set_flight_mode_internal, else the HEARTBEAT keeps the last commanded mode",
}

ORIGIN = Origin(47.397742, 8.545594, 488.0)  # config/demo.toml
HZ = 20.0
# the demo vehicle's limits (config/demo.toml [vehicle]: PX4's largest MPC_Z_VEL_MAX_UP/DN): a real-time test flight
# spends its time climbing and descending
SPEED_XY, SPEED_UP, SPEED_DOWN, LAND_SPEED = 12.0, 8.0, 4.0, 2.0
OFFBOARD_LOSS_S = 3.0


@dataclass
class Body:
    """The physics of one vehicle, ENU around the field origin; nothing MAVLink here."""

    sysid: int
    home: tuple[float, float, float]
    pos: list[float] = field(default_factory=list)
    vel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    armed: bool = False
    mode: str = "HOLD"  # HOLD, TAKEOFF, OFFBOARD, LAND, RTL
    goal: tuple[float, float, float] | None = None
    setpoint_at: float = -math.inf
    landed_at: float | None = None

    def __post_init__(self) -> None:
        self.pos = list(self.home)

    @property
    def in_air(self) -> bool:
        return self.pos[2] > 0.05

    def step(self, dt: float, now: float) -> None:
        if not self.armed:
            self.vel = [0.0, 0.0, 0.0]
            return
        if self.mode == "OFFBOARD" and now - self.setpoint_at > OFFBOARD_LOSS_S:
            self.mode, self.goal = "HOLD", tuple(self.pos)
        if self.mode == "LAND":
            target = (self.pos[0], self.pos[1], -1.0)
        elif self.mode == "RTL":
            target = (
                (self.home[0], self.home[1], self.pos[2])
                if math.dist(self.pos[:2], self.home[:2]) > 1
                else (self.home[0], self.home[1], -1.0)
            )
        else:
            target = self.goal or tuple(self.pos)
        d = [t - p for t, p in zip(target, self.pos)]
        h = math.hypot(d[0], d[1])
        vh = min(SPEED_XY, h)
        vx, vy = (d[0] / h * vh, d[1] / h * vh) if h > 1e-6 else (0.0, 0.0)
        down = LAND_SPEED if self.mode in ("LAND", "RTL") and self.pos[2] < 10 else SPEED_DOWN
        vz = max(-down, min(SPEED_UP, d[2]))
        self.vel = [vx, vy, vz]
        self.pos = [self.pos[0] + vx * dt, self.pos[1] + vy * dt, max(0.0, self.pos[2] + vz * dt)]
        if self.mode == "TAKEOFF" and self.goal and abs(self.pos[2] - self.goal[2]) < 0.2:
            self.mode = "HOLD"
        if self.mode in ("LAND", "RTL") and not self.in_air:
            self.landed_at = self.landed_at if self.landed_at is not None else now
            if now - self.landed_at > 1.0:
                self.armed, self.mode, self.landed_at = False, "HOLD", None


class ServerVehicle:
    """One Body behind one MAVSDK instance with the autopilot-side plugins."""

    def __init__(self, body: Body, gcs: str) -> None:
        self.body, self.gcs = body, gcs
        self.t0 = time.monotonic()
        self.commands: dict[str, int] = {}

    async def start(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action_server import ActionServerAsync
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        from mavsdk.asyncio.plugins.param_server import ParamServerAsync
        from mavsdk.asyncio.plugins.telemetry_server import TelemetryServerAsync
        from mavsdk.plugins.action_server import AllowableFlightModes

        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        cfg.system_id = self.body.sysid
        self.sdk = Mavsdk(cfg)
        await self.sdk.add_any_connection(f"udpout://{self.gcs}")
        comp = await self.sdk.server_component()
        self.telemetry = TelemetryServerAsync(comp)
        self.action = ActionServerAsync(comp)
        self.params = ParamServerAsync(comp)
        self.direct = MavlinkDirectServerAsync(comp)
        await self.params.provide_param_float("MIS_TAKEOFF_ALT", 2.5)
        await self.action.set_armable(True, True)
        await self.action.set_disarmable(True, True)
        await self.action.set_allow_takeoff(True)
        await self.action.set_allowable_flight_modes(
            AllowableFlightModes(True, True, True, True, True, True, True)
        )

    def _ack(self, msg, result: int) -> None:
        from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

        fields = json.loads(msg.fields_json)
        ack = {
            "command": fields["command"],
            "result": result,
            "progress": 0,
            "result_param2": 0,
            "target_system": msg.system_id,
            "target_component": msg.component_id,
        }
        self.direct._plugin.send_message(
            MavlinkMessage(
                "COMMAND_ACK", self.body.sysid, 1, msg.system_id, msg.component_id, json.dumps(ack)
            )
        )

    async def takeoffs(self) -> None:
        """NAV_TAKEOFF by hand: COMMAND_INT honours its frame; COMMAND_LONG's param 7 is read as relative."""
        async for msg in self.direct.subscribe_command(22):
            f = json.loads(msg.fields_json)
            b = self.body
            self.commands[msg.message_name] = self.commands.get(msg.message_name, 0) + 1
            if msg.message_name == "COMMAND_INT":
                alt = float(f["z"]) if int(f["frame"]) in (3, 6) else float(f["z"]) - b.home[2] - ORIGIN.alt
            else:
                alt = float(f["param7"])  # what the vehicle did: relative, whoever sent it
            if not b.armed or not math.isfinite(alt) or alt <= 0:
                self._ack(msg, 2)  # DENIED
                continue
            b.goal, b.mode = (b.pos[0], b.pos[1], alt), "TAKEOFF"
            await self._report_mode()
            self._ack(msg, 0)

    async def arming(self) -> None:
        async for _result, arm in self.action.subscribe_arm_disarm():
            b = self.body
            if arm.arm == b.armed:
                continue  # set_armed_state comes back here as a forced arm/disarm: not a command (gap)
            if arm.arm:
                b.armed, b.mode, b.goal = True, "HOLD", tuple(b.pos)
            elif not b.in_air or arm.force:
                b.armed = False

    async def modes(self) -> None:
        from mavsdk.plugins.action_server import FlightMode

        names = {
            FlightMode.OFFBOARD: "OFFBOARD",
            FlightMode.HOLD: "HOLD",
            FlightMode.LAND: "LAND",
            FlightMode.RETURN_TO_LAUNCH: "RTL",
        }
        async for _result, mode in self.action.subscribe_flight_mode_change():
            b = self.body
            name = names.get(mode)
            if name == "HOLD":
                b.goal = tuple(b.pos)
            if name is not None:
                b.mode = name

    async def landings(self) -> None:
        async for _result, _ in self.action.subscribe_land():
            self.body.mode = "LAND"

    async def setpoints(self) -> None:
        async for msg in self.direct.subscribe_message("SET_POSITION_TARGET_LOCAL_NED"):
            f = json.loads(msg.fields_json)
            if int(f.get("target_system", 0)) not in (0, self.body.sysid):
                continue
            h = self.body.home  # the local NED origin is this vehicle's home
            self.body.goal = (h[0] + float(f["y"]), h[1] + float(f["x"]), h[2] - float(f["z"]))
            self.body.setpoint_at = time.monotonic()

    async def _report_mode(self) -> None:
        from mavsdk.plugins.action_server import FlightMode

        modes = {
            "HOLD": FlightMode.HOLD,
            "TAKEOFF": FlightMode.TAKEOFF,
            "OFFBOARD": FlightMode.OFFBOARD,
            "LAND": FlightMode.LAND,
            "RTL": FlightMode.RETURN_TO_LAUNCH,
        }
        await self.action.set_flight_mode_internal(modes[self.body.mode])

    def publish(self, now: float, slow: bool) -> None:
        from mavsdk.plugins.telemetry_server import (
            Battery,
            FixType,
            GpsInfo,
            Heading,
            LandedState,
            Position,
            PositionNed,
            PositionVelocityNed,
            RawGps,
            VelocityNed,
            VtolState,
        )

        b, ts = self.body, self.telemetry._plugin
        lat, lon, alt = (float(c) for c in local_to_global(ORIGIN, *b.pos))
        rel = b.pos[2] - b.home[2]
        vel = VelocityNed(b.vel[1], b.vel[0], -b.vel[2])
        ts.publish_position(Position(lat, lon, alt, rel), vel, Heading(0.0))
        ts.publish_position_velocity_ned(
            PositionVelocityNed(
                PositionNed(b.pos[1] - b.home[1], b.pos[0] - b.home[0], -(b.pos[2] - b.home[2])), vel
            )
        )
        if slow:
            hlat, hlon, halt = (float(c) for c in local_to_global(ORIGIN, *b.home))
            ts.publish_home(Position(hlat, hlon, halt, 0.0))
            landed = LandedState.IN_AIR if b.in_air else LandedState.ON_GROUND
            ts.publish_extended_sys_state(VtolState.UNDEFINED, landed)
            battery = Battery(16.0, 0.9)  # a fraction, whatever the name says: MAVSDK sends it times 100
            ts.publish_sys_status(battery, True, True, True, True, True)
            ts.publish_battery(battery)
            ts.publish_raw_gps(
                RawGps(int(now * 1e6), lat, lon, alt, 0.8, 1.2, 0.0, 0.0), GpsInfo(12, FixType.FIX_3D)
            )
            ts.publish_unix_epoch_time(int(time.time() * 1e6))  # SYSTEM_TIME, time_boot_ms = 0


async def run(count: int, gcs: str, truth: Path | None, spacing: float) -> None:
    bodies = [Body(i + 1, (180.0 + spacing * i, 180.0, 0.0)) for i in range(count)]
    vehicles = [ServerVehicle(b, gcs) for b in bodies]
    for v in vehicles:
        await v.start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    out = truth.open("w") if truth else None
    if out:
        out.write(
            json.dumps(
                {
                    "header": {
                        "origin": vars(ORIGIN),
                        "sysids": [b.sysid for b in bodies],
                        "source": "mavsdk-server test vehicles",
                    }
                }
            )
            + "\n"
        )
    print("mavsdk_server_vehicle: ready:", count, "vehicles ->", gcs, flush=True)

    async def physics() -> None:
        tick, t0, last_modes = 0, time.monotonic(), {}
        while not stop.is_set():
            tick += 1
            await asyncio.sleep(max(0.0, t0 + tick / HZ - time.monotonic()))  # pacing: the physics tick
            now = time.monotonic()
            for v in vehicles:
                before = v.body.mode, v.body.armed
                v.body.step(1.0 / HZ, now)
                if (v.body.mode, v.body.armed) != before:
                    if v.body.armed != before[1]:
                        await v.action.set_armed_state(v.body.armed)
                    await v._report_mode()
                if tick % 2 == 0:
                    v.publish(now, slow=tick % 10 == 0)
            if out:
                out.write(
                    json.dumps(
                        {
                            "tick": tick,
                            "t": round(now - t0, 3),
                            "wall": round(time.time(), 3),
                            "vehicles": [
                                {
                                    "sysid": b.sysid,
                                    "pos": [round(c, 3) for c in b.pos],
                                    "armed": b.armed,
                                    "mode": b.mode,
                                }
                                for b in bodies
                            ],
                        }
                    )
                    + "\n"
                )
                if tick % 20 == 0:
                    out.flush()
            last_modes.clear()

    try:
        async with asyncio.TaskGroup() as tg:
            jobs = [tg.create_task(physics())]
            for v in vehicles:
                jobs += [
                    tg.create_task(j)
                    for j in (v.takeoffs(), v.arming(), v.modes(), v.landings(), v.setpoints())
                ]
            await stop.wait()
            for j in jobs:
                j.cancel()
    finally:
        if out:
            out.close()
        print("mavsdk_server_vehicle: commands", {v.body.sysid: v.commands for v in vehicles}, flush=True)
        for v in vehicles:
            v.sdk.destroy()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=3)
    p.add_argument("--gcs", required=True, metavar="HOST:PORT")
    p.add_argument("--truth", type=Path)
    p.add_argument("--spacing", type=float, default=6.0)
    a = p.parse_args()
    asyncio.run(run(a.count, a.gcs, a.truth, a.spacing))
    return 0


if __name__ == "__main__":
    sys.exit(main())
