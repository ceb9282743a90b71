"""The operators' feed: turns the running mission into bridge messages, and commands into actions.

The mission knows nothing of MQTT or browsers: it calls two hooks (:attr:`Mission.on_phase`,
:attr:`Mission.on_step`) and offers a few operator methods.  :class:`MissionFeed` is the adapter
between that and any number of *sinks* -- the MQTT bridge, the live map -- which all take the same
non-blocking ``publish(suffix, message, qos=, retain=)``:

* ``layout`` (retained, QoS 1) once, before anything flies;
* ``status`` (retained, QoS 1) on every phase change, every ``status_period_s`` and at the end;
* ``vehicles/<sysid>/state`` (retained) for every vehicle at ``state_hz``;
* ``targets``, ``plan`` and ``metrics`` once per planning step.

:meth:`MissionFeed.handle` is the bridge's command handler: pause, resume, land, rtl, set_alpha,
each mapped onto the mission; a command the mission cannot do now is refused with the reason.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from pydantic import BaseModel

from gcs.bridges.messages import (
    Assignment,
    CommandRequest,
    Layout,
    Metrics,
    MissionState,
    Plan,
    RouteReport,
    Status,
    Track,
    Tracks,
    VehicleReport,
)
from gcs.bridges.operator_commands import CommandRefused
from gcs.fleet.adapters.pymavlink_vehicle import FLAVOURS
from gcs.fleet.state import LinkState
from gcs.mission.flight import Mission, OperatorRefused, Outcome, StepReport

if TYPE_CHECKING:
    from gcs.config import Config
    from gcs.fleet.state import VehicleReport as Telemetry

log = logging.getLogger("gcs.feed")


class Sink(Protocol):
    def publish(self, suffix: str, message: BaseModel, *, qos: int = 0, retain: bool = False) -> None: ...


def mission_state(phase: str) -> MissionState:
    """The mission's phase text -> the coarse state operators filter on."""
    if phase.startswith("waiting"):
        return "waiting"
    if phase.startswith("pre-flight"):
        return "preflight"
    if phase in ("arming", "taking off", "entering offboard"):
        return "takeoff"
    if phase == "paused":
        return "paused"
    if phase.startswith(("step", "flying")):
        return "flying"
    if phase in ("descending", "landing", "returning"):
        return "landing"
    if phase == "done":
        return "done"
    return "starting"


def mode_name(state: Telemetry) -> str:
    """The autopilot's mode in the words of its own flavour (PX4 or ArduPilot), upper case."""
    name = FLAVOURS[state.flavour].mode_of(state.custom_mode)
    return name.upper() if name else f"custom {state.custom_mode:#x}"


class MissionFeed:
    """Publishes one mission to every sink and runs the operators' commands on it."""

    def __init__(
        self,
        cfg: Config,
        mission: Mission,
        sinks: list[Sink],
        dropped: Callable[[], int] = lambda: 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg, self.mission, self.sinks = cfg, mission, sinks
        self.bridges = cfg.gcs.bridges
        self.dropped = dropped  # messages the MQTT bridge dropped so far (reported in metrics)
        self.clock = clock
        self.tree = cfg.tree_geometry()
        self.published = 0
        self.errors = 0
        self.final: Status | None = None
        mission.on_phase = lambda m: self.publish_status()
        mission.on_step = lambda m, report: self.publish_step(report)

    # ----------------------------------------------------------------- publishing
    def _publish(self, suffix: str, message: BaseModel, *, qos: int = 0, retain: bool = False) -> None:
        for sink in self.sinks:
            try:
                sink.publish(suffix, message, qos=qos, retain=retain)
                self.published += 1
            except Exception:  # a sink is a convenience; the flight is not
                self.errors += 1
                log.exception("publishing %s failed (ignored)", suffix)

    def publish_layout(self) -> None:
        o = self.cfg.origin
        self._publish(
            "layout",
            Layout(
                time=time.time(),
                length=self.tree.length,
                width=self.tree.width,
                eps=self.tree.eps,
                z0=float(self.tree.z0),
                planner=self.cfg.planner.name,
                origin_lat=o.lat,
                origin_lon=o.lon,
            ),
            qos=1,
            retain=True,
        )

    def status(self, state: MissionState | None = None, message: str | None = None) -> Status:
        m = self.mission
        return Status(
            time=time.time(),
            state=state or mission_state(m.phase),
            step=m.planner.steps,
            steps=self.cfg.mission.steps,
            alpha=m.planner.alpha,
            vehicles=len(m.in_plan) or len(m.vehicles),
            message=m.phase if message is None else message,
        )

    def publish_status(self) -> None:
        if self.final is None:
            self._publish("status", self.status(), qos=1, retain=True)

    def publish_end(self, outcome: Outcome) -> None:
        """The last word: done (exit 0) or failed, with the reason; retained, so late viewers see it."""
        self.final = self.status(
            "done" if outcome.code == 0 else "failed", f"exit {outcome.code}: {outcome.reason}"
        )
        self._publish("status", self.final, qos=1, retain=True)
        self.publish_vehicles()

    def publish_step(self, r: StepReport) -> None:
        now = time.time()
        tracks = [
            Track(
                id=i,
                x=float(b[0]),
                y=float(b[1]),
                vx=float(v[0]),
                vy=float(v[1]),
                seen=bool(seen),
                position_std=math.sqrt(max(float(var), 0.0)) if seen else None,
            )
            for i, (b, v, var, seen) in enumerate(zip(r.beliefs, r.velocities, r.position_var, r.seen))
        ]
        self._publish("targets", Tracks(time=now, step=r.step, targets=tracks))
        depth = self.tree.node_depth
        self._publish(
            "plan",
            Plan(
                time=now,
                step=r.step,
                alpha=r.alpha,
                planner=r.planner,
                assignments=[
                    Assignment(
                        sysid=s, node=int(k), depth=int(depth[k]), x=float(p[0]), y=float(p[1]), z=float(p[2])
                    )
                    for s, k, p in zip(r.sysids, r.next_nodes, r.next_points)
                ],
            ),
        )
        self._publish(
            "metrics",
            Metrics(
                time=now,
                step=r.step,
                g_t=r.believed_g,
                g=r.believed_g_mean,
                observed=r.believed_observed,
                targets=len(tracks),
                mqtt_dropped=self.dropped(),
            ),
        )

    def vehicle_state(self, v: Telemetry) -> VehicleReport:
        m = self.mission
        p = m.frame.position(v)
        node = m.nodes.get(v.sysid)
        report = m.onboard.get(v.sysid)
        fence, failsafe = report.states() if report is not None else (None, None)
        relief = m.relief.vehicle_report(v.sysid)
        battery = relief["battery"] if relief["battery"] is not None else v.battery_remaining
        back = relief["return_in_s"]
        return VehicleReport(
            time=time.time(),
            sysid=v.sysid,
            mode=mode_name(v),
            armed=v.armed,
            landed=v.on_ground,
            x=None if p is None else float(p[0]),
            y=None if p is None else float(p[1]),
            z=None if p is None else float(p[2]),
            lat=v.lat,
            lon=v.lon,
            node=node,
            depth=None if node is None else int(self.tree.node_depth[node]),
            battery=None if battery is None or not math.isfinite(battery) else float(battery),
            battery_source=relief["battery_source"],
            relief=relief["relief"],
            return_in_s=None if back is None or not math.isfinite(back) else round(float(back), 1),
            link="lost" if v.link is LinkState.LOST else "ok",
            last_heard=round(max(0.0, self.clock() - v.last_heard), 3) if v.last_heard else None,
            link_quality=round(v.link_quality, 3),
            routes=[
                RouteReport(link=r["link"], live=r["live"], best=r["best"], loss=r["loss"])
                for r in self.mission.routes_of(v.sysid)
            ],
            fence=fence,
            failsafe=failsafe,
        )

    def publish_vehicles(self) -> None:
        flying = {v.sysid for v in self.mission.vehicles}
        for v in list(self.mission.fleet.vehicles.values()):
            if flying and v.sysid not in flying:
                continue  # once the mission has chosen its vehicles, only those
            try:
                self._publish(f"vehicles/{v.sysid}/state", self.vehicle_state(v), retain=True)
            except Exception:
                self.errors += 1
                log.exception("vehicle state of sysid %d failed (ignored)", v.sysid)

    async def run(self) -> None:
        """Vehicle states at ``state_hz``, the status every ``status_period_s``; until cancelled."""
        period = 1.0 / self.bridges.state_hz
        next_status = self.clock() + self.bridges.status_period_s
        while True:
            self.publish_vehicles()
            if self.clock() >= next_status:
                next_status = self.clock() + self.bridges.status_period_s
                self.publish_status()
            await asyncio.sleep(period)

    # ------------------------------------------------------------------ commands
    async def handle(self, verb: str, request: CommandRequest) -> None:
        """The bridge's command handler: do ``verb`` on the mission or raise CommandRefused."""
        m = self.mission
        try:
            if verb == "pause":
                m.pause()
            elif verb == "resume":
                m.resume()
            elif verb == "land":
                m.operator_end("land")
            elif verb == "rtl":
                m.operator_end("return")
            elif verb == "set_alpha":
                assert request.alpha is not None  # the bridge checked it
                m.set_alpha(request.alpha)
            elif verb == "unblock":
                assert request.sysid is not None  # the bridge checked it
                m.unblock(request.sysid)
            else:
                raise CommandRefused(f"unknown command {verb!r}")
        except OperatorRefused as exc:
            raise CommandRefused(str(exc)) from None
        self.publish_status()  # the operator sees the effect (e.g. the new alpha) at once
