"""The mission as its parts see it: what the safety tick, the operators' commands and the ending use.

:class:`gcs.mission.flight.Mission` sequences the mission and hosts four parts kept in modules of
their own (:mod:`.tick`, :mod:`.operators`, :mod:`.placement`, :mod:`.ending`).  The parts are typed against this
protocol, not against ``Mission``: the mission imports its parts, so a part naming the mission
would make the two modules import each other.  The protocol is the whole contract -- a part may use
what is listed here and nothing else of the mission.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Coroutine
from typing import Any, Protocol

import numpy as np

from gcs.config_gcs import GcsConfig
from gcs.fleet.adapters.base import Vehicle
from gcs.fleet.state import VehicleClock
from gcs.mission.moves import Move
from gcs.mission.planning import LivePlanner
from gcs.mission.relief import Relief
from gcs.mission.safe_setpoints import Commander
from gcs.mission.setpoints import SetpointStreams
from gcs.roster import Roster
from gcs.safety import SeparationMonitor
from vehicles.core.quadtree import QuadTree


class MissionHost(Protocol):
    """The state and the calls of the live mission that its parts share."""

    gcs_cfg: GcsConfig  # the [gcs] section of the mission's config
    mavs: int  # A: slots of the plan (spares take a slot over when they relieve its holder)
    tree: QuadTree
    columns: dict[int, tuple[int, int]]  # cells: sysid -> (node, column) of its last move
    vehicles: list[Vehicle]  # in slot order
    slot: dict[int, int]
    nodes: dict[int, int]
    in_plan: set[int]
    out_of_plan: dict[int, str]
    phase: str
    step: int
    end_reason: str | None
    end_action: str
    aborted: bool
    ending: bool
    flying: bool
    paused: bool
    failure: str | None
    planner: LivePlanner
    roster: Roster
    streams: SetpointStreams
    commander: Commander
    monitor: SeparationMonitor
    vclock: VehicleClock
    clock: Callable[[], float]
    move: Move | None
    move_done: bool
    relief: Relief
    last_positions: dict[int, np.ndarray]  # the tick's: each vehicle's last good position
    released_to: dict[int, np.ndarray]  # the tick's: where a vehicle let go of was flying to
    retaking: dict[int, float]  # the tick's: sysid -> until when a retake (offboard again) may take

    # the mission's own calls
    def record(self, kind: str, **fields: object) -> None: ...
    def set_phase(self, phase: str) -> None: ...
    def request_end(self, reason: str) -> None: ...
    def alive(self, sysid: int) -> bool: ...
    def position(self, sysid: int) -> np.ndarray | None: ...
    def summary(self) -> dict: ...
    def leg_timeout(self, sysid: int, a: np.ndarray, b: np.ndarray) -> float: ...
    def spawn(self, coro: Coroutine[Any, Any, None]) -> None: ...
    async def sleep_vehicle(self, seconds: float) -> None: ...
    async def renewing(self, aw: Awaitable[Any]) -> Any: ...
    async def enter_offboard(self, veh: Vehicle) -> None: ...
    async def wait_until(
        self,
        cond: Callable[[], bool],
        timeout_vehicle_s: float | None,
        what: str,
        deadline: float | None = None,
        ignore_end: bool = False,
    ) -> bool: ...

    # the safety tick's (gcs.mission.tick.SafetyTick), called by the other parts and by the tick itself
    def tick(self) -> None: ...
    def _tick(self) -> None: ...
    def flight_mode(self, veh: Vehicle) -> str | None: ...
    def _obstacles(self) -> list[np.ndarray]: ...
    def leave(self, veh: Vehicle, why: str) -> None: ...
    def _stalled(self, s: int, why: str) -> None: ...
    async def _reenter_offboard(self, veh: Vehicle) -> None: ...

    # the placement's (gcs.mission.placement.Placement)
    def takeoff_altitude(self, sysid: int) -> float: ...
    def hover(
        self, plan: list[int], nodes: list[int], commit: bool = False, start: np.ndarray | None = None
    ) -> np.ndarray: ...
    def lattices(self, sysids: list[int]) -> list[np.ndarray] | None: ...

    # the operators' commands' (gcs.mission.operators.OperatorCommands)
    def _refuse_if_ending(self, verb: str) -> None: ...
