"""Missions longer than a battery: planned returns, spares that relieve, a plan whose A changes in the air.

Per vehicle, every tick (:meth:`Relief.tick`), the battery the GCS believes (:mod:`gcs.fleet.battery`)
against the energy to get home from where it is: descending in its own column to the *return
altitude* (below every hover layer of the plan, so nothing of the plan is in its way), crossing to its
home pad there, landing -- at its own speeds -- plus ``[gcs] battery_reserve``.  When the two meet the
vehicle leaves the plan for home, flown by the GCS through the safety layer (never a straight RTL
through the others' layers), lands on its pad and is disarmed.  A spare -- a vehicle of the mission
ready on the ground with a full battery -- is then armed and climbs in its own column to the layer of
the slot it takes over (free once the leaver is down at the return altitude), and joins the plan at
the next step at the node the planner ranks first for it (:func:`gcs.model.planners.entry.entry_node`).
A landed vehicle whose battery reads full again (a swap) is a spare again.  Without spares the plan
goes on with fewer MAVs and the mission ends, every vehicle down, when none is left.

States (``Relief.state``): plan, queued (for a return layer), homing, landing, landed, spare, launching,
ready.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from gcs.config_gcs import GcsConfig
from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.adapters.takeoff_guard import ClimbLimits, overshoot
from gcs.fleet.battery import Batteries, BatteryView
from gcs.fleet.frames import RegionFrame
from gcs.fleet.speeds import Speeds
from gcs.mission.homing import ReturnFlights
from gcs.mission.moves import Move
from gcs.mission.safe_setpoints import Commander
from gcs.model.endurance import latest_departures, return_layers
from gcs.model.transit import leg_seconds
from vehicles.protocols.commands import CommandError

log = logging.getLogger("gcs.relief")

RETURN_FACTOR = 1.5  # the way home costs this much more than hovering as long (approach, holds, headwind)
CLIMB_DONE_MPS = 0.5
AIRBORNE_M = 1.0


class ReliefHost(Protocol):
    """What the relief needs of the mission: public, narrow."""

    vehicles: list[Vehicle]
    in_plan: set[int]
    out_of_plan: dict[int, str]
    slot: dict[int, int]
    nodes: dict[int, int]
    commander: Commander
    move: Move | None

    def position(self, sysid: int) -> np.ndarray | None: ...
    def alive(self, sysid: int) -> bool: ...
    def record(self, kind: str, **fields: object) -> None: ...
    def spawn(self, coro: Coroutine[Any, Any, None]) -> None: ...
    def leg_timeout(self, sysid: int, a: np.ndarray, b: np.ndarray) -> float: ...
    async def enter_offboard(self, veh: Vehicle) -> None: ...
    def journal_now(self) -> None: ...


@dataclass
class Launch:
    """A spare's way up: arm and take-off command (a task), the climb, the hold, offboard."""

    slot: int
    altitude: float
    task: asyncio.Future | None = None
    offboard: asyncio.Future | None = None
    started: float = 0.0


def return_seconds(speeds: Speeds, position: np.ndarray, home: np.ndarray, return_alt: float) -> float:
    """Vehicle seconds home: down in its column to ``return_alt``, across at it, then the landing."""
    down = max(0.0, float(position[2]) - return_alt)
    across = math.hypot(float(home[0] - position[0]), float(home[1] - position[1]))
    return (
        float(leg_seconds(np.array(down), speeds.down, speeds.accel))
        + float(leg_seconds(np.array(across), speeds.horizontal, speeds.accel))
        + return_alt / speeds.land
    )


class Relief(ReturnFlights):
    """The batteries, the returns, the spares and the joins of one mission (see the module docstring)."""

    def __init__(
        self,
        host: ReliefHost,
        cfg: GcsConfig,
        mavs: int,
        frame: RegionFrame,
        return_alt: float,
        speeds: Callable[[int], Speeds],
        scale: Callable[[], float],
        clock: Callable[[], float],
    ) -> None:
        self.host, self.cfg, self.mavs, self.frame = host, cfg, mavs, frame
        self.return_alt, self.speeds, self.scale, self.clock = return_alt, speeds, scale, clock
        # one return at a time, at the return altitude: every way home ends among the pads, which lie close
        # together (a few metres apart), so two returns at once would meet there whatever their layers; a
        # returner waits where it is for the one before it (the departures are scheduled for exactly that)
        self.layers = list(return_layers(return_alt))
        self.layer_of: dict[int, int] = {}
        self._vehicle_s, self._wall = 0.0, clock()
        self.batteries = Batteries(cfg.battery_endurance_s, cfg.battery_unknown == "estimate")
        self.state: dict[int, str] = {}
        self.homing: dict[int, Move] = {}
        self.paths: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # a returner's descent and crossing
        self.retries: dict[int, int] = {}  # homing restarts after being held up on the way
        self._waiting_for: dict[int, int] = {}  # a queued returner -> the return its way would cross
        self.launches: dict[int, Launch] = {}
        self.landed_at: dict[int, float] = {}
        self.homes: dict[int, np.ndarray] = {}
        self.returns = self.joins = self.swaps = 0
        self.flown_s = 0.0
        self._last = 0.0
        self.view: dict[int, BatteryView] = {}
        self.return_in_s: dict[int, float] = {}  # sysid -> vehicle seconds until it must go home

    # ------------------------------------------------------------------ set-up
    def enrol(self, sysids_in_plan: list[int], spares: list[int]) -> None:
        """The mission's vehicles and its spares; each battery looked at once on the ground (its cells are
        counted from its resting voltage, which later readings in the air are checked against)."""
        for s in sysids_in_plan:
            self.state[s] = "plan"
        for s in spares:
            self.state[s] = "spare"
        now = self.vehicle_now()
        for veh in self.host.vehicles:
            st = veh.state
            if veh.sysid in self.state and not (st.armed and st.in_air):
                self.view[veh.sysid] = self.batteries.update(
                    veh.sysid, now, st.battery_remaining, st.voltage, False
                )

    def check_pads(self, tree: Any) -> list[str]:
        """Pads under a node's hover points: a return or a take-off there waits on whoever hovers above (its
        column is an obstacle the safety layer keeps the others from) -- warned, with the distance needed."""
        clear = self.cfg.spread_m + self.cfg.separation_m + self.cfg.arrive_tolerance_m
        out = []
        for veh in self.host.vehicles:
            pad = self.home_of(veh)
            if pad is None:
                continue
            d = np.hypot(tree.centre[:, 0] - pad[0], tree.centre[:, 1] - pad[1])
            k = int(np.argmin(d))
            if d[k] < clear:
                out.append(
                    f"sysid {veh.sysid}'s pad ({pad[0]:.0f}, {pad[1]:.0f}) lies {d[k]:.1f} m from node {k}'s "
                    f"centre, under its hover points: its returns and take-offs wait on the vehicles above "
                    f"(pads {clear:.0f} m or more from every node centre; the emulator's [emulator] spawn_x, "
                    "spawn_y)"
                )
        for line in out:
            log.warning("%s", line)
        return out

    def home_of(self, veh: Vehicle) -> np.ndarray | None:
        """The vehicle's pad in the region frame (learnt once: where its HOME_POSITION says)."""
        h = self.homes.get(veh.sysid)
        if h is None and veh.state.home is not None:
            h = self.homes[veh.sysid] = np.array(self.frame.to_enu(*veh.state.home))
        return h

    def remaining(self, sysid: int) -> float | None:
        view = self.view.get(sysid)
        return None if view is None else view.remaining

    @property
    def spares(self) -> list[int]:
        return sorted(s for s, st in self.state.items() if st == "spare")

    def airborne_in_plan(self) -> int:
        return sum(1 for st in self.state.values() if st in ("plan", "launching", "ready"))

    def waiting(self) -> bool:
        """Whether anyone may still join -- a spare, a launch, one ready, or one on its way down or landed whose
        pack may yet be swapped (for ``battery_swap_wait_s`` after it landed): the mission waits rather than ends."""
        if any(st in ("spare", "launching", "ready") for st in self.state.values()):
            return True
        now = self.vehicle_now()
        if any(st in ("queued", "homing", "landing") for st in self.state.values()):
            return True
        return any(
            st == "landed" and now - self.landed_at.setdefault(s, now) < self.cfg.battery_swap_wait_s
            for s, st in self.state.items()
        )

    def vehicle_now(self) -> float:
        """Vehicle seconds since the relief began: wall time at the vehicles' clock rate, step by step."""
        wall = self.clock()
        self._vehicle_s += (wall - self._wall) * self.scale()
        self._wall = wall
        return self._vehicle_s

    def ending_tick(self, positions: dict[int, np.ndarray | None]) -> None:
        """While the mission ends: returns already on their way go on home and land (their path is safe);
        nothing is judged or launched any more."""
        self._depart_queued(positions)
        for veh in self.host.vehicles:
            state = self.state.get(veh.sysid)
            if state == "homing":
                self._home(veh, positions.get(veh.sysid))
            elif state == "landing":
                self._landing(veh)

    def homeward(self) -> set[int]:
        """Sysids on their way home (the ending leaves them to the relief)."""
        return {s for s, st in self.state.items() if st in ("queued", "homing", "landing")}

    def stop(self) -> None:
        """The mission ends: no launch goes on (the ending lands whoever is up)."""
        for launch in self.launches.values():
            for task in (launch.task, launch.offboard):
                if task is not None and not task.done():
                    task.cancel()

    # ------------------------------------------------------------------ every tick
    def tick(self, positions: dict[int, np.ndarray | None]) -> None:
        now = self.vehicle_now()
        dt, self._last = max(0.0, now - self._last), now
        by_sysid = {v.sysid: v for v in self.host.vehicles}
        judged: list[tuple[float, Vehicle]] = []
        for s, veh in by_sysid.items():
            st = veh.state
            airborne = st.armed and st.in_air
            if airborne:
                self.flown_s += dt
            view = self.view[s] = self.batteries.update(s, now, st.battery_remaining, st.voltage, airborne)
            state = self.state.get(s)
            p = positions.get(s)
            if state == "plan" and airborne:
                judged.append((self._deadline(veh, view, p), veh))
            elif state == "homing":
                self._home(veh, p)
            elif state == "landing":
                self._landing(veh)
            elif state == "landed":
                self._swap(veh, view)
            elif state == "launching":
                self._climb(veh, p)
        for veh, (start_s, leave) in sorted(
            self._departures(judged, positions).items(), key=lambda kv: kv[1][0]
        ):
            self._judge(veh, self.view[veh.sysid], positions.get(veh.sysid), start_s, leave)
        self._depart_queued(positions)
        if self.airborne_in_plan() < self.mavs:
            self._launch_spare(by_sysid)

    def _departures(
        self, judged: list[tuple[float, Vehicle]], positions: dict[int, np.ndarray | None]
    ) -> dict[Vehicle, tuple[float, bool]]:
        """Each vehicle's latest departure home (vehicle s from now) and whether it must go now: the return layers
        shared, the returns under way and waiting counted (:func:`gcs.model.endurance.latest_departures`, the
        offline twin's rule too)."""
        if not judged:
            return {}
        deadline = np.array([[d for d, _ in judged]])
        home = np.array([[self._layer_s(veh, positions.get(veh.sysid)) for _, veh in judged]])
        starts, leave = latest_departures(
            deadline, home, np.ones_like(deadline, dtype=bool), self._layers_free_s(positions)[None, :]
        )
        return {veh: (float(starts[0, i]), bool(leave[0, i])) for i, (_, veh) in enumerate(judged)}

    def _way_home_s(self, veh: Vehicle, p: np.ndarray | None) -> float:
        home = self.home_of(veh)
        return (
            0.0
            if p is None or home is None
            else return_seconds(self.speeds(veh.sysid), p, home, self.return_alt)
        )

    def _layer_s(self, veh: Vehicle, p: np.ndarray | None) -> float:
        """Vehicle s a return holds its layer: longer than the way home's kinematics (approach, settling, a loaded
        machine), so counted at the margin the battery rule gives the way home."""
        return RETURN_FACTOR * self._way_home_s(veh, p)

    def _layers_free_s(self, positions: dict[int, np.ndarray | None]) -> np.ndarray:
        """Per return layer, vehicle s until it is free: its returner's trip, then each waiting returner's."""
        free = np.zeros(max(1, len(self.layers)))
        for s, k in self.layer_of.items():
            veh = self._vehicle(s)
            if veh is not None:
                free[k] = self._layer_s(veh, positions.get(s))
        for veh in self.host.vehicles:
            if self.state.get(veh.sysid) == "queued":
                k = int(np.argmin(free))
                free[k] += self._layer_s(veh, positions.get(veh.sysid))
        return free

    def _vehicle(self, sysid: int) -> Vehicle | None:
        return next((v for v in self.host.vehicles if v.sysid == sysid), None)

    def _deadline(self, veh: Vehicle, view: BatteryView, p: np.ndarray | None) -> float:
        """Vehicle s until its battery covers no more than the way home and the reserve (no queue counted)."""
        home = self.home_of(veh)
        if p is None or home is None or view.remaining is None:
            return -math.inf
        home_s = return_seconds(self.speeds(veh.sysid), p, home, self.return_alt)
        slack = view.remaining - view.drain_per_s * home_s * RETURN_FACTOR - self.cfg.battery_reserve
        return slack / view.drain_per_s if view.drain_per_s > 0 else math.inf

    def _judge(
        self, veh: Vehicle, view: BatteryView, p: np.ndarray | None, start_s: float, leave: bool
    ) -> None:
        """Home now if its latest departure (:meth:`_departures`) has come, or its return layer would be late."""
        s = veh.sysid
        if p is None or self.home_of(veh) is None:
            return
        if view.remaining is None:
            self.send_home(veh, f'battery unknown ({view.why}; [gcs] battery_unknown = "refuse")')
            return
        self.return_in_s[s] = max(0.0, start_s) if math.isfinite(start_s) else math.inf
        if not leave:
            return
        home_s = self._way_home_s(veh, p)
        early_s = self._deadline(veh, view, p) - max(
            0.0, start_s
        )  # before its own limit: the layers are shared
        why = (
            f"battery {view.remaining:.0%} ({view.source}): {view.drain_per_s * home_s * RETURN_FACTOR:.0%} to get "
            f"home + reserve {self.cfg.battery_reserve:.0%}"
            + (f"; {early_s:.0f} s before its own limit, the return layers shared" if early_s > 1.0 else "")
        )
        if veh.in_offboard():
            self.send_home(veh, why)
        else:  # its autopilot flies it (it left the plan to HOLD, say): it lands where it is, in its column
            self.state[s] = "landing"
            self.returns += 1
            log.warning("sysid %d: %s, and its autopilot flies it: LAND where it is", s, why)
            self.host.record("battery_land", sysid=s, why=why, remaining=view.remaining, source=view.source)
            self.host.spawn(self._land(veh))

    def send_home(self, veh: Vehicle, why: str) -> None:
        """Out of the plan, still ours: down in its column to a return layer of its own, across, then LAND
        (waiting where it is, in its own lattice, while every return layer is taken)."""
        s, h = veh.sysid, self.host
        p = h.position(s)
        if p is None or self.home_of(veh) is None:
            return
        h.in_plan.discard(s)
        h.out_of_plan[s] = f"battery: {why}"
        if h.move is not None:
            h.move.leave(s)
        h.commander.want(s, p)  # hold here until a return layer is free (at once, mostly)
        self.state[s] = "queued"
        self.returns += 1
        log.warning("sysid %d goes home: %s", s, why)
        view = self.view.get(s)
        h.record(
            "battery_return",
            sysid=s,
            why=why,
            remaining=self.remaining(s),
            source=None if view is None else view.source,
            position=[round(float(x), 2) for x in p],
            remaining_in_plan=sorted(h.in_plan),
        )
        h.journal_now()

    def _swap(self, veh: Vehicle, view: BatteryView) -> None:
        if (
            view.source == "reported"
            and view.remaining is not None
            and view.remaining >= self.cfg.battery_full
        ):
            self.swapped(veh.sysid, f"its battery reads {view.remaining:.0%} again")

    def swapped(self, sysid: int, why: str) -> None:
        """A landed vehicle has a fresh battery (it reads full again, or an operator says so): a spare again."""
        if self.state.get(sysid) != "landed":
            return
        self.state[sysid] = "spare"
        self.swaps += 1
        track = self.batteries.tracks.get(sysid)
        if track is not None:
            track.believed, track.history = None, type(track.history)(maxlen=track.history.maxlen)
        self.host.record("swap", sysid=sysid, why=why)
        self.host.journal_now()
        log.warning("sysid %d is a spare again: %s", sysid, why)

    # ------------------------------------------------------------------ spares up
    def free_slot(self) -> int | None:
        h = self.host
        taken = set()
        for s, st in self.state.items():
            if s not in h.slot:
                continue
            p = h.position(s)
            low = p is not None and p[2] <= self.return_alt + self.cfg.arrive_tolerance_m
            if st in ("plan", "launching", "ready", "queued") or (st == "homing" and not low):
                taken.add(h.slot[s])
        free = [i for i in range(self.mavs) if i not in taken]
        return free[0] if free else None

    def _launch_spare(self, by_sysid: dict[int, Vehicle]) -> None:
        for s in self.spares:
            veh = by_sysid.get(s)
            if veh is None or not self.host.alive(s) or veh.state.armed:
                continue
            slot = self.free_slot()
            if slot is None:
                return
            self.host.slot[s] = slot
            alt = self.cfg.takeoff_altitude_m + slot * self.cfg.vertical_spacing_m
            launch = self.launches[s] = Launch(slot, alt, started=self.clock())
            launch.task = asyncio.ensure_future(self._arm_and_take_off(veh, alt))
            self.state[s] = "launching"
            self.host.record("launch", sysid=s, slot=slot, altitude=alt, battery=self.remaining(s))
            self.host.journal_now()
            log.warning("sysid %d (spare) takes off for slot %d", s, slot)
            return

    async def _arm_and_take_off(self, veh: Vehicle, alt: float) -> None:
        """Arm (asked again while refused: a spare's autopilot may still be settling), then take off at once."""
        for attempt in range(10):
            try:
                await veh.prepare_takeoff()
                await veh.arm()
                await veh.takeoff(alt)
                return
            except (CommandError, AdapterError) as exc:
                log.info("sysid %d: spare launch attempt %d: %s", veh.sysid, attempt + 1, exc)
                await asyncio.sleep(1.0)
        raise AdapterError(f"sysid {veh.sysid}: the spare could not be armed and taken off")

    def _climb(self, veh: Vehicle, p: np.ndarray | None) -> None:
        s, launch = veh.sysid, self.launches[veh.sysid]
        if launch.task is not None and launch.task.done() and launch.task.exception() is not None:
            log.error("%s", launch.task.exception())
            self.state[s] = "spare"
            self.host.slot.pop(s, None)
            self.host.record("launch_failed", sysid=s, why=str(launch.task.exception()))
            return
        st = veh.state
        limits = ClimbLimits(launch.altitude, self.cfg.takeoff_margin_m, self.cfg.ceiling_m)
        tripped = overshoot(st, limits)
        up = (
            st.relative_alt is not None
            and abs(st.relative_alt - launch.altitude) < max(1.0, self.cfg.arrive_tolerance_m)
            and abs(st.velocity_ned[2]) < CLIMB_DONE_MPS
        )
        if p is None or not (up or tripped) or launch.task is None or not launch.task.done():
            return
        if (
            launch.offboard is None
        ):  # hold at its layer, its own stream first, then offboard (PX4 needs the stream)
            self.host.commander.want(s, np.array([p[0], p[1], launch.altitude]))
            launch.offboard = asyncio.ensure_future(self.host.enter_offboard(veh))
            return
        if launch.offboard.done():
            if launch.offboard.exception() is not None:
                log.error("sysid %d: the spare did not enter offboard: %s", s, launch.offboard.exception())
                self.host.commander.release(s)
                self.host.spawn(self._land(veh))
                self.state[s] = "landing"
                return
            if veh.in_offboard():
                self.state[s] = "ready"
                self.host.record("ready", sysid=s, slot=launch.slot)

    def join_ready(
        self, beliefs: np.ndarray | None, choose: Callable[[np.ndarray | None, list[int]], int]
    ) -> list[int]:
        """At a step boundary: every spare up and following us joins the plan at the node ``choose`` gives it."""
        joined = []
        h = self.host
        for s, st in sorted(self.state.items()):
            if st != "ready" or not h.alive(s):
                continue
            occupied = [h.nodes[o] for o in h.in_plan if o in h.nodes]
            node = choose(beliefs, occupied)
            h.nodes[s] = node
            h.in_plan.add(s)
            h.out_of_plan.pop(s, None)
            self.state[s] = "plan"
            self.joins += 1
            joined.append(s)
            log.warning("sysid %d joins the plan at node %d (slot %d)", s, node, h.slot[s])
            h.record("join", sysid=s, node=node, slot=h.slot[s], battery=self.remaining(s))
            h.journal_now()
        return joined

    # ------------------------------------------------------------------ the record
    def summary(self) -> dict[str, Any]:
        return {
            "battery_returns": self.returns,
            "joins": self.joins,
            "swaps": self.swaps,
            "lowest_battery_airborne": self.batteries.lowest_airborne,
            "vehicle_time_flown_s": round(self.flown_s, 1),
            "states": {str(s): st for s, st in sorted(self.state.items())},
        }

    def vehicle_report(self, sysid: int) -> dict[str, Any]:
        """For the status view, MQTT and the map: the battery as believed, and when it must go home."""
        view = self.view.get(sysid)
        return {
            "battery": None if view is None else view.remaining,
            "battery_source": None if view is None else view.source,
            "return_in_s": self.return_in_s.get(sysid),
            "relief": self.state.get(sysid),
        }


def return_altitude(cfg: Any) -> float:
    """The altitude returns cross the field at: ``[gcs] return_altitude_m``, else under the lowest hover
    layer (the leaves' z0) by the separation and a metre, never under ``min_altitude_m``."""
    g = cfg.gcs
    if g.return_altitude_m is not None:
        return float(g.return_altitude_m)
    return max(g.min_altitude_m, cfg.z0 - g.separation_m - 1.0)
