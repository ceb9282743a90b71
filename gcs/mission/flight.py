"""The live mission, start to end: wait, check, arm, take off, fly to the start nodes, plan, land.

One coroutine, :meth:`Mission.run`, owns the sequence; the link, the setpoint streams, the
watchdog and the status view are sibling tasks of the same TaskGroup (see ``gcs.serve``).  The
mission never blocks the loop: every wait polls with a short period and renews the setpoint
streams' expiry while it still means them -- if this coroutine stalls, the streams stop.

Operators (the MQTT bridge, ``gcs.bridges.feed``) may pause and resume the planning, change
alpha, or end the mission with a landing or a return (:meth:`Mission.pause` ...); the mission
tells them what it does through two hooks, :attr:`Mission.on_phase` and :attr:`Mission.on_step`,
whose failures are logged and never reach the flight.

The end -- steps done, SIGINT/SIGTERM (:meth:`Mission.request_end`), SIGUSR1 or an operator's
land/rtl -- lands (or returns) every vehicle, and the exit status is 0 only when every vehicle of the mission is on the
ground and disarmed; otherwise non-zero with the reason (:class:`Outcome`).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.config import Config
from gcs.mission.deconflict import hover_points, min_clearance, slot_offsets, transition
from gcs.mission.observe import DetectionBuffer
from gcs.mission.planning import LivePlanner
from gcs.mission.setpoints import SetpointStreams
from gcs.model.randomness import run_streams
from gcs.onboard_limits import OnboardReport
from gcs.records import MissionLog
from gcs.roster import Roster
from gcs.simulation import MissionSpec, start_nodes
from vehicles.adapters.base import AdapterError, Vehicle
from vehicles.adapters.takeoff_guard import ClimbLimits, TakeoffGuard
from vehicles.commands import CommandError
from vehicles.frames import RegionFrame
from vehicles.state import Fleet, LinkState, VehicleClock, VehicleState

log = logging.getLogger("gcs.mission")

CLIMB_DONE_MPS = 0.5  # vertical speed below which a vehicle at its take-off altitude has stopped climbing
PREARM_CHECK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS sensor bits
EXIT_OK, EXIT_NOT_DOWN, EXIT_NO_VEHICLES, EXIT_PREFLIGHT, EXIT_FAILED, EXIT_ABORTED = 0, 3, 4, 5, 6, 130


@dataclass
class Outcome:
    code: int
    reason: str
    summary: dict = field(default_factory=dict)


class OperatorRefused(Exception):
    """An operator command that is valid but cannot be done now (the message says why)."""


@dataclass(frozen=True)
class StepReport:
    """What one planning step decided, for the operators' view (plain values, no references kept)."""

    step: int
    alpha: float
    planner: str
    sysids: list[int]
    nodes: np.ndarray  # (A,) where the step observed
    next_nodes: np.ndarray  # (A,) the plan: where they go next
    next_points: np.ndarray  # (A, 3) the hover points of the plan (slots included)
    beliefs: np.ndarray  # (B, 2)
    velocities: np.ndarray  # (B, 2)
    position_var: np.ndarray  # (B,)
    seen: np.ndarray  # (B,) bool
    believed_g: float  # g_t of this step (believed)
    believed_g_mean: float  # running g so far (believed)
    believed_observed: int


class MissionAbort(Exception):
    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code, self.reason = code, reason


VehicleFactory = Callable[[VehicleState], Vehicle]


class Mission:
    def __init__(self, cfg: Config, fleet: Fleet, frame: RegionFrame, factory: VehicleFactory,
                 streams: SetpointStreams, mission_log: MissionLog | None, vclock: VehicleClock,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg, self.g = cfg, cfg.gcs
        self.fleet, self.frame, self.factory = fleet, frame, factory
        self.streams, self.log, self.vclock, self.clock = streams, mission_log, vclock, clock
        self.tree = cfg.tree_geometry()
        self.planner = LivePlanner(cfg)
        self.roster = Roster.from_config(cfg.gcs)  # which heard sysids may be flown (gcs.vehicles, conflicts)
        self.buffer = DetectionBuffer(frame, fleet.vehicles.get)
        fleet.detection_handlers.append(self.buffer.feed)
        self.vehicles: list[Vehicle] = []  # in slot order
        self.slot: dict[int, int] = {}
        self.nodes: dict[int, int] = {}  # sysid -> current (assigned) node
        self.points: dict[int, np.ndarray] = {}  # sysid -> current commanded point
        self.in_plan: set[int] = set()
        self.phase = "starting"
        self.step = 0
        self.end_reason: str | None = None
        self.aborted = False
        self._end = asyncio.Event()
        self.min_clearance_seen = float("inf")
        self.believed_g = 0.0
        self.failure: str | None = None
        self._latency_mark: tuple[int, float | None, float, float] | None = None
        self.fence_clamps = 0
        self._background: set[asyncio.Future] = set()
        self.end_action = self.g.end_action  # an operator's rtl/land may change it
        self.paused = False
        self.on_phase: Callable[[Mission], None] = lambda m: None
        self.on_step: Callable[[Mission, StepReport], None] = lambda m, r: None
        # Injected by gcs serve: (sysid, flavour) -> OnboardReport (fence uploaded, failsafes checked).
        self.secure_vehicle: Callable[[int, str], Coroutine[Any, Any, OnboardReport]] | None = None
        self.onboard: dict[int, OnboardReport] = {}
        # Injected by gcs serve: sysid -> its routes (links) as the link sees them (vehicles.link.MavLink.routes_of).
        self.routes_of: Callable[[int], list[dict[str, Any]]] = lambda sysid: []
        streams.on_expired = self._on_expired
        self.started = clock()

    # -------------------------------------------------------------- control
    def request_end(self, reason: str) -> None:
        if self.end_reason is None:
            log.warning("mission end requested: %s", reason)
            self.end_reason = reason
            self._end.set()
        else:
            log.error("second end request (%s): stop waiting for the landing", reason)
            self.aborted = True

    # ------------------------------------------------------------ operators
    def pause(self) -> None:
        """Stop planning at the next step boundary; the vehicles hold (streamed) where they are."""
        self._refuse_if_ending("pause")
        self.paused = True
        log.warning("operator: pause")
        self.record("operator", verb="pause", step=self.step)

    def resume(self) -> None:
        self._refuse_if_ending("resume")
        if not self.paused:
            raise OperatorRefused("the mission is not paused")
        self.paused = False
        log.warning("operator: resume")
        self.record("operator", verb="resume", step=self.step)

    def set_alpha(self, alpha: float) -> None:
        """Change the planner's alpha; the next planning step uses it."""
        if not 0.0 <= alpha <= 1.0:
            raise OperatorRefused(f"alpha = {alpha}: must be in [0, 1]")
        self._refuse_if_ending("set_alpha")
        self.planner.alpha = float(alpha)
        log.warning("operator: alpha = %s", alpha)
        self.record("operator", verb="set_alpha", alpha=float(alpha), step=self.step)

    def operator_end(self, action: str) -> None:
        """End the mission now: ``land`` (descend, LAND) or ``return`` (RTL) every vehicle."""
        self._refuse_if_ending("land" if action == "land" else "rtl")
        self.end_action = "land" if action == "land" else "return"
        self.paused = False
        self.record("operator", verb=action, step=self.step)
        self.request_end(f"operator: {'land' if action == 'land' else 'rtl'}")

    def _refuse_if_ending(self, verb: str) -> None:
        if self.end_reason is not None or self.phase == "done":
            raise OperatorRefused(f"{verb}: the mission is already ending ({self.end_reason or 'done'})")

    def _notify(self, hook: Callable[..., None], *args: object) -> None:
        """Tell the operators' view; whatever goes wrong there must not touch the flight."""
        try:
            hook(self, *args)
        except Exception:
            log.exception("operator view hook failed (ignored)")

    def record(self, kind: str, **fields: object) -> None:
        if self.log is not None:
            self.log.record(kind, t=round(self.clock() - self.started, 3), **fields)

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        log.info("phase: %s", phase)
        self.record("phase", phase=phase, step=self.step)
        self._notify(self.on_phase)

    @property
    def poll_s(self) -> float:
        return max(0.005, min(0.05, self.vclock.wall(self.g.setpoint_expiry_s) / 4))

    def alive(self, sysid: int) -> bool:
        v = self.fleet.vehicles.get(sysid)
        return v is not None and v.link is LinkState.OK

    def position(self, sysid: int) -> np.ndarray | None:
        v = self.fleet.vehicles.get(sysid)
        p = self.frame.position(v) if v is not None else None
        return None if p is None else np.array(p)

    def _command(self, sysid: int, p: np.ndarray) -> None:
        """Every commanded position goes through here: kept inside the geofence and under the ceiling."""
        m = self.g.geofence_margin_m
        lo = (-m, -m, 0.0)
        hi = (self.tree.length + m, self.tree.width + m, self.g.ceiling_m)
        q = np.clip(np.asarray(p, dtype=float), lo, hi)
        if not np.allclose(q, p):
            self.fence_clamps += 1
            log.error("sysid %d: setpoint %s outside the fence/ceiling, clamped to %s", sysid, np.round(p, 1),
                      np.round(q, 1))
        self.points[sysid] = q
        self.streams.set(sysid, (float(q[0]), float(q[1]), float(q[2])))

    def _on_expired(self, veh: Vehicle) -> None:
        self.record("setpoint_expired", sysid=veh.sysid)
        self._spawn(veh.setpoints_stopped())

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        """A short side job (a mode change, a stop) that must not hold up the mission's own loop."""
        task = asyncio.ensure_future(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    # ------------------------------------------------------------------ run
    async def run(self) -> Outcome:
        try:
            await self._wait_for_vehicles()
            await self._preflight()
            await self._take_off()
            if not self._end.is_set():
                await self._fly_plan()
        except MissionAbort as exc:
            if exc.code in (EXIT_NO_VEHICLES, EXIT_PREFLIGHT):
                self.record("end", code=exc.code, reason=exc.reason)
                return Outcome(exc.code, exc.reason, self.summary())
            self.end_reason = self.end_reason or exc.reason
        except (CommandError, AdapterError) as exc:
            log.error("mission failed: %s", exc)
            self.failure = str(exc)
            self.end_reason = self.end_reason or f"failed: {exc}"
        return await self._finish()

    # ----------------------------------------------------------- wait/check
    async def _wait_for_vehicles(self) -> None:
        self.set_phase("waiting for vehicles")
        want = self.cfg.mission.mavs
        deadline = self.clock() + self.g.wait_timeout_s
        while True:
            ready = self.roster.eligible(self.fleet, sorted(
                v.sysid for v in self.fleet.alive() if v.lat is not None and v.home is not None))
            if len(ready) >= want:
                self.vclock.follow(ready[:want])  # the clock of exactly the vehicles about to fly
                if self.vclock.known:
                    break
            if self._end.is_set():
                raise MissionAbort(EXIT_NO_VEHICLES, f"ended while waiting for vehicles ({self.end_reason})")
            if self.clock() > deadline:
                raise MissionAbort(EXIT_NO_VEHICLES, f"only {len(ready)} of {want} vehicles ready (heartbeat, "
                                   f"position and home) after {self.g.wait_timeout_s:.0f} s")
            await asyncio.sleep(0.05)
        chosen = ready[:want]
        self.vclock.follow(set(chosen))  # from now on no other sender's time_boot_ms sets the clock
        log.info("flying sysids %s (vehicle clock x%.2f)", chosen, self.vclock.scale)
        for i, sysid in enumerate(chosen):
            v = self.factory(self.fleet.vehicles[sysid])
            self.vehicles.append(v)
            self.slot[sysid] = i
            self.streams.add(v)
        await asyncio.gather(*(v.prepare(self.g.telemetry_hz) for v in self.vehicles))
        self.record("vehicles", sysids=chosen, adapters={v.sysid: v.name for v in self.vehicles},
                    clock_scale=self.vclock.scale)

    async def _preflight(self) -> None:
        self.set_phase("pre-flight checks")
        problems = []
        for veh in self.vehicles:
            s = veh.state
            if s.gps_fix < self.g.min_gps_fix:
                problems.append(f"sysid {s.sysid}: GPS fix {s.gps_fix} < {self.g.min_gps_fix}")
            if s.battery_remaining is not None and s.battery_remaining < self.g.min_battery:
                problems.append(f"sysid {s.sysid}: battery {s.battery_remaining:.0%} < {self.g.min_battery:.0%}")
            if s.armed or s.in_air:
                problems.append(f"sysid {s.sysid}: already armed or in the air")
            if s.sensors_enabled & PREARM_CHECK and not s.sensors_health & PREARM_CHECK:
                problems.append(f"sysid {s.sysid}: not armable (pre-arm checks fail; {s.statustext or 'no reason given'})")
        if problems:
            raise MissionAbort(EXIT_PREFLIGHT, "; ".join(problems))
        await self._secure_onboard()
        self.planner.warm_up()

    async def _secure_onboard(self) -> None:
        """Every vehicle carries the fence and the failsafe policy before it flies (gcs/onboard_limits.py)."""
        if self.secure_vehicle is None:
            return
        self.set_phase("uploading fence, checking failsafes")
        reports = await asyncio.gather(*(self.secure_vehicle(v.state.sysid, v.state.flavour) for v in self.vehicles))
        for r in reports:
            self.onboard[r.sysid] = r
            self.record("onboard", **r.as_record())
        problems = [p for r in reports for p in r.problems]
        if problems:
            raise MissionAbort(EXIT_PREFLIGHT, "\n".join(problems))

    async def _take_off(self) -> None:
        self.set_phase("arming")
        await asyncio.gather(*(v.arm() for v in self.vehicles))
        self.set_phase("taking off")
        spacing = self.g.vertical_spacing_m
        alts = {v.sysid: self.g.takeoff_altitude_m + self.slot[v.sysid] * spacing for v in self.vehicles}
        guard = TakeoffGuard({s: ClimbLimits(a, self.g.takeoff_margin_m, self.g.ceiling_m) for s, a in alts.items()})
        by_sysid = {v.sysid: v for v in self.vehicles}
        await asyncio.gather(*(v.takeoff(alts[v.sysid]) for v in self.vehicles))

        def up(sysid: int) -> bool:
            v = self.fleet.vehicles[sysid]
            # ... and no longer climbing: one passing its altitude on the way up (param 7 misread) is not "up"
            return (v.relative_alt is not None and abs(v.relative_alt - alts[sysid]) < max(1.0, self.g.arrive_tolerance_m)
                    and abs(v.velocity_ned[2]) < CLIMB_DONE_MPS)

        def climbed() -> bool:
            for s in guard.check(self.fleet.vehicles):  # past its limit: stop it now, the stream brings it down
                self.record("takeoff_guard", sysid=s, why=guard.tripped[s])
                self._spawn(self._stop_climb(by_sysid[s]))
            return all(up(v.sysid) or v.sysid in guard.tripped for v in self.vehicles if self.alive(v.sysid))

        await self._wait_until(climbed, self.g.step_timeout_s, "take-off")
        # Hold at their layers, start the streams, then switch to offboard (PX4: only with a stream).
        for veh in self.vehicles:
            p = self.position(veh.sysid)
            if p is None:
                raise MissionAbort(EXIT_NOT_DOWN, f"sysid {veh.sysid}: no position after take-off")
            p[2] = alts[veh.sysid]  # a vehicle the guard stopped higher up comes down to its layer
            self._command(veh.sysid, p)
        await self._sleep_vehicle(3.0 / self.g.setpoint_hz)
        self.set_phase("entering offboard")
        await self._renewing(asyncio.gather(*(v.set_mode("offboard") for v in self.vehicles)))
        await self._wait_until(lambda: all(v.in_offboard() for v in self.vehicles if self.alive(v.sysid)),
                               5.0, "offboard")
        self.in_plan = {v.sysid for v in self.vehicles if self.alive(v.sysid)}

    # ----------------------------------------------------------------- plan
    async def _fly_plan(self) -> None:
        spec = MissionSpec.from_config(self.cfg)
        start = start_nodes(spec, run_streams(self.cfg.simulation.seed, 0).start)
        for veh in self.vehicles:
            self.nodes[veh.sysid] = int(start[self.slot[veh.sysid]])
        self.set_phase("flying to start nodes")
        await self._move(self.nodes)
        last_instant = None
        for t in range(self.cfg.mission.steps):
            if self._end.is_set():
                break
            self.step = t
            if self.paused:
                await self._hold()
                if self._end.is_set():
                    break
            self._rejoin()
            step_start = self.clock()
            if t > 0:
                self.phase = f"step {t + 1}/{self.cfg.mission.steps}: moving"
                await self._move(self.nodes)
            self.phase = f"step {t + 1}/{self.cfg.mission.steps}: observing"
            plan = sorted(s for s in self.in_plan if self.alive(s))
            self.buffer.open(set(plan))
            if self.g.step_policy == "period":
                remaining = self.g.period_s - (self.clock() - step_start) * self.vclock.scale
                await self._sleep_vehicle(max(remaining, self.g.settle_s))
            else:
                await self._sleep_vehicle(self.g.settle_s)
            detections = self.buffer.close()
            if self._end.is_set():
                break  # the end cut this observation short: it is not a step of the mission
            vehicle_time = max((self.fleet.vehicles[s].time_boot_ms for s in plan), default=0) / 1000.0
            now = self.clock()
            dt = 0.0 if last_instant is None else (now - last_instant) * self.vclock.scale
            last_instant = now
            plan = sorted(s for s in self.in_plan if self.alive(s))
            current = np.array([self.nodes[s] for s in plan], dtype=np.int64)
            last_detection = self.buffer.last_at
            alpha = self.planner.alpha
            out = self.planner.step(current, detections, dt)
            self._latency_mark = (t, last_detection, now, self.clock())
            self.record(
                "step", step=t, dt=round(dt, 3), vehicle_time=vehicle_time, alpha=alpha, sysids=plan, nodes=current,
                next_nodes=out.nodes, points={s: self.points[s] for s in plan}, detections=detections,
                tracks=out.beliefs, seen=out.seen, believed_g=out.believed_g,
                believed_observed=out.believed_observed, positions={s: self.position(s) for s in plan},
            )
            self.believed_g = out.believed_g
            for s, k in zip(plan, out.nodes):
                self.nodes[s] = int(k)
            self._notify(self.on_step, self._report(t, alpha, plan, current, out))
        if self.end_reason is None:
            self.end_reason = f"{self.cfg.mission.steps} steps done"

    async def _hold(self) -> None:
        """Paused: no planning, every vehicle keeps its current setpoint, streamed and renewed.

        Holding is an active decision of the mission, so the streams are renewed (not left to
        expire -- an expired stream would hand the vehicles to the autopilot's failsafe).
        """
        self.set_phase("paused")
        while self.paused and not self._end.is_set() and not self.aborted:
            self._rejoin()
            self.streams.renew()
            await asyncio.sleep(self.poll_s)
        self.streams.renew()
        if not self._end.is_set():
            self.set_phase(f"step {self.step + 1}/{self.cfg.mission.steps}: resumed")

    def _report(self, t: int, alpha: float, plan: list[int], current: np.ndarray, out) -> StepReport:
        offsets = slot_offsets(len(self.vehicles), self.g.spread_m, self.g.vertical_spacing_m)
        points = hover_points(self.tree, [int(k) for k in out.nodes], [self.slot[s] for s in plan], offsets)
        tracker = self.planner.tracker
        return StepReport(
            step=t, alpha=alpha, planner=self.cfg.planner.name, sysids=list(plan), nodes=current.copy(),
            next_nodes=np.asarray(out.nodes).copy(), next_points=np.asarray(points, dtype=float).reshape(-1, 3),
            beliefs=out.beliefs, velocities=tracker.mean[0][:, [1, 3]].copy(), position_var=tracker.cov[0][:, 0].copy(),
            seen=out.seen, believed_g=out.believed_g, believed_g_mean=self.planner.believed_g_mean,
            believed_observed=out.believed_observed,
        )

    def _rejoin(self) -> None:
        """Lost vehicles leave the plan; vehicles heard again and still flying offboard rejoin it."""
        for veh in self.vehicles:
            s = veh.sysid
            if s in self.in_plan and not self.alive(s):
                self.in_plan.discard(s)
                self.streams.stop(s)
                self._spawn(veh.setpoints_stopped())  # MAVSDK would go on re-sending the last one
                log.warning("sysid %d left the plan (link lost); re-planning with %d vehicles", s, len(self.in_plan))
                self.record("left", sysid=s, remaining=sorted(self.in_plan))
            elif s not in self.in_plan and self.alive(s) and veh.state.in_air and veh.state.armed:
                self.in_plan.add(s)
                p = self.position(s)
                if p is not None:
                    self._command(s, p)
                log.warning("sysid %d rejoins the plan at node %d", s, self.nodes.get(s, 0))
                self.record("rejoined", sysid=s)
                if not veh.in_offboard():
                    self._spawn(self._reenter_offboard(veh))

    async def _stop_climb(self, veh: Vehicle) -> None:
        try:
            await veh.stop_climb()
        except (CommandError, AdapterError) as exc:
            log.error("sysid %d: could not stop the climb: %s", veh.sysid, exc)

    async def _reenter_offboard(self, veh: Vehicle) -> None:
        try:
            await veh.set_mode("offboard")
        except (CommandError, AdapterError) as exc:
            log.warning("sysid %d: could not re-enter offboard: %s", veh.sysid, exc)

    async def _move(self, nodes: dict[int, int]) -> None:
        """Fly the vehicles in the plan to their slots at ``nodes`` through the three safe phases."""
        plan = sorted(s for s in self.in_plan if self.alive(s))
        if not plan:
            raise MissionAbort(EXIT_NOT_DOWN, "no vehicle left on the link")
        offsets = slot_offsets(len(self.vehicles), self.g.spread_m, self.g.vertical_spacing_m)
        target = hover_points(self.tree, [nodes[s] for s in plan], [self.slot[s] for s in plan], offsets)
        current = np.array([self.points[s] for s in plan])
        budget = self.g.step_timeout_s
        if self.g.step_policy == "period":  # the move must leave time to observe before the period ends
            budget = min(budget, max(self.g.period_s - self.g.settle_s, 0.1))
        deadline = self.clock() + self.vclock.wall(budget)
        for waypoints in transition(current, target):
            for s, p in zip(plan, waypoints):
                self._command(s, p)
            self._record_latency()
            await self._wait_until(lambda: self._arrived(plan), None, "move", deadline=deadline)
            if self._end.is_set():
                return

    def _record_latency(self) -> None:
        """Planning latency of the step just planned: last detection in -> its setpoints out."""
        if self._latency_mark is None:
            return
        step, last_detection, closed, planned = self._latency_mark
        self._latency_mark = None
        out = self.clock()
        self.record("latency", step=step, plan_s=planned - closed, close_to_setpoints_s=out - closed,
                    detection_to_setpoints_s=None if last_detection is None else out - last_detection,
                    vehicles=len(self.in_plan))

    def _arrived(self, plan: list[int]) -> bool:
        tol = self.g.arrive_tolerance_m
        positions = []
        ok = True
        for s in plan:
            if not self.alive(s):
                continue
            p = self.position(s)
            if p is None:
                return False
            positions.append(p)
            if np.linalg.norm(p - self.points[s]) > tol:
                ok = False
        if len(positions) > 1:
            self.min_clearance_seen = min(self.min_clearance_seen, min_clearance(np.array(positions)))
        return ok

    # ---------------------------------------------------------------- waits
    async def _wait_until(self, cond: Callable[[], bool], timeout_vehicle_s: float | None, what: str,
                          deadline: float | None = None, ignore_end: bool = False) -> bool:
        if deadline is None:
            deadline = self.clock() + self.vclock.wall(timeout_vehicle_s or 0.0)
        while not cond():
            self.streams.renew()
            if self._end.is_set() and not ignore_end:
                return False
            if self.aborted:
                return False
            if self.clock() > deadline:
                log.warning("%s: timed out", what)
                self.record("timeout", what=what, step=self.step)
                return False
            await asyncio.sleep(self.poll_s)
        self.streams.renew()
        return True

    async def _renewing(self, aw: Awaitable[Any]) -> Any:
        """Await commands (re-sent for seconds on a lossy link) while the streams keep their expiry."""
        task = asyncio.ensure_future(aw)
        try:
            while not task.done():
                self.streams.renew()
                await asyncio.wait({task}, timeout=self.poll_s)
            self.streams.renew()
            return task.result()
        finally:
            task.cancel()

    async def _sleep_vehicle(self, seconds: float) -> None:
        end = self.clock() + self.vclock.wall(seconds)
        while self.clock() < end and not self._end.is_set():
            self.streams.renew()
            await asyncio.sleep(min(self.poll_s, max(0.0, end - self.clock())))
        self.streams.renew()

    # ------------------------------------------------------------------ end
    async def _descend(self) -> None:
        """Before LAND: a fast descent in place, in offboard, to the take-off layers.

        LAND sinks at MPC_LAND_SPEED (~0.7 m/s) all the way; from the root's altitude that is minutes.
        A vertical descent in each vehicle's own column is as safe as the phases of a step.
        """
        flying = [v.sysid for v in self.vehicles if v.sysid in self.points and self.alive(v.sysid)
                  and v.in_offboard()]
        if not flying or self.aborted:
            return
        self.set_phase("descending")
        for s in flying:
            p = self.points[s].copy()
            p[2] = min(p[2], self.g.takeoff_altitude_m + self.slot[s] * self.g.vertical_spacing_m)
            self._command(s, p)
        await self._wait_until(lambda: self._arrived(flying), self.g.land_timeout_s, "descent", ignore_end=True)

    async def _finish(self) -> Outcome:
        if self.end_action == "land":
            await self._descend()
        self.set_phase("landing" if self.end_action == "land" else "returning")
        self.streams.stop_all()
        flying = [v for v in self.vehicles if self.alive(v.sysid) and (v.state.armed or v.state.in_air)]

        async def bring_down(v: Vehicle) -> None:
            try:
                await v.setpoints_stopped()
                if self.end_action == "land":
                    await v.land()
                else:
                    await v.return_to_launch()
            except (CommandError, AdapterError) as exc:
                log.error("sysid %d: could not command the landing: %s", v.sysid, exc)

        await asyncio.gather(*(bring_down(v) for v in flying))

        def down(v: Vehicle) -> bool:
            return v.state.on_ground and not v.state.armed

        await self._wait_until(lambda: all(down(v) for v in self.vehicles if self.alive(v.sysid)),
                               self.g.land_timeout_s, "landing", ignore_end=True)
        for v in self.vehicles:  # landed but still armed: disarm explicitly
            if self.alive(v.sysid) and v.state.on_ground and v.state.armed:
                try:
                    await v.disarm()
                except (CommandError, AdapterError) as exc:
                    log.error("sysid %d: disarm failed: %s", v.sysid, exc)
        await self._wait_until(lambda: all(down(v) for v in self.vehicles if self.alive(v.sysid)), 5.0, "disarm",
                               ignore_end=True)
        problems = []
        for v in self.vehicles:
            if not self.alive(v.sysid):
                problems.append(f"sysid {v.sysid} lost (state unknown)")
            elif not down(v):
                problems.append(f"sysid {v.sysid} not down and disarmed ({'armed' if v.state.armed else 'disarmed'}, "
                                f"landed_state {v.state.landed_state})")
        self.phase = "done"
        if self.aborted and problems:
            code, reason = EXIT_ABORTED, f"aborted: {'; '.join(problems)}"
        elif problems:
            code, reason = EXIT_NOT_DOWN, "; ".join(problems)
        elif self.failure is not None:
            code, reason = EXIT_FAILED, "mission failed, every vehicle down and disarmed"
        else:
            code, reason = EXIT_OK, "all vehicles down and disarmed"
        summary = self.summary()
        self.record("end", code=code, reason=reason, end_reason=self.end_reason, summary=summary)
        return Outcome(code, f"{self.end_reason}: {reason}" if self.end_reason else reason, summary)

    def summary(self) -> dict:
        return {
            "steps": self.planner.steps,
            "believed_g": self.planner.believed_g_mean,
            "vehicles": [v.sysid for v in self.vehicles],
            "lost": sorted(v.sysid for v in self.vehicles if not self.alive(v.sysid)),
            "detections": self.buffer.used,
            "setpoints_expired": sum(s.expired_count for s in self.streams.streams.values()),
            "fence_clamps": self.fence_clamps,
            "onboard": {str(k): r.as_record() for k, r in self.onboard.items()},
            "min_clearance_m": None if self.min_clearance_seen == float("inf") else self.min_clearance_seen,
            "end_reason": self.end_reason,
        }
