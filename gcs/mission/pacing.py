"""How the mission waits: moves flown tick by tick, and every wait keeping the safety tick running.

A mixin of :class:`gcs.mission.flight.Mission` (whose state it reads): nothing in the mission sleeps
without ticking, so the setpoint streams are renewed, the separation is watched and a vehicle that
leaves is seen, whatever the mission waits for -- a move, a command's answer, an observation's dwell.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import Any

import numpy as np

from gcs.mission.deconflict import waved_transition
from gcs.mission.moves import Move
from gcs.mission.outcome import EXIT_NOT_DOWN, MissionAbort

log = logging.getLogger("gcs.mission")


class MissionPacing:
    """Mixed into the Mission; no state of its own."""

    def begin_move(self, nodes: dict[int, int]) -> None:
        """Start the move of the vehicles in the plan to their slots at ``nodes`` (ticks fly it)."""
        plan = sorted(s for s in self.in_plan if self.alive(s))
        if not plan:
            raise MissionAbort(EXIT_NOT_DOWN, "no vehicle left in the plan")
        start = []
        for s in plan:
            p = self.position(s)
            start.append(p if p is not None and np.all(np.isfinite(p)) else self.commander.commanded(s))
        target = self.hover(plan, [nodes[s] for s in plan], commit=True, start=np.array(start, dtype=float))
        stages = None
        if self.gcs_cfg.deconfliction == "cells":
            stages, ordered = waved_transition(
                np.array(start, dtype=float),
                target,
                self.gcs_cfg.transit_layers,
                self.gcs_cfg.vertical_spacing_m,
                self.gcs_cfg.separation_m,
            )
            self.record("waves", step=self.step, stages=len(stages), ordered=ordered)
            if not ordered:
                log.warning(
                    "cells: the column precedences of this move could not all be met; "
                    "the safety layer holds whoever would come too close"
                )
        self.move = Move(
            plan,
            np.array(start, dtype=float),
            target,
            self.gcs_cfg.arrive_tolerance_m,
            self.vclock.wall(self.gcs_cfg.step_timeout_s),
            self.clock(),
            self.lattices(plan),
            stages,
            self.leg_timeout,
        )
        self.move_done = False

    async def _move(self, nodes: dict[int, int]) -> None:
        """Fly the vehicles in the plan to their slots at ``nodes``: regroup, climb, across, descend."""
        self.begin_move(nodes)
        self._record_latency()
        await self.wait_until(lambda: self.move_done, None, "move", deadline=float("inf"))
        self.move = None

    def _record_latency(self) -> None:
        """Planning latency of the step just planned: last detection in -> its setpoints out."""
        if self._latency_mark is None:
            return
        step, last_detection, closed, planned = self._latency_mark
        self._latency_mark = None
        out = self.clock()
        self.record(
            "latency",
            step=step,
            plan_s=planned - closed,
            close_to_setpoints_s=out - closed,
            detection_to_setpoints_s=None if last_detection is None else out - last_detection,
            vehicles=len(self.in_plan),
        )

    async def wait_until(
        self,
        cond: Callable[[], bool],
        timeout_vehicle_s: float | None,
        what: str,
        deadline: float | None = None,
        ignore_end: bool = False,
    ) -> bool:
        """Tick until ``cond`` holds, the end is asked (unless ``ignore_end``) or the deadline passes."""
        if deadline is None:
            deadline = self.clock() + self.vclock.wall(timeout_vehicle_s or 0.0)
        while True:
            self.tick()
            if cond():
                return True
            if self.end_event.is_set() and not ignore_end:
                return False
            if self.aborted:
                return False
            if self.clock() > deadline:
                log.warning("%s: timed out", what)
                self.record("timeout", what=what, step=self.step)
                return False
            await asyncio.sleep(self.poll_s)

    async def renewing(self, aw: Awaitable[Any]) -> Any:
        """Await commands (re-sent for seconds on a lossy link) while the streams keep their expiry."""
        task = asyncio.ensure_future(aw)
        try:
            while not task.done():
                self.tick()  # the safety tick renews the streams it still means
                await asyncio.wait({task}, timeout=self.poll_s)
            self.tick()
            return task.result()
        finally:
            task.cancel()

    async def sleep_vehicle(self, seconds: float) -> None:
        end = self.clock() + self.vclock.wall(seconds)
        while self.clock() < end and not self.end_event.is_set():
            self.tick()
            await asyncio.sleep(min(self.poll_s, max(0.0, end - self.clock())))
        self.tick()
