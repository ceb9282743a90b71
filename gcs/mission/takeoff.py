"""The take-off: arm every vehicle in rounds, take off at once, climb under the guard, hold, offboard.

Functions of the mission (typed against :class:`gcs.mission.host.MissionHost`), sequenced by
:meth:`gcs.mission.flight.Mission.run`: :class:`gcs.mission.arming.Arming` until all are armed at once,
NAV_TAKEOFF straight after (a vehicle that disarmed itself meanwhile is armed again), the climb watched
by the take-off guard (:mod:`gcs.fleet.adapters.takeoff_guard`: one past its altitude is stopped and
brought down to its layer), every vehicle held at its layer through the safety layer, and OFFBOARD /
GUIDED asked once its setpoints flow.
"""

from __future__ import annotations

import asyncio
import logging

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.adapters.takeoff_guard import ClimbLimits, TakeoffGuard
from gcs.mission.arming import Arming
from gcs.mission.host import MissionHost
from gcs.mission.outcome import EXIT_NOT_DOWN, MissionAbort
from vehicles.protocols.commands import CommandError, CommandFailed

log = logging.getLogger("gcs.mission")

CLIMB_DONE_MPS = 0.5  # vertical speed below which a vehicle at its take-off altitude has stopped climbing


async def take_off(m: MissionHost, vehicles: list[Vehicle]) -> None:
    cfg = m.gcs_cfg
    m.set_phase("arming")
    began = m.clock()
    arming = Arming(
        vehicles,
        cfg.min_gps_fix,
        cfg.arm_timeout_s,
        m.sleep_vehicle,
        lambda cond, s: m.wait_until(cond, s, "armed"),
        lambda: (m.clock() - began) * m.vclock.scale,
        m.record,
    )
    await arming.arm_all()
    m.set_phase("taking off")
    alts = {v.sysid: m.takeoff_altitude(v.sysid) for v in vehicles}
    guard = TakeoffGuard({s: ClimbLimits(a, cfg.takeoff_margin_m, cfg.ceiling_m) for s, a in alts.items()})
    by_sysid = {v.sysid: v for v in vehicles}
    await asyncio.gather(*(launch(m, v, alts[v.sysid], arming) for v in vehicles))

    def up(sysid: int) -> bool:
        v = by_sysid[sysid].state
        # ... and no longer climbing: one passing its altitude on the way up (param 7 misread) is not "up"
        return (
            v.relative_alt is not None
            and abs(v.relative_alt - alts[sysid]) < max(1.0, cfg.arrive_tolerance_m)
            and abs(v.velocity_ned[2]) < CLIMB_DONE_MPS
        )

    def climbed() -> bool:
        states = {s: v.state for s, v in by_sysid.items()}
        for s in guard.check(states):  # past its limit: stop it now, the stream brings it down
            m.record("takeoff_guard", sysid=s, why=guard.tripped[s])
            m.spawn(stop_climb(by_sysid[s]))
        return all(up(v.sysid) or v.sysid in guard.tripped for v in vehicles if m.alive(v.sysid))

    await m.wait_until(climbed, cfg.step_timeout_s, "take-off")
    # Hold at their layers (through the safety layer: an overshoot above the ceiling is brought
    # down as a whole stack), start the streams, then switch to offboard (PX4: only with a stream).
    for veh in vehicles:
        p = m.position(veh.sysid)
        if p is None:
            raise MissionAbort(EXIT_NOT_DOWN, f"sysid {veh.sysid}: no position after take-off")
        p[2] = alts[veh.sysid]  # a vehicle the guard stopped higher up comes down to its layer
        m.commander.want(veh.sysid, p)
    m.set_phase("entering offboard")
    await m.renewing(asyncio.gather(*(m.enter_offboard(v) for v in vehicles)))
    await m.wait_until(lambda: all(v.in_offboard() for v in vehicles if m.alive(v.sysid)), 5.0, "offboard")
    m.in_plan = {v.sysid for v in vehicles if m.alive(v.sysid)}
    m.flying = True


async def launch(m: MissionHost, veh: Vehicle, altitude_m: float, arming: Arming) -> None:
    """NAV_TAKEOFF; one that fails because the vehicle disarmed itself meanwhile (DISARM_DELAY) is armed again."""
    try:
        await veh.takeoff(altitude_m)
    except CommandFailed:
        if veh.state.armed:
            raise
        log.warning("sysid %d disarmed itself before its take-off: arming it again", veh.sysid)
        await Arming(
            [veh], 0, m.gcs_cfg.arm_timeout_s, arming.sleep, arming.wait, arming.elapsed, m.record
        ).arm_all()
        await veh.takeoff(altitude_m)


async def stop_climb(veh: Vehicle) -> None:
    try:
        await veh.stop_climb()
    except (CommandError, AdapterError) as exc:
        log.error("sysid %d: could not stop the climb: %s", veh.sysid, exc)
