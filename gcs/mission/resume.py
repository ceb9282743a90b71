"""``gcs serve --resume LOGDIR``: take an airborne fleet back after a GCS crash, without a second take-off.

Instead of wait -> pre-flight -> arm -> take-off, a resumed mission:

1. waits for exactly the journal's vehicles (:mod:`.journal`: sysid <-> slot), each with position,
   home and a clock; one not heard within ``wait_timeout_s`` refuses the resume (exit 4, naming it):
   an unheard vehicle may be anywhere in the air, so nothing can be deconflicted against it;
2. sorts them by what their autopilot says now -- never re-arming, never taking off:

   * airborne, armed, in OFFBOARD/GUIDED or HOLD/LOITER/BRAKE (its offboard-loss failsafe): taken back;
   * in RTL or LAND (its datalink-loss failsafe, or a pilot), or any other mode: stays out for the whole
     mission -- its column is an obstacle for the others (:mod:`.modes`), and the ending lands it;
   * on the ground (disarmed: it landed while we were away; armed: it never flew): stays out, the
     rest fly (the ending disarms one still armed); none to take back refuses the resume (exit 5);
   * a uid (AUTOPILOT_VERSION) other than the journal's: another device under that sysid, refused (exit 5);
3. re-checks the fence and failsafe parameters of the vehicles taken back (read first, written only
   if they differ: :func:`gcs.onboard.limits.secure` with ``verify_first``); a problem refuses (exit 5);
4. restores the planner (tracker, random streams, running metrics, alpha) and the step, streams each
   vehicle taken back its *current* position through the safety layer, asks for OFFBOARD, and hands
   over to the plan, whose first move starts with the deconflicted regroup of :mod:`.moves` from where
   each vehicle is -- the same recovery every move already has.

Refusals in 1-3 command nothing: the vehicles go on with the failsafe they carry, as the message says.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable
from typing import Any, Protocol

from gcs.config import Config
from gcs.fleet.adapters.base import Vehicle
from gcs.fleet.state import Fleet
from gcs.mission.host import MissionHost
from gcs.mission.journal import Journal, ResumeState
from gcs.mission.outcome import EXIT_NO_VEHICLES, EXIT_NOT_DOWN, EXIT_PREFLIGHT, MissionAbort


class Resumable(MissionHost, Protocol):
    """What taking a fleet back uses of :class:`gcs.mission.flight.Mission` besides its parts' contract
    (a protocol, so that the mission, which calls :func:`take_back`, and this module do not import each other)."""

    cfg: Config
    fleet: Fleet
    end_event: asyncio.Event
    resumed_from: ResumeState | None
    stay_out: set[int]
    counters_before: dict[str, float | int | None]

    async def adopt(self, chosen: list[int], spares: list[int] = (), **extra: object) -> None: ...
    async def secure_onboard(
        self, vehicles: list[Vehicle] | None = None, verify_first: bool = False
    ) -> None: ...
    async def renewing(self, aw: Awaitable[Any]) -> Any: ...
    async def sleep_vehicle(self, seconds: float) -> None: ...
    async def enter_offboard(self, veh: Vehicle) -> None: ...


log = logging.getLogger("gcs.mission")

TAKE_BACK_MODES = ("offboard", "hold", "brake")  # following us, or holding where it is: safe to take back
LEFT_TO_FAILSAFE = (
    "they go on with the failsafe they carry: hold, then {action} after gcs_loss_timeout_s without a GCS"
)


def _failsafe_note(m: Resumable) -> str:
    return LEFT_TO_FAILSAFE.format(action=m.gcs_cfg.failsafe.on_gcs_loss)


async def wait_for_journal_vehicles(m: Resumable, journal: Journal) -> None:
    """Wait for the journal's sysids (and only those), then adopt them in their slots."""
    m.set_phase("resuming: waiting for the mission's vehicles")
    want = journal.state.sysids
    deadline = m.clock() + m.gcs_cfg.wait_timeout_s
    while True:
        ready = m.roster.eligible(
            m.fleet,
            [
                s
                for s in want
                if m.alive(s) and m.fleet.vehicles[s].lat is not None and m.fleet.vehicles[s].home is not None
            ],
        )  # conflicts, uids
        if len(ready) == len(want):
            m.vclock.follow(set(want))
            if m.vclock.known:
                break
        if m.end_event.is_set():
            raise MissionAbort(EXIT_NO_VEHICLES, f"resume: ended while waiting for vehicles ({m.end_reason})")
        if m.clock() > deadline:
            missing = [s for s in want if s not in ready]
            raise MissionAbort(
                EXIT_NO_VEHICLES,
                "resume refused: "
                + "; ".join(
                    f"sysid {s} (slot {journal.state.slots[s]}) "
                    + (
                        f"blocked: {m.roster.blocked[s]}"
                        if s in m.roster.blocked
                        else "not heard (heartbeat, position and home)"
                    )
                    + f" after {m.gcs_cfg.wait_timeout_s:.0f} s"
                    for s in missing
                )
                + " -- an unheard vehicle may be anywhere in the air, so no vehicle was taken back; "
                + _failsafe_note(m),
            )
        await asyncio.sleep(0.05)
    problems = []
    for s in want:
        was, now = journal.state.uids.get(s), m.fleet.vehicles[s].uid
        if was is not None and now is not None and was != now:
            problems.append(
                f"sysid {s}: uid {now:#x} is not the journal's {was:#x} (another device under this sysid)"
            )
    if problems:
        raise MissionAbort(
            EXIT_PREFLIGHT, "resume refused: " + "; ".join(problems) + "; " + _failsafe_note(m)
        )
    m.vclock.follow(set(want))
    slots = journal.state.slots
    holders = sorted((s for s in want if s in slots), key=lambda s: slots[s])
    await m.adopt(
        holders, spares=[s for s in want if s not in slots], resumed=True
    )  # in the journal's slot order
    m.slot.update(slots)  # exactly the journal's (a leaver on its way home and its relief share a slot)


def sort_out(m: Resumable) -> tuple[list[int], dict[int, str]]:
    """(sysids to take back, {sysid: why it stays out}) from what each autopilot says now."""
    back, out = [], {}
    for veh in m.vehicles:
        s, st = veh.sysid, veh.state
        mode = m.flight_mode(veh)
        if st.on_ground or not st.in_air:
            out[s] = (
                "on the ground and disarmed (it landed while the GCS was away): not re-armed"
                if not st.armed
                else "on the ground, armed: not taken off again (disarmed at the end)"
            )
        elif not st.armed:
            out[s] = "in the air but reports disarmed: not taken back"
        elif veh.in_offboard() or mode in TAKE_BACK_MODES:
            back.append(s)
        else:
            out[s] = f"autopilot mode {mode or 'unknown'}: the autopilot took over, it stays out"
    return back, out


def restore_relief(
    m: Resumable, journal: dict[int, str], out: dict[int, str], swap: set[int] = frozenset()
) -> None:
    """Who was where in a relief when the GCS stopped: a vehicle on its way home goes on home; one that was
    climbing to relieve (or waiting to join) joins at the next step; one landed, or a spare, on the ground is
    a spare or waits for its swap again -- never re-armed as if it were in the plan."""
    by_sysid = {v.sysid: v for v in m.vehicles}
    for s, was in journal.items():
        veh = by_sysid.get(s)
        if veh is None:
            continue
        if was in ("queued", "homing") and s in m.in_plan:
            m.relief.state[s] = "plan"
            m.relief.send_home(veh, "it was on its way home when the GCS stopped")
        elif (was in ("launching", "ready") or s not in m.nodes) and s in m.in_plan:
            m.in_plan.discard(
                s
            )  # up to relieve (launched after the last state, maybe): it joins at the next step
            m.relief.state[s] = "ready"
            if s not in m.slot:
                slot = m.relief.free_slot()
                if slot is None:
                    m.relief.state[s] = "plan"
                    m.relief.send_home(veh, "a spare in the air with no slot free when the GCS resumed")
                else:
                    m.slot[s] = slot
        elif was in ("landed", "spare", "landing") and s in out and not veh.state.armed:
            m.relief.state[s] = "landed" if was != "spare" else "spare"
            m.stay_out.discard(s)
            m.out_of_plan.pop(s, None)
        elif was in ("landing", "landed") and s in out:
            m.relief.state[s] = "landing"  # still coming down: disarmed on its pad, then a swap
        elif s in swap:
            # its autopilot landed it while the GCS was away: it flies again only as a spare, once its pack
            # reads full (a swap)
            m.relief.state[s] = "landed"
            m.in_plan.discard(s)
            m.stay_out.discard(s)
            m.out_of_plan.pop(s, None)
            log.warning(
                "sysid %d landed on a low battery while the GCS was away: a spare again after a swap", s
            )
        # a vehicle of the plan that is out now (landed by its pilot, taken by its autopilot) stays out: it is
        # no relief's to fly again


def awaiting_a_swap(m: Resumable, journal: dict[int, str], out: dict[int, str]) -> set[int]:
    """Vehicles the relief had in the air that are now down and disarmed, in a mission whose relief was at
    work (a return, a swap or a spare in the journal): their autopilot landed them while the GCS was away
    (its low-battery backstop, mostly).  They are the relief's again -- spares once their pack reads full (a
    swap) -- where, in a mission without a relief, a vehicle landed while the GCS was away stays out."""
    if all(st == "plan" for st in journal.values()):
        return set()
    return {
        veh.sysid
        for veh in m.vehicles
        if veh.sysid in out
        and journal.get(veh.sysid) in ("plan", "queued", "homing", "launching", "ready")
        and not veh.state.armed
        and (veh.state.on_ground or not veh.state.in_air)
    }


async def take_back(m: Resumable, journal: Journal) -> int:
    """Everything between the restart and the plan; returns the first step to fly."""
    state = journal.state
    await wait_for_journal_vehicles(m, journal)
    m.set_phase("resuming: checking the vehicles")
    back, out = sort_out(m)
    for s, why in out.items():
        log.warning("sysid %d stays out of the resumed mission: %s", s, why)
    swap = awaiting_a_swap(m, state.relief, out)
    if not back and not swap:
        raise MissionAbort(
            EXIT_PREFLIGHT,
            "resume refused: no vehicle of the mission can be taken back: "
            + "; ".join(f"sysid {s}: {why}" for s, why in out.items()),
        )
    await m.secure_onboard([v for v in m.vehicles if v.sysid in back], verify_first=True)
    m.planner.restore(
        state.tracker.model_dump(), state.rng, state.planner_steps, state.believed_sum, state.alpha
    )
    m.planner.warm_up()
    m.nodes = {int(s): int(k) for s, k in state.nodes.items()}
    m.step = state.step + 1
    m.counters_before = dict(state.counters)
    m.resumed_from = state
    m.set_phase("resuming: entering offboard")
    for (
        s
    ) in back:  # hold where each one is (through the safety layer), then offboard (PX4: only with a stream)
        p = m.position(s)
        if p is None:
            out[s] = "no position: not taken back"
            continue
        m.commander.want(s, p)
    back = [s for s in back if s not in out]
    by_sysid = {v.sysid: v for v in m.vehicles}
    await m.renewing(
        asyncio.gather(*(m.enter_offboard(by_sysid[s]) for s in back if not by_sysid[s].in_offboard()))
    )
    await m.wait_until(lambda: all(by_sysid[s].in_offboard() for s in back if m.alive(s)), 5.0, "offboard")
    for s in back:
        if not (m.alive(s) and by_sysid[s].in_offboard()):
            out[s] = "did not enter offboard when taken back"
            m.commander.release(s)
    m.in_plan = {s for s in back if s not in out}
    for s, why in out.items():
        m.out_of_plan[s] = why
        m.stay_out.add(s)
    m.relief.batteries.seed(state.drain_per_s)
    restore_relief(m, state.relief, out, swap)
    m.flying = True
    m.record(
        "resumed",
        step=m.step,
        from_step=state.step,
        taken_back=sorted(m.in_plan),
        stay_out={s: why for s, why in out.items()},
        runs=journal.runs + 1,
        config_hash=journal.config_hash,
    )
    log.warning(
        "resumed at step %d of %d with sysids %s%s",
        m.step + 1,
        m.cfg.mission.steps,
        sorted(m.in_plan),
        f"; out: {out}" if out else "",
    )
    if (
        not m.in_plan and not m.relief.waiting()
    ):  # we did command them: the safe ending lands them (exit 3 or 6 if not all come down)
        raise MissionAbort(
            EXIT_NOT_DOWN,
            "resume: no vehicle entered offboard: "
            + "; ".join(f"sysid {s}: {why}" for s, why in out.items()),
        )
    return m.step
