"""The way home, flown by the GCS: a returner waits for a return layer, descends in its own column, crosses at
the return altitude to its pad, lands and is disarmed there -- or, when another vehicle hovers under it in its
column, crosses at its own layer first and descends over its pad.

A mixin of :class:`gcs.mission.relief.Relief` (whose state it reads and writes).  Returners depart the most
urgent first (the schedule of :func:`gcs.model.endurance.latest_departures` counts on that order), one per
layer, and not while their way would cross another return still under way (each would hold for the other);
one held up on its way starts home again from where it is, through the same checks, rather than land out
there, where a LAND is no longer deconflicted.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.mission.moves import Move
from gcs.safety.geometry import segment_distance
from vehicles.protocols.commands import CommandError

log = logging.getLogger("gcs.relief")

HOMING_RETRIES = 3  # a returner held up on its way starts home again this often before it lands where it is


class ReturnFlights:
    """Mixed into :class:`~gcs.mission.relief.Relief`; no state of its own."""

    host: Any
    cfg: Any
    state: dict[int, str]

    def _depart_queued(self, positions: dict[int, np.ndarray | None]) -> None:
        """The returners waiting for a layer, the most urgent first (the schedule counted on that order)."""
        queued = [v for v in self.host.vehicles if self.state.get(v.sysid) == "queued"]
        for veh in sorted(queued, key=lambda v: self._urgency(v, positions.get(v.sysid))):
            self._depart(veh)

    def _urgency(self, veh: Vehicle, p: np.ndarray | None) -> float:
        view = self.view.get(veh.sysid)
        return -math.inf if view is None else self._deadline(veh, view, p)

    def _depart(self, veh: Vehicle) -> None:
        """A queued returner with a free return layer starts home: down in its column, across, (then LAND)."""
        s = veh.sysid
        free = [k for k in range(len(self.layers)) if k not in self.layer_of.values()]
        p, home = self.host.position(s), self.home_of(veh)
        if not free or p is None or home is None:
            return
        k = free[0]
        z = min(float(p[2]), self.layers[k])
        pad = np.array([home[0], home[1], z])
        below = self._below(s, p, z)
        if below is None:  # down in its column, then across under every layer of the plan
            turn, stages = np.array([p[0], p[1], z]), ("descend", "across")
        else:  # someone hovers under it: across at its own layer first, then down over its pad
            turn, stages = np.array([home[0], home[1], p[2]]), ("across", "descend")
        crossing = self._crosses_a_return([(p, turn), (turn, pad)])
        if crossing is not None:  # its way would cross another's, at its altitude: it waits for that one
            if self._waiting_for.get(s) != crossing:
                self._waiting_for[s] = crossing
                log.info("sysid %d waits to go home: its way would cross sysid %d's", s, crossing)
            return
        self._waiting_for.pop(s, None)
        self.layer_of[s] = k
        self.paths[s] = [(p.copy(), turn), (turn, pad)]
        self.homing[s] = Move(
            [s],
            p.reshape(1, 3),
            pad.reshape(1, 3),
            self.cfg.arrive_tolerance_m,
            self.cfg.step_timeout_s / max(self.scale(), 1e-3),
            self.clock(),
            stages=[(stages[0], turn.reshape(1, 3)), (stages[1], pad.reshape(1, 3))],
            leg_timeout=self._leg,
        )
        self.state[s] = "homing"
        self.host.record("homing", sysid=s, layer_m=round(z, 2), first=stages[0], below=below)

    def _below(self, sysid: int, p: np.ndarray, z: float) -> int | None:
        """An airborne vehicle in ``sysid``'s column between it and the return altitude ``z``, else None: its
        descent would wait on that one (which may itself wait to go home) until its pack ran out."""
        near = self.cfg.separation_m + self.cfg.arrive_tolerance_m
        for veh in self.host.vehicles:
            q = self.host.position(veh.sysid)
            if veh.sysid == sysid or q is None or not veh.state.in_air:
                continue
            if math.hypot(q[0] - p[0], q[1] - p[1]) < near and z - near < q[2] < p[2]:
                return veh.sysid
        return None

    def _leg(self, sysid: int, a: np.ndarray, b: np.ndarray) -> float:
        return self.host.leg_timeout(sysid, a, b)

    def _crosses_a_return(self, legs: list[tuple[np.ndarray, np.ndarray]]) -> int | None:
        """The sysid of a return under way whose remaining way comes near ``legs`` (its descent in its column,
        its crossing at its layer), else None: two such returns would each hold for the other."""
        near = self.cfg.separation_m + self.cfg.arrive_tolerance_m
        for other, path in self.paths.items():
            q = self.host.position(other)
            if q is None or self.state.get(other) != "homing":
                continue
            on_second = self.homing[other].stage >= 2  # (stage 0 is the move's regroup, where it already is)
            rest = [(q, path[1][1])] if on_second else [(q, path[0][1]), path[1]]
            for a, b in legs:
                for c, d in rest:
                    if float(segment_distance(a, b, c, d)) < near:
                        return other
        return None

    def _home(self, veh: Vehicle, p: np.ndarray | None) -> None:
        s = veh.sysid
        if not veh.in_offboard() or not self.host.alive(
            s
        ):  # its autopilot took it (its own failsafe), or lost
            del self.homing[s]
            self.layer_of.pop(s, None)
            self.paths.pop(s, None)
            self.state[s] = "landing"
            self.host.commander.release(s)
            self.host.record("homing_done", sysid=s, how="taken over by its autopilot, or its link lost")
            return
        mt = self.homing[s].tick(self.clock(), {s: p})
        for sysid, point in mt.desired.items():
            self.host.commander.want(sysid, point)
        if mt.dropped and self.retries.get(s, 0) < HOMING_RETRIES:
            # held up on its way (by another vehicle, say): it starts home again from where it is, through the
            # same checks, rather than land where it is -- a LAND out there is no longer deconflicted
            self.retries[s] = self.retries.get(s, 0) + 1
            del self.homing[s]
            self.layer_of.pop(s, None)
            self.paths.pop(s, None)
            self.state[s] = "queued"
            self.host.commander.want(s, p if p is not None else self.host.commander.commanded(s))
            log.warning(
                "sysid %d: held up on its way home (%s): starting home again (%d of %d)",
                s,
                mt.dropped[0][1],
                self.retries[s],
                HOMING_RETRIES,
            )
            self.host.record("homing_retry", sysid=s, why=mt.dropped[0][1], attempt=self.retries[s])
            return
        if mt.done or mt.dropped:
            why = "at its pad" if mt.done and not mt.dropped else f"stalled on the way ({mt.dropped[0][1]})"
            del self.homing[s]
            self.layer_of.pop(s, None)  # landing in its pad's column: the layer is free for the next one
            self.paths.pop(s, None)
            self.retries.pop(s, None)
            self.state[s] = "landing"
            self.host.commander.release(s)
            self.host.record("homing_done", sysid=s, how=why)
            self.host.spawn(self._land(veh))

    async def _land(self, veh: Vehicle) -> None:
        try:
            await veh.setpoints_stopped()
            await veh.land()
        except (CommandError, AdapterError) as exc:
            log.error("sysid %d: LAND after its return failed: %s", veh.sysid, exc)

    def _landing(self, veh: Vehicle) -> None:
        st = veh.state
        if st.on_ground and not st.armed:
            self.state[veh.sysid] = "landed"
            self.landed_at[veh.sysid] = self.vehicle_now()
            self.host.record("landed_home", sysid=veh.sysid, remaining=self.remaining(veh.sysid))
            self.host.journal_now()
            p, pad = self.host.position(veh.sysid), self.home_of(veh)
            off = None if p is None or pad is None else math.hypot(p[0] - pad[0], p[1] - pad[1])
            where = (
                "on its pad"
                if off is None or off < self.cfg.arrive_tolerance_m
                else f"{off:.0f} m from its pad"
            )
            log.warning("sysid %d down %s and disarmed", veh.sysid, where)
        elif (
            st.on_ground
            and st.armed
            and self.vehicle_now() - self.landed_at.setdefault(veh.sysid, self.vehicle_now()) > 5
        ):
            self.landed_at[veh.sysid] = self.vehicle_now()
            self.host.spawn(self._disarm(veh))

    async def _disarm(self, veh: Vehicle) -> None:
        try:
            await veh.disarm()
        except (CommandError, AdapterError) as exc:
            log.error("sysid %d: disarm on its pad failed: %s", veh.sysid, exc)
