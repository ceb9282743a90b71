"""Never abandon the fleet: an error the mission did not expect ends in the safe ending
(deconflicted descent in place, then LAND), a non-zero exit and the error in the records.

The real :class:`Mission` coroutine runs on asyncio with the kinematic fake fleet of the stateful
tests (no sockets): the error is raised from inside the flight, like the NaN that once reached the
tracker's ``np.take``.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from test_mission_safety_stateful import CFG, DT, FakeFrame, FakeVehicle

from gcs.fleet.state import Fleet, LinkState, VehicleClock, VehicleState
from gcs.mission.flight import Mission
from gcs.mission.outcome import EXIT_FAILED
from gcs.mission.setpoints import SetpointStreams

pytestmark = pytest.mark.unit


class LandingFake(FakeVehicle):
    async def land(self) -> None:
        self.mode = "land"

    def fly(self, dt: float) -> None:
        super().fly(dt)
        if self.state.landed_state == 1:
            self.state.base_mode = 0  # the autopilot disarms on the ground


def test_an_unexpected_error_in_flight_lands_everyone_and_exits_non_zero():
    async def scenario() -> tuple:
        t = [0.0]
        fleet = Fleet(CFG.gcs.link_timeout_s, clock=lambda: t[0])
        vclock = VehicleClock(clock=lambda: t[0], fixed=1.0)
        streams = SetpointStreams(
            CFG.gcs.setpoint_hz, CFG.gcs.setpoint_expiry_s, vclock.wall, clock=lambda: t[0]
        )
        fakes = {}
        for i in range(3):
            state = VehicleState(sysid=i + 1, link=LinkState.OK, base_mode=128, landed_state=2)
            fleet.vehicles[i + 1] = state
            fakes[i + 1] = LandingFake(state, np.array([180.0 + 6 * i, 10.0, 30.0 + 4 * i]))
        records: list[tuple[str, dict]] = []
        m = Mission(
            CFG, fleet, FakeFrame(fakes), lambda s: fakes[s.sysid], streams, None, vclock, clock=lambda: t[0]
        )
        m.record = lambda kind, **f: records.append((kind, f))

        async def ready() -> None:
            for i, (s, v) in enumerate(sorted(fakes.items())):
                m.vehicles.append(v)
                m.slot[s] = i
                streams.add(v)
                m.commander.want(s, v.pos)
            m.tick()
            for v in fakes.values():
                v.mode = "offboard"
            m.in_plan = set(fakes)
            m.flying = True

        async def broken_plan() -> None:
            await m.sleep_vehicle(1.0)
            raise IndexError("index 9 is out of bounds for axis 0 with size 8")  # as np.take raises

        async def nothing() -> None:
            return None

        m._wait_for_vehicles, m._preflight, m._take_off, m._fly_plan = ready, nothing, nothing, broken_plan

        async def world() -> None:
            while True:
                await asyncio.sleep(0)  # pacing: the fake world yields to the mission each tick
                t[0] += DT / 10
                for v in fakes.values():
                    v.fly(DT / 10)

        w = asyncio.create_task(world())
        try:
            outcome = await asyncio.wait_for(m.run(), timeout=120)
        finally:
            w.cancel()
        return outcome, records, fakes

    outcome, records, fakes = asyncio.run(scenario())
    assert outcome.code == EXIT_FAILED, outcome
    assert "IndexError" in outcome.reason
    kinds = [k for k, _ in records]
    assert "error" in kinds and kinds[-1] == "end"
    phases = [f["phase"] for k, f in records if k == "phase"]
    assert "descending" in phases and "landing" in phases  # the safe ending, in order
    assert all(v.state.on_ground and not v.state.armed for v in fakes.values())
