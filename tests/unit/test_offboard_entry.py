"""Entering OFFBOARD on a lossy link (gcs/mission/offboard.py), against a fake PX4 rule.

The fake autopilot grants OFFBOARD only if a setpoint has *arrived*; with ``lose_the_lead`` every
setpoint sent before the first request is lost (the worst case, made deterministic).  The mission's
first version asked once after a fixed wait: with the first setpoint lost it was denied and the
mission failed (seen under load and 20 % loss, exit 6).
"""

from __future__ import annotations

import asyncio
import time

import pytest

from gcs.mission.offboard import ATTEMPTS, LEAD_SETPOINTS, enter_offboard
from vehicles.protocols.commands import CommandDenied

pytestmark = pytest.mark.unit

DO_SET_MODE = 176


class FakePx4:
    """A vehicle whose stream task sends a setpoint every ``period`` s; the first ``lost`` never arrive."""

    def __init__(self, lose_the_lead: bool = False, period: float = 0.002, deny_always: bool = False) -> None:
        self.sysid, self.period, self.deny_always = 3, period, deny_always
        self.lose_the_lead, self.lost = lose_the_lead, 0
        self.setpoints_sent = 0
        self.asked_at: list[int] = []  # setpoints sent when each OFFBOARD request went
        self.mode = "hold"

    async def stream(self) -> None:
        while True:
            self.setpoints_sent += 1
            await asyncio.sleep(self.period)  # the fake stream task's own pacing

    async def set_mode(self, mode: str) -> None:
        assert mode == "offboard"
        if self.lose_the_lead and not self.asked_at:
            self.lost = self.setpoints_sent  # none of the setpoints so far arrived
        self.asked_at.append(self.setpoints_sent)
        if self.deny_always or self.setpoints_sent <= self.lost:
            raise CommandDenied(self.sysid, DO_SET_MODE, 1, "no setpoint stream")
        self.mode = "offboard"


async def _enter(veh: FakePx4) -> None:
    task = asyncio.create_task(veh.stream())
    try:
        await enter_offboard(veh, setpoint_hz=500.0, wall=lambda s: s, clock=time.monotonic, poll_s=0.001)
    finally:
        task.cancel()


def test_asks_only_after_the_lead_setpoints_left() -> None:
    veh = FakePx4()
    asyncio.run(_enter(veh))
    assert veh.mode == "offboard"
    assert veh.asked_at[0] >= LEAD_SETPOINTS


def test_a_denial_while_the_first_setpoints_were_lost_is_asked_again() -> None:
    veh = FakePx4(lose_the_lead=True)  # every setpoint before the first request lost: it is denied
    asyncio.run(_enter(veh))
    assert veh.mode == "offboard"
    assert len(veh.asked_at) == 2
    assert veh.asked_at[1] - veh.asked_at[0] >= LEAD_SETPOINTS  # more setpoints went between the two


def test_a_vehicle_that_keeps_denying_is_asked_at_most_attempts_times_then_raises() -> None:
    veh = FakePx4(deny_always=True)
    with pytest.raises(CommandDenied):
        asyncio.run(_enter(veh))
    assert len(veh.asked_at) == ATTEMPTS


def test_no_stream_at_all_still_asks_after_the_deadline() -> None:
    veh = FakePx4()

    async def body() -> None:  # no stream task: the counter never moves
        await enter_offboard(veh, setpoint_hz=500.0, wall=lambda s: s, clock=time.monotonic, poll_s=0.001)

    with pytest.raises(CommandDenied):
        asyncio.run(body())
    assert veh.asked_at == [0] * ATTEMPTS  # asked each time its deadline (4 x 5 setpoint periods) passed
