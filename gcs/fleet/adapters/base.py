"""The Vehicle interface the mission flies, whatever speaks to the autopilot underneath.

Small on purpose: arm, take off, set a mode, go to a position (one setpoint; the mission's stream
repeats it), land, return, and the telemetry in :class:`~gcs.fleet.state.VehicleState`.  Positions
are given in the region frame; the adapter converts to whatever its autopilot wants.  Each adapter
is handed what it needs (the link or a MAVSDK system) and opens no socket itself.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from gcs.fleet.frames import Point, RegionFrame
from gcs.fleet.speeds import Speeds
from gcs.fleet.state import VehicleState

MODES = ("offboard", "hold", "land", "rtl")


class AdapterError(RuntimeError):
    """An adapter could not do what was asked (the message says what and why)."""


class Vehicle(ABC):
    """One vehicle as the mission sees it."""

    name = "abstract"
    setpoints_sent = 0  # setpoints handed to the link so far (entering OFFBOARD waits for a few)

    def __init__(self, state: VehicleState, frame: RegionFrame, global_frame: bool = False) -> None:
        self.state = state
        self.frame = frame
        self.global_frame = global_frame

    @property
    def sysid(self) -> int:
        return self.state.sysid

    async def prepare(self, telemetry_hz: float, stop_unread: bool = False) -> None:
        """Ask for the telemetry the mission needs (rates in vehicle Hz), and with ``stop_unread`` for
        an end to the streams it never reads (``gcs.unread_streams = "off"``), where the adapter can."""

    async def guided_speeds(self, wanted: dict[str, float | None]) -> Speeds:
        """The speeds it flies position targets at (``wanted`` ones set first); unknown: the slowest defaults."""
        return Speeds()

    async def prepare_takeoff(self) -> None:
        """Whatever the autopilot needs before it is armed for a take-off (ArduCopter: GUIDED, whose arming
        checks are the ones that need the GPS); nothing by default."""

    @abstractmethod
    async def arm(self) -> None: ...

    @abstractmethod
    async def disarm(self) -> None: ...

    @abstractmethod
    async def takeoff(self, altitude_m: float) -> None:
        """Climb to ``altitude_m`` above home and hold."""

    async def stop_climb(self) -> None:
        """Stop climbing now, where it is (the take-off guard tripped); the mission then brings it to its layer."""
        await self.set_mode("hold")

    @abstractmethod
    async def set_mode(self, mode: str) -> None:
        """One of :data:`MODES`."""

    @abstractmethod
    def goto(self, p: Point) -> bool:
        """Send one position setpoint (region frame); False if it could not be sent yet."""

    async def setpoints_stopped(self) -> None:
        """The mission's stream expired or ended: make sure nothing keeps re-sending it."""

    async def land(self) -> None:
        await self.set_mode("land")

    async def return_to_launch(self) -> None:
        await self.set_mode("rtl")

    @abstractmethod
    def in_offboard(self) -> bool:
        """Whether the autopilot currently follows external setpoints (PX4 OFFBOARD, ArduPilot GUIDED)."""

    async def close(self) -> None:
        """Release what the adapter holds."""
