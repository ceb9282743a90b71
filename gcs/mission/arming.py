"""Arming the way autopilots grant it: when each is ready, all at once, the take-off straight after.

An autopilot refuses to arm until its own pre-arm checks pass -- ArduCopter until its EKF uses the GPS,
about 40 s after boot in SITL, saying "PreArm: Need 3D Fix" meanwhile -- and disarms by itself when it
does not take off within DISARM_DELAY (10 s; PX4 COM_DISARM_PRFLT likewise).  So the fleet is armed in
rounds until every vehicle is armed at the same time, and taken off at once:

* a vehicle is asked only once it looks ready (GPS fix >= ``min_gps_fix``, and its SYS_STATUS pre-arm
  bit healthy where it reports one); a refusal is not an error but "not yet", asked again every
  :data:`ARM_RETRY_S` vehicle seconds;
* the autopilot's own words (its PreArm STATUSTEXT) are shown to the operator, once per distinct text,
  and named in the refusal when ``arm_timeout_s`` passes -- then every vehicle already armed is disarmed
  (they are on the ground) and the mission stops in pre-flight (exit 5);
* a vehicle that disarmed itself while the others were still refused is armed again in the next round.

ArduCopter arms in GUIDED (:meth:`Vehicle.prepare_takeoff`): its GUIDED arming checks are the ones that
need the GPS, and STABILIZE would arm early and disarm again.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.state import VehicleState
from gcs.mission.outcome import EXIT_PREFLIGHT, PREARM_CHECK, MissionAbort
from vehicles.protocols.commands import CommandDenied, CommandError, CommandFailed, CommandTimeout

log = logging.getLogger("gcs.mission")

ARM_RETRY_S = 2.0  # vehicle seconds between rounds of arming
ARMED_CONFIRM_S = 3.0  # vehicle seconds for the HEARTBEAT to report an accepted arm


def not_ready(s: VehicleState, min_gps_fix: int) -> str | None:
    """Why ``s`` is not worth asking to arm yet (None: ask)."""
    if s.gps_fix < min_gps_fix:
        return f"GPS fix {s.gps_fix} < {min_gps_fix} ([gcs] min_gps_fix)"
    if s.sensors_enabled & PREARM_CHECK and not s.sensors_health & PREARM_CHECK:
        return "its pre-arm checks fail (SYS_STATUS)"
    return None


class Arming:
    """One fleet's arming rounds (see the module docstring); ``sleep(s)`` waits vehicle seconds, ticking."""

    def __init__(
        self,
        vehicles: list[Vehicle],
        min_gps_fix: int,
        timeout_s: float,
        sleep: Callable[[float], Awaitable[None]],
        wait: Callable[[Callable[[], bool], float], Awaitable[bool]],
        elapsed: Callable[[], float],
        record: Callable[..., None],
    ) -> None:
        self.vehicles, self.min_gps_fix, self.timeout_s = vehicles, min_gps_fix, timeout_s
        self.sleep, self.wait, self.elapsed, self.record = sleep, wait, elapsed, record
        self.why: dict[int, str] = {}  # sysid -> why it is not armed yet
        self.shown: dict[int, str] = {}  # sysid -> the last autopilot text shown to the operator
        self.rounds = 0

    async def arm_all(self) -> None:
        """Return once every vehicle is armed at the same time; MissionAbort(exit 5) at the deadline."""
        await asyncio.gather(*(self._prepare(v) for v in self.vehicles))
        while True:
            pending = [v for v in self.vehicles if not v.state.armed]
            if not pending:
                log.info("all %d vehicles armed after %d round(s)", len(self.vehicles), self.rounds)
                return
            if self.elapsed() > self.timeout_s:
                await self._give_up()
            self.rounds += 1
            await asyncio.gather(*(self._try(v) for v in pending))
            if all(v.state.armed for v in self.vehicles):
                continue
            await self.sleep(ARM_RETRY_S)

    async def _prepare(self, v: Vehicle) -> None:
        try:
            await v.prepare_takeoff()
        except (CommandError, AdapterError) as exc:  # a mode refused before GPS: asked again when arming
            log.info("sysid %d: before arming: %s", v.sysid, exc)

    async def _try(self, v: Vehicle) -> None:
        s = v.state
        why = not_ready(s, self.min_gps_fix)
        if why is None:
            try:
                await v.prepare_takeoff()
                await v.arm()
            except (CommandFailed, CommandDenied, CommandTimeout, AdapterError) as exc:
                why = f"arming refused ({exc})"
            else:
                if await self.wait(lambda: s.armed, ARMED_CONFIRM_S):
                    self.why.pop(v.sysid, None)
                    self.record("armed", sysid=v.sysid, round=self.rounds)
                    return
                why = "arm accepted, but its HEARTBEAT never said armed"
        text = s.prearm_text
        if text and self.shown.get(v.sysid) != text:
            self.shown[v.sysid] = text
            log.warning("sysid %d not ready to arm: %s", v.sysid, text)  # the autopilot's own words
            self.record("prearm", sysid=v.sysid, text=text)
        self.why[v.sysid] = why + (f"; autopilot: {text!r}" if text else "")

    async def _give_up(self) -> None:
        armed = [v for v in self.vehicles if v.state.armed]
        for v in armed:  # on the ground: nothing may stay armed when the mission stops here
            try:
                await v.disarm()
            except (CommandError, AdapterError) as exc:
                log.error("sysid %d: disarm after the arming deadline failed: %s", v.sysid, exc)
        lines = [
            f"sysid {s}: not armed after {self.timeout_s:g} s: {why}" for s, why in sorted(self.why.items())
        ]
        raise MissionAbort(EXIT_PREFLIGHT, "; ".join(lines) + " (wait longer: [gcs] arm_timeout_s)")
