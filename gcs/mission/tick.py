"""The safety tick: the facts read, the move advanced, every setpoint through the safety layer.

A mixin of :class:`gcs.mission.flight.Mission`, typed against :class:`gcs.mission.host.MissionHost`;
every wait of the mission calls :meth:`tick`:

* link lost, or the autopilot out of OFFBOARD/GUIDED without our command -> out of the plan at
  once (:mod:`.modes`: its path becomes an obstacle for the others' legs);
* the current move's state machine proposes points, the safety layer disposes (:mod:`.command`);
* the separation monitor checks the measured positions and brakes a pair that is too close.

At a step boundary, :meth:`_rejoin` brings back the vehicles that may come back.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.mission.host import MissionHost
from gcs.mission.modes import leave_reason, obstacle
from vehicles.protocols.commands import CommandError

log = logging.getLogger("gcs.mission")


class SafetyTick:
    def tick(self: MissionHost) -> None:
        """One safety tick: facts (link, modes) -> the move's proposals -> the safety layer -> streams."""
        began = time.perf_counter()
        self._tick()
        took = time.perf_counter() - began
        if took > self.vclock.wall(self.gcs_cfg.setpoint_expiry_s) / 4:
            log.warning("slow safety tick: %.0f ms", took * 1000)

    def _tick(self: MissionHost) -> None:
        positions = {v.sysid: self.position(v.sysid) for v in self.vehicles}
        for s, p in positions.items():
            if p is not None and np.all(np.isfinite(p)) and self.alive(s):
                self.last_positions[s] = p
            else:  # unknown now: the last position we knew is the best guess for the safety checks
                positions[s] = self.last_positions.get(s)
        if not self.ending:
            for veh in self.vehicles:
                s = veh.sysid
                if s not in self.in_plan and not (self.flying and s in self.commander.wanted):
                    continue  # (a stalled vehicle we hold is checked too: its autopilot may take it)
                if self.relief.state.get(s) == "launching":
                    continue  # a spare on its way up is in its take-off mode until it enters offboard
                if not self.alive(s):
                    self.leave(veh, "link lost")
                elif s in self.retaking and not veh.in_offboard() and self.clock() < self.retaking[s]:
                    continue  # we asked for offboard again: give the autopilot time to answer
                else:
                    self.retaking.pop(s, None)
                    why = leave_reason(veh.in_offboard(), self.flight_mode(veh), self.gcs_cfg.retake_control)
                    if why is not None:
                        self.leave(veh, why)
        if self.move is not None:
            mt = self.move.tick(self.clock(), positions)
            for s, p in mt.desired.items():
                self.commander.want(s, p)
            for s, why in mt.dropped:
                self._stalled(s, why)
            self.move_done = mt.done
        if self.flying and not self.ending:
            self.relief.tick(positions)  # batteries, returns home, spares up
        elif self.ending:
            self.relief.ending_tick(positions)  # returns on their way go on home
        self.commander.tick(positions, self._obstacles())
        airborne = [
            v.sysid
            for v in self.vehicles
            if self.alive(v.sysid)
            and positions.get(v.sysid) is not None
            and v.state.in_air
            and positions[v.sysid][2] > 0.5
        ]
        pts = np.array([positions[s] for s in airborne]).reshape(-1, 3)
        for a, b, d in self.monitor.observe(self.clock(), airborne, pts):
            log.error(
                "separation: sysids %d and %d measured %.2f m apart (< %.1f m): braking both",
                a,
                b,
                d,
                self.gcs_cfg.separation_m,
            )
            self.record("separation", sysids=[a, b], distance_m=round(d, 3), step=self.step)

    def flight_mode(self: MissionHost, veh: Vehicle) -> str | None:
        name = getattr(veh, "mode_name", None)
        try:
            return name() if callable(name) else None
        except Exception:  # noqa: BLE001 -- a mode we cannot name is "unknown", not a crash
            return None

    def _obstacles(self: MissionHost) -> list[np.ndarray]:
        """The paths of airborne vehicles we do not command: by mode (see :mod:`.modes`); a lost one
        is assumed to fly on to our last setpoint and hold there, its offboard-loss failsafe."""
        out = []
        for veh in self.vehicles:
            s = veh.sysid
            if s in self.commander.wanted:
                continue
            p = self.last_positions.get(s)
            if p is None or not veh.state.in_air and self.alive(s):
                continue
            if self.alive(s):
                out.append(obstacle(self.flight_mode(veh), p, self.gcs_cfg.ceiling_m))
                continue
            # lost: still on its way to our last setpoint until its offboard-loss failsafe holds it
            # there (PX4 COM_OF_LOSS_T -> HOLD) -- or, if the last we heard was its own autopilot's
            # mode (a LAND or RTL failsafe), still flying that: silence does not end a descent
            going = self.released_to.get(s)
            out.append(np.array([p, going if going is not None else p]))
            if not veh.in_offboard():
                out.append(obstacle(self.flight_mode(veh), p, self.gcs_cfg.ceiling_m))
        return out

    def leave(self: MissionHost, veh: Vehicle, why: str) -> None:
        """``veh`` leaves the plan now and is no longer commanded (its autopilot flies it)."""
        s = veh.sysid
        self.in_plan.discard(s)
        self.out_of_plan[s] = why
        last = self.commander.commanded(s)
        if last is not None:
            self.released_to[s] = last  # where it was going: a lost vehicle may still fly there
        self.commander.release(s)
        if self.move is not None:
            self.move.leave(s)
        self.spawn(veh.setpoints_stopped())  # MAVSDK would go on re-sending the last one
        log.warning("sysid %d left the plan (%s); re-planning with %d vehicles", s, why, len(self.in_plan))
        self.record("left", sysid=s, reason=why, remaining=sorted(self.in_plan))

    def _stalled(self: MissionHost, s: int, why: str) -> None:
        """Dropped by its move: out of the plan, held in its own column by us (it still follows us)."""
        self.in_plan.discard(s)
        self.out_of_plan[s] = f"stalled: {why}"
        p = self.position(s)
        self.commander.want(s, p if p is not None else self.commander.commanded(s))
        log.warning("sysid %d left the plan (stalled: %s): holds in its column", s, why)
        self.record("left", sysid=s, reason=f"stalled: {why}", remaining=sorted(self.in_plan))

    def _rejoin(self: MissionHost) -> None:
        """At a step boundary: vehicles out of the plan that may come back do (the next move regroups them).

        A stalled vehicle (we still command it) or one heard again after a link loss comes back if
        its autopilot still follows our setpoints.  One whose mode was taken from us comes back only
        if ``gcs.retake_control`` says so (then we stream its hold point and ask for offboard again).
        """
        for veh in self.vehicles:
            s = veh.sysid
            if s in self.in_plan or s not in self.out_of_plan or s in self.stay_out:
                continue
            if self.relief.state.get(s, "plan") != "plan":
                continue  # on its way home (or down) for its battery: not back into the plan
            if not (self.alive(s) and veh.state.in_air and veh.state.armed):
                continue
            following = veh.in_offboard()
            if not following and not self.gcs_cfg.retake_control:
                continue
            p = self.position(s)
            if p is None:
                continue
            self.in_plan.add(s)
            why = self.out_of_plan.pop(s)
            if s not in self.commander.wanted:
                self.commander.want(s, p)
            log.warning(
                "sysid %d rejoins the plan at node %d (it had left: %s)", s, self.nodes.get(s, 0), why
            )
            self.record("rejoined", sysid=s)
            if not following:
                # The grace first: the tick below reads modes, and without it would see the HOLD we are about
                # to take back as "left offboard without our command" and drop the vehicle at once.
                # It lasts while the command is under way (its retries are wall seconds, however fast the
                # vehicles' clock runs), then for two of its heartbeats, which show the mode it took.
                self.retaking[s] = math.inf
                self.tick()  # the hold point streams first (PX4 enters offboard only with a stream)
                self.spawn(self._reenter_offboard(veh))

    async def _reenter_offboard(self: MissionHost, veh: Vehicle) -> None:
        # two of its heartbeats, and at least a wall second: a loaded machine delays the heartbeat that shows
        # the new mode by more than a fast clock's 2 s
        grace = max(self.vclock.wall(2.0), 1.0) + 0.2
        try:
            await veh.set_mode("offboard")
        except (CommandError, AdapterError) as exc:
            log.warning("sysid %d: could not re-enter offboard: %s", veh.sysid, exc)
            grace = (
                0.0  # refused: the next tick reads its mode and it leaves the plan again, not planned with
            )
        finally:
            if veh.sysid in self.retaking:
                self.retaking[veh.sysid] = self.clock() + grace
