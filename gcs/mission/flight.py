"""The live mission, start to end: wait, check, arm, take off, fly to the start nodes, plan, land.

This module is the *sequencing*; the pieces it sequences live beside it: :mod:`.tick` (the
safety tick: facts, moves, the layer, the monitor), :mod:`.moves` (a move as a per-vehicle state
machine), :mod:`.command` (every setpoint through the safety layer, :mod:`gcs.safety`),
:mod:`.modes` (autopilot modes as facts), :mod:`.operators` (pause, resume, alpha, end),
:mod:`.placement` (node indices to hover points), :mod:`.ending` (the safe ending) and
:mod:`.outcome` (exit codes).  One coroutine, :meth:`Mission.run`, owns the sequence; the link,
the setpoint streams, the watchdog and the status view are sibling tasks of the same TaskGroup
(see ``gcs.serve``).  Every wait of the mission runs :meth:`Mission.tick` at a short period, and
the tick is where the facts are read and the safety guarantees kept:

* link lost, or the autopilot out of OFFBOARD/GUIDED without our command -> out of the plan at
  once (its path becomes an obstacle column for the others' legs);
* the current move's state machine proposes points, the safety layer disposes, the streams send;
* the separation monitor checks the measured positions and brakes a pair that is too close.

If this coroutine stalls, the streams stop by themselves (expiry).  Operators (the MQTT bridge)
may pause, resume, change alpha or end the mission (:meth:`Mission.pause` ...); two hooks,
:attr:`Mission.on_phase` and :attr:`Mission.on_step`, tell them what happens, and their failures
never reach the flight.  Any error the mission did not expect ends in the safe ending with a
non-zero exit (:data:`EXIT_FAILED`), never in an abandoned fleet.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Coroutine
from typing import Any

import numpy as np

from gcs.config import Config
from gcs.fleet.adapters.base import AdapterError, Vehicle
from gcs.fleet.frames import RegionFrame
from gcs.fleet.speeds import Speeds
from gcs.fleet.state import Fleet, LinkState, VehicleClock, VehicleState
from gcs.mission.accounts import MissionAccounts
from gcs.mission.ending import finish
from gcs.mission.journal import Journal, ResumeState, config_hash, find_resumable
from gcs.mission.moves import Move
from gcs.mission.observe import DetectionBuffer
from gcs.mission.offboard import enter_offboard
from gcs.mission.operators import OperatorCommands
from gcs.mission.outcome import (
    EXIT_ABORTED,
    EXIT_FAILED,
    EXIT_NO_VEHICLES,
    EXIT_NOT_DOWN,
    EXIT_OK,
    EXIT_PREFLIGHT,
    MissionAbort,
    OperatorRefused,
    Outcome,
    StepReport,
)
from gcs.mission.pacing import MissionPacing
from gcs.mission.placement import Placement
from gcs.mission.planning import LivePlanner
from gcs.mission.relief import Relief, return_altitude
from gcs.mission.resume import take_back
from gcs.mission.safe_setpoints import Commander
from gcs.mission.setpoints import SetpointStreams
from gcs.mission.takeoff import take_off
from gcs.mission.tick import SafetyTick
from gcs.model.planners.entry import entry_node
from gcs.model.spec import MissionSpec, start_nodes
from gcs.onboard.limits import OnboardReport
from gcs.records import MissionLog
from gcs.roster import Roster
from gcs.safety import Envelope, SeparationMonitor
from vehicles.core.randomness import run_streams
from vehicles.protocols.commands import CommandError

log = logging.getLogger("gcs.mission")

__all__ = [
    "EXIT_ABORTED",
    "EXIT_FAILED",
    "EXIT_NOT_DOWN",
    "EXIT_NO_VEHICLES",
    "EXIT_OK",
    "EXIT_PREFLIGHT",
    "Mission",
    "MissionAbort",
    "OperatorRefused",
    "Outcome",
    "StepReport",
]

VehicleFactory = Callable[[VehicleState], Vehicle]


class Mission(OperatorCommands, SafetyTick, Placement, MissionAccounts, MissionPacing):
    """One live mission; operators' commands, the safety tick and the placement are its three mixins."""

    def __init__(
        self,
        cfg: Config,
        fleet: Fleet,
        frame: RegionFrame,
        factory: VehicleFactory,
        streams: SetpointStreams,
        mission_log: MissionLog | None,
        vclock: VehicleClock,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg, self.gcs_cfg = cfg, cfg.gcs  # the [gcs] section: how this GCS flies
        self.fleet, self.frame, self.factory = fleet, frame, factory
        self.streams, self.log, self.vclock, self.clock = streams, mission_log, vclock, clock
        self.tree = cfg.tree_geometry()
        self.mavs = cfg.mission.mavs
        self.planner = LivePlanner(cfg)
        self.roster = Roster.from_config(cfg.gcs)  # which heard sysids may be flown (gcs.vehicles, conflicts)
        self.buffer = DetectionBuffer(frame, fleet.vehicles.get)
        fleet.detection_handlers.append(self.buffer.feed)
        self.vehicles: list[Vehicle] = []  # in slot order
        self.slot: dict[int, int] = {}
        self.speeds: dict[int, Speeds] = {}  # sysid -> its guided speeds (read at adoption)
        self.columns: dict[int, tuple[int, int]] = {}  # cells: sysid -> (node, column) of its last move
        self.nodes: dict[int, int] = {}  # sysid -> current (assigned) node
        self.in_plan: set[int] = set()
        self.out_of_plan: dict[int, str] = {}  # sysid -> why it left the plan
        self.phase = "starting"
        self.step = 0
        self.end_reason: str | None = None
        self.aborted = False
        self.ending = False
        self.flying = False  # offboard entered: from now on a mode we did not ask for is a fact
        self.end_event = asyncio.Event()
        self.believed_g = 0.0
        self.failure: str | None = None
        self._latency_mark: tuple[int, float | None, float, float] | None = None
        self._background: set[asyncio.Future] = set()
        self.end_action = self.gcs_cfg.end_action  # an operator's rtl/land may change it
        self.paused = False
        self.on_phase: Callable[[Mission], None] = lambda m: None
        self.on_step: Callable[[Mission, StepReport], None] = lambda m, r: None
        # Injected by gcs serve: (vehicle state, verify_first) -> what it carries on board (fence, failsafes).
        self.secure_vehicle: Callable[[VehicleState, bool], Coroutine[Any, Any, OnboardReport]] | None = None
        self.onboard: dict[int, OnboardReport] = {}
        # Injected by gcs serve: sysid -> its routes (links) as the link sees them (MavLink.routes_of).
        self.routes_of: Callable[[int], list[dict[str, Any]]] = lambda sysid: []
        m = self.gcs_cfg.geofence_margin_m
        self.envelope = Envelope.of(
            self.tree.length, self.tree.width, m, self.gcs_cfg.min_altitude_m, self.gcs_cfg.ceiling_m
        )
        self.monitor = SeparationMonitor(self.gcs_cfg.separation_m)
        self.commander = Commander(
            streams, self.gcs_cfg.separation_m, self.envelope, self.monitor, self.record
        )
        self.move: Move | None = None
        self.move_done = False
        self.relief = Relief(
            self,
            self.gcs_cfg,
            cfg.mission.mavs,
            frame,
            return_altitude(cfg),
            lambda s: self.speeds.get(s, Speeds()),
            lambda: self.vclock.scale,
            clock,
        )
        self.beliefs: np.ndarray | None = (
            None  # the last step's believed targets (B, 2): where a spare enters
        )
        self._journalled: tuple[int, float] | None = None  # (step, vehicle time) of the last resume state
        self.last_positions: dict[int, np.ndarray] = {}
        self.released_to: dict[int, np.ndarray] = {}
        self.retaking: dict[int, float] = {}  # sysid -> until when a retake (offboard again) may take
        streams.on_expired = self._on_expired
        self.started = clock()
        # --resume (gcs/mission/resume.py): the journal to go on from, set by gcs serve before run()
        self.resume_journal: Journal | None = None
        self.resumed_from: ResumeState | None = None
        self.stay_out: set[int] = (
            set()
        )  # taken over by its autopilot or on the ground at the resume: never rejoins
        self.counters_before: dict[
            str, float | int | None
        ] = {}  # the journal's running counters (earlier runs)
        self.config_hash = config_hash(cfg.model_dump(mode="json"))

    # -------------------------------------------------------------- control
    def request_end(self, reason: str) -> None:
        if self.end_reason is None:
            log.warning("mission end requested: %s", reason)
            self.end_reason = reason
            self.end_event.set()
        else:
            log.error("second end request (%s): stop waiting for the landing", reason)
            self.aborted = True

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
        return max(0.005, min(0.05, self.vclock.wall(self.gcs_cfg.setpoint_expiry_s) / 4))

    def alive(self, sysid: int) -> bool:
        v = self.fleet.vehicles.get(sysid)
        return v is not None and v.link is LinkState.OK

    def position(self, sysid: int) -> np.ndarray | None:
        v = self.fleet.vehicles.get(sysid)
        p = self.frame.position(v) if v is not None else None
        return None if p is None else np.array(p)

    def _on_expired(self, veh: Vehicle) -> None:
        self.record("setpoint_expired", sysid=veh.sysid)
        self.spawn(veh.setpoints_stopped())

    def spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        """A short side job (a mode change, a stop) that must not hold up the mission's own loop."""
        task = asyncio.ensure_future(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    # ------------------------------------------------------------------ run
    async def run(self) -> Outcome:
        try:
            if self.resume_journal is None:
                await self._wait_for_vehicles()
                await self._preflight()
                await self._take_off()
            else:  # no arming, no take-off: the fleet is in the air (gcs/mission/resume.py); sets self.step
                await take_back(self, self.resume_journal)
            if not self.end_event.is_set():
                await self._fly_plan()
        except MissionAbort as exc:
            if exc.code in (EXIT_NO_VEHICLES, EXIT_PREFLIGHT):
                self.record("end", code=exc.code, reason=exc.reason)
                return Outcome(exc.code, exc.reason, self.summary())
            self.end_reason = self.end_reason or exc.reason
        except (CommandError, AdapterError) as exc:
            if isinstance(exc, CommandError) and "no answer" in str(exc):
                exc = CommandError(f"{exc} ([gcs] command_timeout_s, command_retries)")
            log.error("mission failed: %s", exc)
            self.failure = str(exc)
            self.end_reason = self.end_reason or f"failed: {exc}"
        except Exception as exc:  # never abandon the fleet: land it, then say what broke
            log.exception("unexpected error in the mission: safe ending")
            self.failure = f"{type(exc).__name__}: {exc}"
            self.end_reason = self.end_reason or f"error: {self.failure}"
            self.record("error", error=self.failure, phase=self.phase)
        try:
            return await finish(self)
        except Exception as exc:  # the last resort: every vehicle to LAND, non-zero exit
            log.exception("the ending failed: LAND every vehicle")
            for v in self.vehicles:
                self.spawn(v.land())
            await asyncio.sleep(0.5)
            return Outcome(EXIT_FAILED, f"ending failed: {type(exc).__name__}: {exc}", self.summary())

    # ----------------------------------------------------------- wait/check
    async def _wait_for_vehicles(self) -> None:
        self.set_phase("waiting for vehicles")
        want = self.cfg.mission.mavs
        deadline = self.clock() + self.gcs_cfg.wait_timeout_s
        while True:
            ready = self.roster.eligible(
                self.fleet,
                sorted(v.sysid for v in self.fleet.alive() if v.lat is not None and v.home is not None),
            )
            if len(ready) >= want:
                self.vclock.follow(ready[:want])  # the clock of exactly the vehicles about to fly
                if self.vclock.known:
                    break
            if self.end_event.is_set():
                raise MissionAbort(EXIT_NO_VEHICLES, f"ended while waiting for vehicles ({self.end_reason})")
            if self.clock() > deadline:
                raise MissionAbort(EXIT_NO_VEHICLES, self._not_ready(ready, want))
            await asyncio.sleep(0.05)
        chosen, spares = ready[:want], ready[want:]
        self.vclock.follow(set(chosen))  # from now on no other sender's time_boot_ms sets the clock
        log.info(
            "flying sysids %s (vehicle clock x%.2f)%s",
            chosen,
            self.vclock.scale,
            f"; spares {spares} (armed only to relieve one whose battery is spent)" if spares else "",
        )
        await self.adopt(chosen, spares=spares)

    async def adopt(self, chosen: list[int], spares: list[int] = (), **extra: object) -> None:
        """Fly ``chosen`` in this order (slot i = chosen[i]), keep ``spares`` on the ground for the relief (no
        slot until one launches): adapters, streams, telemetry rates, speeds, the record."""
        for i, sysid in enumerate([*chosen, *spares]):
            v = self.factory(self.fleet.vehicles[sysid])
            self.vehicles.append(v)
            if i < len(chosen):
                self.slot[sysid] = i
            self.streams.add(v)
        self.relief.enrol(list(chosen), list(spares))
        if spares:
            for line in self.relief.check_pads(self.tree):
                self.record("pad_warning", text=line)
        stop_unread = self.gcs_cfg.unread_streams == "off"
        await asyncio.gather(*(v.prepare(self.gcs_cfg.telemetry_hz, stop_unread) for v in self.vehicles))
        wanted = self.gcs_cfg.speeds.wanted()
        found = await asyncio.gather(*(v.guided_speeds(wanted) for v in self.vehicles))
        self.speeds.update({v.sysid: sp for v, sp in zip(self.vehicles, found)})
        self.record(
            "vehicles",
            sysids=chosen,
            spares=list(spares),
            slots=self.slot,
            uids={v.sysid: v.state.uid for v in self.vehicles},
            adapters={v.sysid: v.name for v in self.vehicles},
            clock_scale=self.vclock.scale,
            speeds={v.sysid: self.speeds[v.sysid].as_record() for v in self.vehicles},
            **extra,
        )

    def _not_ready(self, ready: list[int], want: int) -> str:
        """Why the fleet was not ready in time, vehicle by vehicle, and the settings that change it."""
        heard = {v.sysid: v for v in self.fleet.alive()}
        notes = []
        for sysid, v in sorted(heard.items()):
            lacks = [what for what, have in (("position", v.lat), ("home", v.home)) if have is None]
            why = self.roster.why_not(sysid, v)
            if lacks:
                notes.append(f"sysid {sysid}: no {' or '.join(lacks)} yet")
            elif why is not None:
                notes.append(f"sysid {sysid}: {why} ([gcs] vehicles)")
        if len(ready) >= want and not self.vclock.known:
            notes.append("the vehicles' clock is not known ([gcs] vehicle_clock, --vehicle-clock)")
        heard_of = (
            f"heard: {sorted(heard)}"
            if heard
            else "no vehicle heard (check the link: --udp, --tcp, --serial)"
        )
        return (
            f"only {len(ready)} of {want} vehicles ready (heartbeat, position and home) after "
            f"{self.gcs_cfg.wait_timeout_s:.0f} s; {heard_of}"
            + "".join(f"; {n}" for n in notes)
            + " (wait longer: [gcs] wait_timeout_s; fly fewer: --vehicles, [mission] mavs)"
        )

    def leg_timeout(self, sysid: int, a: np.ndarray, b: np.ndarray) -> float:
        """Wall seconds a leg from ``a`` to ``b`` may take: its time at the vehicle's speeds, with the margin."""
        sp, cfg = self.speeds.get(sysid, Speeds()), self.gcs_cfg.speeds
        return self.vclock.wall(cfg.deadline_factor * sp.leg_s(a, b) + cfg.deadline_slack_s)

    async def _preflight(self) -> None:
        self.set_phase("pre-flight checks")
        problems = []
        g = self.gcs_cfg
        floor = max(
            g.min_battery, g.battery_reserve
        )  # under the reserve, the relief would send it home at once
        for veh in self.vehicles:
            s = veh.state
            if g.battery_unknown == "refuse" and not (
                s.battery_remaining is not None and 0.0 <= s.battery_remaining <= 1.0
            ):
                problems.append(
                    f"sysid {s.sysid}: no believable battery report ({s.battery_remaining!r}) and "
                    '[gcs] battery_unknown = "refuse" ("estimate" flies it on its flight time and '
                    "[gcs] battery_endurance_s)"
                )
            elif s.battery_remaining is not None and s.battery_remaining < floor:
                problems.append(
                    f"sysid {s.sysid}: battery {s.battery_remaining:.0%} < {floor:.0%} (the larger of [gcs] "
                    f"min_battery = {g.min_battery:g} and battery_reserve = {g.battery_reserve:g}: under the "
                    "reserve it would be sent home as soon as it took off)"
                )
            if s.armed or s.in_air:
                problems.append(f"sysid {s.sysid}: already armed or in the air")
        flying = {v.sysid for v in self.vehicles if v.state.armed or v.state.in_air}
        if flying:
            # Most likely a GCS restarted mid-mission: say so, how to take them back, and what they do without us.
            found = find_resumable(self.log.path.parent, flying) if self.log is not None else None
            problems.append(
                "vehicles already flying are not taken over by a new mission: if they fly a mission "
                "of this GCS that stopped (a crash, kill -9), take them back with `gcs serve --resume "
                f"{found if found is not None else '<the log dir of that mission>'}` before their "
                "datalink-loss timeout; until then they follow the failsafe policy they were given before "
                f"take-off (hold, then {self.gcs_cfg.failsafe.on_gcs_loss} after gcs_loss_timeout_s)"
            )
        if problems:
            raise MissionAbort(EXIT_PREFLIGHT, "; ".join(problems))
        await self.secure_onboard()
        self.planner.warm_up()

    async def secure_onboard(self, vehicles: list[Vehicle] | None = None, verify_first: bool = False) -> None:
        """Every vehicle carries the fence and the failsafe policy before it flies (gcs/onboard/limits.py);
        ``verify_first`` (a resumed mission): the fence is read back first and uploaded only if it differs."""
        if self.secure_vehicle is None:
            return
        self.set_phase(
            "checking fence and failsafes" if verify_first else "uploading fence, checking failsafes"
        )
        reports = await asyncio.gather(
            *(
                self.secure_vehicle(v.state, verify_first)
                for v in (self.vehicles if vehicles is None else vehicles)
            )
        )
        for r in reports:
            self.onboard[r.sysid] = r
            self.record("onboard", **r.as_record())
        problems = [p for r in reports for p in r.problems]
        if problems:
            raise MissionAbort(EXIT_PREFLIGHT, "\n".join(problems))

    async def _take_off(self) -> None:
        """Arm in rounds, take off, climb (guarded), hold at the layers, offboard (gcs/mission/takeoff.py)."""
        await take_off(self, [v for v in self.vehicles if v.sysid in self.slot])

    # ----------------------------------------------------------------- plan
    async def _fly_plan(self) -> None:
        """Steps ``self.step`` .. steps - 1: from 0, or from where a resumed mission goes on (set by
        :func:`~gcs.mission.resume.take_back`), which first regroups from where each vehicle is to the
        nodes the journal assigned, then goes on as if it had not stopped."""
        first = self.step
        if first == 0:
            spec = MissionSpec.from_config(self.cfg)
            start = start_nodes(spec, run_streams(self.cfg.simulation.seed, 0).start)
            for veh in self.vehicles:
                if veh.sysid in self.slot:  # (spares have none until they take off)
                    self.nodes[veh.sysid] = int(start[self.slot[veh.sysid]])
            self.set_phase("flying to start nodes")
        else:
            self.set_phase(f"resumed: regrouping to the nodes of step {first + 1}")
            self._join_spares()  # a relief that was climbing when the GCS stopped joins first
            await self._wait_for_a_plan()  # (all on their way home: wait for a spare rather than end)
        if (
            first < self.cfg.mission.steps
        ):  # (killed after its last step was journalled: straight to the ending)
            await self._move(self.nodes)
        last_instant = None
        for t in range(first, self.cfg.mission.steps):
            if self.end_event.is_set():
                break
            self.step = t
            if self.paused:
                await self._hold()
                if self.end_event.is_set():
                    break
            self._rejoin()
            self._join_spares()
            step_start = self.clock()
            if t > first:
                self.phase = f"step {t + 1}/{self.cfg.mission.steps}: moving"
                await self._wait_for_a_plan()
                await self._move(self.nodes)
            self.phase = f"step {t + 1}/{self.cfg.mission.steps}: observing"
            plan = await self._wait_for_a_plan()
            self.buffer.open(set(plan))
            if self.gcs_cfg.step_policy == "period":
                remaining = self.gcs_cfg.period_s - (self.clock() - step_start) * self.vclock.scale
                await self.sleep_vehicle(max(remaining, self.gcs_cfg.settle_s))
            else:
                await self.sleep_vehicle(self.gcs_cfg.settle_s)
            detections = self.buffer.close()
            if self.end_event.is_set():
                break  # the end cut this observation short: it is not a step of the mission
            plan = await self._wait_for_a_plan()
            vehicle_time = max((self.fleet.vehicles[s].time_boot_ms for s in plan), default=0) / 1000.0
            now = self.clock()
            dt = 0.0 if last_instant is None else (now - last_instant) * self.vclock.scale
            if last_instant is None and self.resumed_from is not None:
                dt = self._resumed_dt(vehicle_time)
            last_instant = now
            current = np.array([self.nodes[s] for s in plan], dtype=np.int64)
            last_detection = self.buffer.last_at
            alpha = self.planner.alpha
            out = self.planner.step(current, detections, dt)
            self._latency_mark = (t, last_detection, now, self.clock())
            self.record(
                "step",
                step=t,
                dt=round(dt, 3),
                vehicle_time=vehicle_time,
                alpha=alpha,
                sysids=plan,
                nodes=current,
                next_nodes=out.nodes,
                points={s: self.commander.commanded(s) for s in plan},
                detections=detections,
                detections_by_vehicle=dict(self.buffer.window_by_vehicle),
                tracks=out.beliefs,
                seen=out.seen,
                believed_g=out.believed_g,
                believed_observed=out.believed_observed,
                positions={s: self.position(s) for s in plan},
                batteries={v.sysid: self.relief.vehicle_report(v.sysid)["battery"] for v in self.vehicles},
            )
            self.believed_g = out.believed_g
            self.beliefs = np.asarray(out.beliefs, dtype=float)
            for s, k in zip(plan, out.nodes):
                self.nodes[s] = int(k)
            self._journal(t, vehicle_time)
            self._notify(self.on_step, self._report(t, alpha, plan, current, out))
        if self.end_reason is None:
            self.end_reason = f"{self.cfg.mission.steps} steps done"

    def _join_spares(self) -> list[int]:
        """Spares up and following us join the plan at the node the planner ranks first for each."""

        def choose(beliefs: np.ndarray | None, occupied: list[int]) -> int:
            return entry_node(
                self.tree, np.zeros((0, 2)) if beliefs is None else beliefs, self.planner.alpha, occupied
            )

        return self.relief.join_ready(self.beliefs, choose)

    async def _wait_for_a_plan(self) -> list[int]:
        """The vehicles in the plan now; with none, wait while the relief may still bring one (a spare on its
        way up), else the mission ends -- every vehicle down -- saying why."""
        while True:
            plan = sorted(s for s in self.in_plan if self.alive(s))
            if plan:
                return plan
            if not self.relief.waiting() or self.end_event.is_set() or self.aborted:
                why = " (every battery spent, no spare left)" if self.relief.returns else ""
                raise MissionAbort(EXIT_NOT_DOWN, f"no vehicle left in the plan{why}")
            if self._join_spares():
                continue
            self.tick()
            await asyncio.sleep(self.poll_s)

    async def _hold(self) -> None:
        """Paused: no planning, every vehicle keeps its current setpoint, streamed and renewed.

        Holding is an active decision of the mission, so the streams are renewed (not left to
        expire -- an expired stream would hand the vehicles to the autopilot's failsafe).
        """
        self.set_phase("paused")
        while self.paused and not self.end_event.is_set() and not self.aborted:
            self._rejoin()
            self.tick()
            await asyncio.sleep(self.poll_s)
        self.tick()
        if not self.end_event.is_set():
            self.set_phase(f"step {self.step + 1}/{self.cfg.mission.steps}: resumed")

    def _report(self, t: int, alpha: float, plan: list[int], current: np.ndarray, out) -> StepReport:
        points = self.hover(plan, [int(k) for k in out.nodes])
        tracker = self.planner.tracker
        return StepReport(
            step=t,
            alpha=alpha,
            planner=self.cfg.planner.name,
            sysids=list(plan),
            nodes=current.copy(),
            next_nodes=np.asarray(out.nodes).copy(),
            next_points=np.asarray(points, dtype=float).reshape(-1, 3),
            beliefs=out.beliefs,
            velocities=tracker.mean[0][:, [1, 3]].copy(),
            position_var=tracker.cov[0][:, 0].copy(),
            seen=out.seen,
            believed_g=out.believed_g,
            believed_g_mean=self.planner.believed_g_mean,
            believed_observed=out.believed_observed,
        )

    async def enter_offboard(self, veh: Vehicle) -> None:
        """OFFBOARD once the vehicle's stream is flowing, asked again after a denial (gcs/mission/offboard.py)."""
        await enter_offboard(veh, self.gcs_cfg.setpoint_hz, self.vclock.wall, self.clock, self.poll_s)
