"""The MAVSDK adapter (MAVSDK-Python 4.x native API), for PX4 users who trust MAVSDK's command logic.

By default (``[gcs] mavsdk_url = "raw://"``) MAVSDK is fed from our own link through MAVSDK 4.x's
raw connection -- every frame the link accepts from a vehicle is passed in
(``pass_received_raw_bytes``), and every frame MAVSDK wants to send is routed by its
``target_system`` to that vehicle's learnt address (``subscribe_raw_bytes_to_be_sent``) -- so one
``--udp`` port serves both adapters, with the link's sysid-hijack protection, tlog and counters
in front of MAVSDK too.  Any other URL (``udpin://127.0.0.1:14551``) makes MAVSDK open its own
connection, as before; the vehicles must then send to it as a second output.  Either way the GCS's
own link keeps the state, the watchdog, the records and the detections (MAVSDK knows nothing of
the project dialect), while arming, take-off, modes, setpoints and landing go through MAVSDK's
Action and Offboard plugins.

One :class:`MavsdkHub` (one ``Mavsdk`` instance, one connection) serves every MAVSDK vehicle; each
adapter picks its ``System`` by sysid.  MAVSDK's Offboard re-sends the last setpoint at 20 Hz from
its own thread (MAVSDK-Python #374, #741); since our stream must stop when it expires,
:meth:`MavsdkVehicle.setpoints_stopped` stops Offboard explicitly (the vehicle holds).
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.frames import Point, RegionFrame
from gcs.fleet.state import VehicleState

log = logging.getLogger("gcs.mavsdk")

PX4_OFFBOARD_MAIN = 6


RAW_URL = "raw://"


class MavsdkHub:
    """One MAVSDK instance and connection shared by all MAVSDK vehicles."""

    def __init__(self, url: str, sysid: int = 245, link: Any = None) -> None:
        self.url = url
        self.sysid = sysid
        self.link = link  # vehicles.mavlink.link.MavLink, needed for the raw connection
        self._mavsdk: Any = None
        self._raw: Any = None  # the non-asyncio Mavsdk object behind the wrapper (raw byte calls)
        self._parser: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.raw_in = self.raw_out = self.raw_unroutable = 0

    @property
    def raw(self) -> bool:
        return self.url == RAW_URL

    async def open(self) -> None:
        from mavsdk.asyncio import Configuration, Mavsdk

        # Our own sysid for MAVSDK (not the link's): two ground stations, two identities.
        self._mavsdk = Mavsdk(Configuration.create_manual(self.sysid, 190, True))
        if self.raw:
            if self.link is None:
                raise AdapterError("MAVSDK raw connection needs the GCS link")
            self._loop = asyncio.get_running_loop()
            self._parser = self.link.dialect.MAVLink(None)
            self._parser.robust_parsing = True
            self._raw = self._mavsdk._mavsdk  # the wrapper offers no raw-bytes calls of its own
            await self._mavsdk.add_any_connection(RAW_URL)
            self._raw.subscribe_raw_bytes_to_be_sent(self._from_mavsdk)
            self.link.add_handler(self.feed)
            log.info("MAVSDK %s fed from the GCS link (raw connection)", await self._mavsdk.version())
        else:
            await self._mavsdk.add_any_connection(self.url)
            log.info("MAVSDK %s listening on %s", await self._mavsdk.version(), self.url)

    def feed(self, msg: Any) -> None:
        """Link handler: every frame our link accepted from a vehicle goes into MAVSDK as received bytes."""
        if self._raw is not None:
            self._raw.pass_received_raw_bytes(bytes(msg.get_msgbuf()))
            self.raw_in += 1

    def _from_mavsdk(self, data: bytes) -> None:
        """MAVSDK's thread: hand its outgoing bytes to the loop (the link is not thread-safe)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._route, data)

    def _route(self, data: bytes) -> None:
        """Send each frame MAVSDK produced to the vehicle it targets (target_system 0: to all of them)."""
        if self.link is None or self._parser is None:
            return
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - MAVSDK's own bytes; never let them break the loop
            msgs = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.raw_unroutable += 1
                continue
            target = int(getattr(m, "target_system", 0) or 0)
            if self.link.send_raw(target, bytes(m.get_msgbuf())):
                self.raw_out += 1
            else:
                self.raw_unroutable += 1

    async def system(self, sysid: int, timeout: float) -> Any:
        """The MAVSDK ``System`` with this sysid, waiting up to ``timeout`` wall seconds."""
        if self._mavsdk is None:
            await self.open()
        deadline = time.monotonic() + timeout
        while True:
            for s in await self._mavsdk.get_systems():
                if await s.get_system_id() == sysid and await s.has_autopilot():
                    return s
            if time.monotonic() > deadline:
                raise AdapterError(
                    f"sysid {sysid}: MAVSDK did not discover it on {self.url} within {timeout:.0f} s"
                )
            await asyncio.sleep(0.1)

    def close(self) -> None:
        if self.link is not None and self.raw:
            self.link.remove_handler(self.feed)
        self._raw = None
        self._loop = None
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None


class MavsdkVehicle(Vehicle):
    """A vehicle flown through MAVSDK's Action and Offboard plugins."""

    name = "mavsdk"

    def __init__(
        self,
        state: VehicleState,
        frame: RegionFrame,
        hub: MavsdkHub,
        global_frame: bool = False,
        discover_timeout: float = 10.0,
    ) -> None:
        super().__init__(state, frame, global_frame)
        self.hub = hub
        self.discover_timeout = discover_timeout
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._offboard_on = False
        self._pending: asyncio.Future | None = None
        self.setpoints_sent = 0

    async def prepare(self, telemetry_hz: float, stop_unread: bool = False) -> None:
        # stop_unread: MAVSDK sets the rates of its own subscriptions; the GCS's link does not read them
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync

        self._system = await self.hub.system(self.sysid, self.discover_timeout)
        self._action = ActionAsync(self._system)
        self._offboard = OffboardAsync(self._system)

    def _need(self) -> None:
        if self._action is None:
            raise AdapterError(f"sysid {self.sysid}: MAVSDK adapter used before prepare()")

    async def _call(self, what: str, coro: Any) -> Any:
        from mavsdk.asyncio import MavsdkError

        try:
            return await coro
        except MavsdkError as exc:
            raise AdapterError(f"sysid {self.sysid}: MAVSDK {what} failed: {exc}") from None

    async def arm(self) -> None:
        self._need()
        await self._call("arm", self._action.arm())

    async def disarm(self) -> None:
        self._need()
        await self._call("disarm", self._action.disarm())

    async def takeoff(self, altitude_m: float) -> None:
        self._need()
        await self._call("set_takeoff_altitude", self._action.set_takeoff_altitude(float(altitude_m)))
        await self._call("takeoff", self._action.takeoff())

    async def set_mode(self, mode: str) -> None:
        self._need()
        if mode == "offboard":
            await self._call("offboard.start", self._offboard.start())
            self._offboard_on = True
        elif mode == "hold":
            await self._call("hold", self._action.hold())
        elif mode == "land":
            await self.land()
        elif mode == "rtl":
            await self.return_to_launch()
        else:
            raise AdapterError(f"sysid {self.sysid}: MAVSDK adapter has no mode {mode!r}")

    async def land(self) -> None:
        self._need()
        self._offboard_on = False
        await self._call("land", self._action.land())

    async def return_to_launch(self) -> None:
        self._need()
        self._offboard_on = False
        await self._call("return_to_launch", self._action.return_to_launch())

    def in_offboard(self) -> bool:
        return ((self.state.custom_mode >> 16) & 0xFF) == PX4_OFFBOARD_MAIN

    def goto(self, p: Point) -> bool:
        """Hand the setpoint to MAVSDK without blocking the loop; one call in flight at a time."""
        if self._offboard is None or (self._pending is not None and not self._pending.done()):
            return False
        from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw, PositionNedYaw

        if self.global_frame:
            lat, lon, _ = self.frame.to_geodetic(p)
            rel = self.frame.relative_altitude(self.state, p)
            sp = PositionGlobalYaw(lat, lon, rel, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)
            coro = self._offboard.set_position_global(sp)
        else:
            ned = self.frame.to_local_ned(self.state, p)
            if ned is None:
                return False
            coro = self._offboard.set_position_ned(PositionNedYaw(*ned, 0.0))
        self._pending = asyncio.ensure_future(coro)
        self._pending.add_done_callback(_log_failure)
        self.setpoints_sent += 1
        return True

    async def setpoints_stopped(self) -> None:
        if self._offboard is not None and self._offboard_on and self.in_offboard():
            self._offboard_on = False
            try:
                await self._offboard.stop()
            except Exception as exc:  # noqa: BLE001 - the vehicle may be gone; nothing to stop then
                log.info("sysid %d: offboard.stop: %s", self.sysid, exc)

    async def close(self) -> None:
        if self._pending is not None:
            self._pending.cancel()


def _log_failure(fut: asyncio.Future) -> None:
    if not fut.cancelled() and fut.exception() is not None:
        log.debug("MAVSDK setpoint failed: %s", fut.exception())
