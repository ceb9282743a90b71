"""Setpoint streams that stop by themselves.

PX4 leaves OFFBOARD unless setpoints keep arriving (>= 2 Hz), so a ground station streams the
current target position.  The trap (MAVSDK-Python #374, #741): a stream that outlives the decision
behind it keeps a vehicle flying to a stale point forever.  Here each vehicle's setpoint carries
an *expiry*: the mission renews it while it is alive and still means it; if the mission stalls,
the stream stops within ``expiry`` and the autopilot's own failsafe (COM_OF_LOSS_T -> HOLD) takes
over.  One task streams every vehicle (one concern: the streams), at ``rate`` in vehicle time.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from gcs.fleet.adapters.base import Vehicle
from gcs.fleet.frames import Point

log = logging.getLogger("gcs.setpoints")


@dataclass
class Stream:
    vehicle: Vehicle
    point: Point | None = None
    expires: float = 0.0  # monotonic wall time
    sent: int = 0
    expired_count: int = 0
    active: bool = False


class SetpointStreams:
    """The per-vehicle streams; :meth:`run` is the task that sends them."""

    def __init__(
        self,
        rate_hz: float,
        expiry_s: float,
        wall: Callable[[float], float],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rate_hz, self.expiry_s = rate_hz, expiry_s
        self.wall = wall  # vehicle seconds -> wall seconds
        self.clock = clock
        self.streams: dict[int, Stream] = {}
        self.on_expired: Callable[[Vehicle], None] = lambda v: None

    def add(self, vehicle: Vehicle) -> None:
        self.streams.setdefault(vehicle.sysid, Stream(vehicle))

    def set(self, sysid: int, point: Point) -> None:
        """Point ``sysid`` at ``point`` and renew its expiry; sends at once so a change takes effect now."""
        s = self.streams[sysid]
        s.point = point
        s.expires = self.clock() + self.wall(self.expiry_s)
        if not s.active:
            s.active = True
        self._send(s)

    def renew(self, sysids: list[int] | None = None) -> None:
        """The mission still means every current setpoint (called from its loops)."""
        deadline = self.clock() + self.wall(self.expiry_s)
        for sysid, s in self.streams.items():
            if s.active and (sysids is None or sysid in sysids):
                s.expires = deadline

    def stop(self, sysid: int) -> None:
        s = self.streams.get(sysid)
        if s is not None:
            s.active = False
            s.point = None

    def stop_all(self) -> None:
        for sysid in self.streams:
            self.stop(sysid)

    def _send(self, s: Stream) -> None:
        if s.point is not None and s.vehicle.goto(s.point):
            s.sent += 1

    async def run(self) -> None:
        while True:
            now = self.clock()
            for s in self.streams.values():
                if not s.active:
                    continue
                if now > s.expires:
                    s.active = False
                    s.expired_count += 1
                    log.warning(
                        "sysid %d: setpoint expired (mission stalled?); stream stopped", s.vehicle.sysid
                    )
                    self.on_expired(s.vehicle)
                    continue
                self._send(s)
            await asyncio.sleep(self.wall(1.0 / self.rate_hz))
