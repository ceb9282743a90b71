"""Asking each vehicle for the telemetry the GCS reads, whatever it sends by itself.

PX4 streams to any link by default; ArduPilot streams nothing to a port until a ground station asks
(every ``SRn_*`` rate is 0 in its SITL: only HEARTBEAT and STATUSTEXT come), and with MAVProxy in
between it is MAVProxy that asks.  So the GCS asks itself, from a vehicle's first HEARTBEAT on (the
wait for positions and home depends on it) and again after a reboot:

* SET_MESSAGE_INTERVAL per message (PX4, ArduPilot 4.0 and later); where it is unsupported (ArduPilot
  3.5) REQUEST_DATA_STREAM per stream group -- POSITION (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),
  EXTENDED_STATUS (SYS_STATUS, GPS_RAW_INT), EXTRA3 (BATTERY_STATUS, SYSTEM_TIME);
* HOME_POSITION is in no ArduPilot stream: asked for (REQUEST_MESSAGE, else MAV_CMD_GET_HOME_POSITION,
  which fails until home is set) until it comes;
* EXTENDED_SYS_STATE is in no ArduPilot stream group either: asked for by interval where that exists
  (4.0 sends it then; 3.5 has none, and the GCS reads "landed" from other evidence, ``gcs.fleet.state``).

A request that is not answered is asked again later; nothing here ever stops the mission.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

from vehicles.protocols import deadlines
from vehicles.protocols.commands import CommandError, CommandTimeout, CommandUnsupported, Requester

log = logging.getLogger("gcs.telemetry")

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_GET_HOME_POSITION = 410
HOME_POSITION_ID = 242
# Messages the GCS reads, and the rate factor relative to telemetry_hz.
STREAMS = {
    33: 1.0,  # GLOBAL_POSITION_INT
    32: 1.0,  # LOCAL_POSITION_NED
    245: 0.2,  # EXTENDED_SYS_STATE
    1: 0.2,  # SYS_STATUS
    147: 0.2,  # BATTERY_STATUS
    24: 0.2,  # GPS_RAW_INT
    242: 0.1,  # HOME_POSITION
}
# REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) and their rate factor, for autopilots without message intervals.
DATA_STREAMS = {6: 1.0, 2: 0.2, 12: 0.2}  # POSITION, EXTENDED_STATUS, EXTRA3
# Streams an autopilot sends by default that the mission never reads: ATTITUDE, VFR_HUD, SYSTEM_TIME,
# POSITION_TARGET_LOCAL_NED, POSITION_TARGET_GLOBAL_INT (stopped only with gcs.unread_streams = "off").
UNREAD_STREAMS = (30, 74, 2, 85, 87)
STOP_STREAM = -1  # SET_MESSAGE_INTERVAL's "disable this message"
RECHECK_S = 2.0  # wall seconds between looks at who still lacks positions or home
POSITION_GRACE_S = 3.0  # after a request, wall seconds before positions that did not come are asked for again


async def request_streams(req: Requester, sysid: int, telemetry_hz: float) -> str:
    """Ask ``sysid`` for the GCS's streams; returns how ("interval" or "data stream")."""
    try:
        for msg_id, factor in STREAMS.items():
            await req.command_long(
                sysid, MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / (telemetry_hz * factor))
            )
        return "interval"
    except (CommandUnsupported, CommandTimeout) as exc:
        log.info(
            "sysid %d: SET_MESSAGE_INTERVAL failed (%s); REQUEST_DATA_STREAM per stream group instead",
            sysid,
            exc,
        )
    d = req.link.dialect
    for stream, factor in DATA_STREAMS.items():
        req.link.send(
            sysid,
            d.MAVLink_request_data_stream_message(sysid, 1, stream, max(1, round(telemetry_hz * factor)), 1),
        )
    return "data stream"


async def stop_unread(req: Requester, sysid: int) -> list[int]:
    """Ask the vehicle to stop what the mission never reads; a refusal only costs bandwidth."""
    stopped = []
    for msg_id in UNREAD_STREAMS:
        try:
            await req.command_long(sysid, MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, STOP_STREAM))
        except CommandError as exc:
            log.info("sysid %d: stream %d not stopped (%s)", sysid, msg_id, exc)
        else:
            stopped.append(msg_id)
    return stopped


async def request_home(req: Requester, sysid: int) -> Any:
    """HOME_POSITION now: REQUEST_MESSAGE, or MAV_CMD_GET_HOME_POSITION where that is unsupported."""
    try:
        return await req.request_message(sysid, HOME_POSITION_ID, "HOME_POSITION")
    except CommandUnsupported:
        fut = req.expect(sysid, "HOME_POSITION")
        try:
            await req.command_long(sysid, MAV_CMD_GET_HOME_POSITION)
            return await deadlines.wait_for(asyncio.shield(fut), req.timeout_s)
        finally:
            fut.cancel()


class TelemetryRequests:
    """Keeps every vehicle of the mission sending what the GCS reads (see the module docstring).

    ``wanted(sysids)`` filters the sysids the GCS may command (a named roster's strays are watched, never
    asked for anything); :meth:`renew` (a reboot) forgets what was asked of one vehicle.
    """

    def __init__(
        self,
        req: Requester,
        vehicles: Callable[[], Iterable[Any]],
        telemetry_hz: float,
        wanted: Callable[[list[int]], list[int]] = lambda sysids: sysids,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.req, self.vehicles, self.telemetry_hz, self.wanted = req, vehicles, telemetry_hz, wanted
        self.clock = clock
        self.asked: dict[int, float] = {}  # sysid -> when its streams were last asked for
        self.how: dict[int, str] = {}
        self.requests = 0

    def renew(self, sysid: int) -> None:
        self.asked.pop(sysid, None)

    async def run(self) -> None:
        while True:
            await self.once()
            await asyncio.sleep(RECHECK_S)

    async def once(self) -> None:
        """One round: every wanted vehicle without positions (or home) is asked, concurrently."""
        now = self.clock()
        alive = {v.sysid: v for v in self.vehicles()}
        jobs = [self._serve(alive[s], now) for s in self.wanted(sorted(alive))]
        if jobs:
            await asyncio.gather(*jobs)

    async def _serve(self, v: Any, now: float) -> None:
        s = v.sysid
        last = self.asked.get(s)
        try:
            if last is None or (v.lat is None and now - last > POSITION_GRACE_S):
                self.asked[s] = now
                self.requests += 1
                self.how[s] = await request_streams(self.req, s, self.telemetry_hz)
                log.info("sysid %d: telemetry asked for (%s)", s, self.how[s])
            if v.home is None and v.lat is not None:
                await request_home(self.req, s)
        except (CommandError, TimeoutError) as exc:
            log.debug("sysid %d: telemetry request not answered yet (%s)", s, exc)
