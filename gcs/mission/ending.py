"""The safe ending, whatever led to it: a deconflicted vertical descent in place, then LAND (or RTL).

Why from the *measured* position: ending during a move used to lower the last commanded point,
so a vehicle in its horizontal phase descended diagonally.  The descent is a :class:`Move` from
where each vehicle is to the same x, y at its take-off layer (own column, own altitude), through
the safety layer like every other move; a vehicle the layer holds, or that does not arrive, is
landed by its autopilot (PX4 LAND and ArduCopter LAND descend vertically).  Each stage of the
ending is guarded on its own: a stage that fails is logged and the next one still runs, so an
error never leaves the fleet without a landing command.
"""

from __future__ import annotations

import asyncio
import logging

import numpy as np

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.mission.host import MissionHost
from gcs.mission.moves import Move
from gcs.mission.outcome import EXIT_ABORTED, EXIT_FAILED, EXIT_NOT_DOWN, EXIT_OK, Outcome
from vehicles.protocols.commands import CommandError

log = logging.getLogger("gcs.mission")


def begin_descent(m: MissionHost) -> list[int]:
    """Start the descent of every vehicle we command that follows us; returns their sysids."""
    homeward = m.relief.homeward()  # on their way home for their batteries: the relief lands them
    flying = [
        v.sysid
        for v in m.vehicles
        if v.sysid in m.commander.wanted and m.alive(v.sysid) and v.in_offboard() and v.sysid not in homeward
    ]
    if not flying:
        return []
    start, target = [], []
    for s in flying:
        p = m.position(s)
        if p is None or not np.all(np.isfinite(p)):
            p = m.commander.commanded(s)
        p = np.array(p, dtype=float)
        start.append(p.copy())
        p[2] = min(p[2], m.takeoff_altitude(s))
        target.append(p)
    for s in list(m.commander.wanted):  # vehicles we hold but that do not follow us any more
        if s not in flying and s not in homeward:
            m.commander.release(s)
    m.move = Move(
        flying,
        np.array(start),
        np.array(target),
        m.gcs_cfg.arrive_tolerance_m,
        m.vclock.wall(m.gcs_cfg.step_timeout_s),
        m.clock(),
        leg_timeout=m.leg_timeout,
    )
    m.move_done = False
    return flying


async def descend(m: MissionHost) -> None:
    """Before LAND: every vehicle we command, straight down in its column to its take-off layer."""
    if m.aborted:
        return
    m.set_phase("descending")
    if not begin_descent(m):
        return
    await m.wait_until(lambda: m.move_done, None, "descent", deadline=float("inf"), ignore_end=True)  # the
    # move's own deadlines (the vehicles' speeds) end it: one that does not arrive is dropped, then landed
    m.move = None


async def finish(m: MissionHost) -> Outcome:
    """Descend, land (or return), disarm, and say whether every vehicle is down."""
    m.ending = True
    m.relief.stop()
    if m.end_action == "land":
        try:
            await descend(m)
        except Exception:  # the landing below must still be commanded
            log.exception("descent failed; landing from where they are")
            m.failure = m.failure or "descent failed"
    m.move = None
    if any(m.relief.state.get(s) in ("queued", "homing") for s in m.relief.homeward()):
        m.set_phase("returns finishing")  # battery returns on their way go on to their pads (their safe path)
        await m.wait_until(
            lambda: not any(m.relief.state.get(s) in ("queued", "homing") for s in m.relief.homeward()),
            m.gcs_cfg.land_timeout_s,
            "returns home",
            ignore_end=True,
        )
    m.set_phase("landing" if m.end_action == "land" else "returning")
    m.commander.release_all()
    m.streams.stop_all()
    flying = [v for v in m.vehicles if m.alive(v.sysid) and (v.state.armed or v.state.in_air)]

    async def bring_down(v: Vehicle) -> None:
        try:
            await v.setpoints_stopped()
            if m.end_action == "land":
                await v.land()
            else:
                await v.return_to_launch()
        except (CommandError, AdapterError) as exc:
            log.error("sysid %d: could not command the landing: %s", v.sysid, exc)
        except Exception:  # one vehicle's trouble must not stop the others' landing
            log.exception("sysid %d: landing command failed", v.sysid)

    await asyncio.gather(*(bring_down(v) for v in flying))

    def down(v: Vehicle) -> bool:
        return v.state.on_ground and not v.state.armed

    await m.wait_until(
        lambda: all(down(v) for v in m.vehicles if m.alive(v.sysid)),
        m.gcs_cfg.land_timeout_s,
        "landing",
        ignore_end=True,
    )
    for v in m.vehicles:  # landed but still armed: disarm explicitly
        if m.alive(v.sysid) and v.state.on_ground and v.state.armed:
            try:
                await v.disarm()
            except (CommandError, AdapterError) as exc:
                log.error("sysid %d: disarm failed: %s", v.sysid, exc)
    await m.wait_until(
        lambda: all(down(v) for v in m.vehicles if m.alive(v.sysid)), 5.0, "disarm", ignore_end=True
    )
    problems = []
    for v in m.vehicles:
        if not m.alive(v.sysid):
            problems.append(f"sysid {v.sysid} lost (state unknown)")
        elif not down(v):
            problems.append(
                f"sysid {v.sysid} not down and disarmed ({'armed' if v.state.armed else 'disarmed'}, "
                f"{v.state.landed_description})"
            )
    m.phase = "done"
    if m.aborted and problems:
        code, reason = EXIT_ABORTED, f"aborted: {'; '.join(problems)}"
    elif problems:
        code, reason = EXIT_NOT_DOWN, "; ".join(problems) + " (the landing waits [gcs] land_timeout_s)"
    elif m.failure is not None:
        code, reason = EXIT_FAILED, f"mission failed ({m.failure}), every vehicle down and disarmed"
    else:
        code, reason = EXIT_OK, "all vehicles down and disarmed"
    summary = m.summary()
    m.record("end", code=code, reason=reason, end_reason=m.end_reason, summary=summary)
    return Outcome(code, f"{m.end_reason}: {reason}" if m.end_reason else reason, summary)
