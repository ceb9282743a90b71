"""``gcs serve``: the ground station process -- wiring only.

One asyncio.TaskGroup, one task per concern: the mission, our HEARTBEAT, the setpoint streams,
the link watchdog, the record flusher, (on a terminal) the status view and, when configured, the
operators' bridges: the MQTT bridge, the live map and the feed that publishes to both
(``gcs.bridges``).  A bridge's trouble is logged and retried, never passed to the mission.  When the mission
coroutine returns, the helpers are cancelled and the socket and files closed -- also on
SIGINT/SIGTERM, which ask the mission to land everyone first (a second one stops waiting).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import signal
import sys
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.bridges.addresses import parse_http_address, parse_mqtt_url
from gcs.config import Config, ConfigError, load_live_config
from gcs.config_gcs import check_envelope
from gcs.mission.flight import EXIT_OK, Mission, Outcome
from gcs.mission.setpoints import SetpointStreams
from gcs.records import MissionLog, TlogWriter
from vehicles.adapters.base import Vehicle
from vehicles.commands import Requester
from vehicles.frames import RegionFrame
from vehicles.geodesy import Origin
from vehicles.link import MavLink, open_dialect
from vehicles.state import Fleet, VehicleClock, VehicleState

if TYPE_CHECKING:  # imported when configured: a GCS without bridges does not load aiohttp or aiomqtt
    from gcs.bridges.feed import MissionFeed
    from gcs.bridges.livemap import LiveMap
    from gcs.bridges.mqtt import MqttBridge

log = logging.getLogger("gcs.serve")

SERVE_OVERRIDES = {
    "vehicles": "mission.mavs",
    "steps": "mission.steps",
    "seed": "simulation.seed",
    "adapter": "gcs.adapter",
    "frame": "gcs.frame",
    "mavsdk_url": "gcs.mavsdk_url",
    "step_policy": "gcs.step_policy",
    "mqtt": "gcs.bridges.mqtt",
    "mqtt_prefix": "gcs.bridges.mqtt_prefix",
    "http": "gcs.bridges.http",
}


def parse_udp(value: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1."""
    host, _, port = value.rpartition(":")
    host = host or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise ConfigError(f"--udp {value!r}: PORT must be an integer") from None
    if not 0 <= p <= 65535:
        raise ConfigError(f"--udp {value!r}: PORT must be in 0..65535")
    return host, p


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--udp", default="127.0.0.1:14550", help="[HOST:]PORT to listen on (default 127.0.0.1:14550)")
    p.add_argument("--config", help="TOML config file (default: the embedded demo field, = config/demo.toml)")
    p.add_argument("--vehicles", type=int, help="number of vehicles to fly (mission.mavs)")
    p.add_argument("--steps", type=int, help="planning steps (mission.steps)")
    p.add_argument("--log-dir", help="where mission.tlog, mission.jsonl and summary.json go (default logs/serve-TIME)")
    p.add_argument("--seed", type=int, help="seed of the tracker's guesses and the start nodes (simulation.seed)")
    p.add_argument("--adapter", choices=["pymavlink", "mavsdk"], help="adapter of every vehicle (gcs.adapter)")
    p.add_argument("--frame", choices=["local", "global"], help="setpoint frame (gcs.frame)")
    p.add_argument("--step-policy", choices=["arrive", "period"], help="gcs.step_policy")
    p.add_argument("--mavsdk-url", help="MAVSDK connection (gcs.mavsdk_url)")
    p.add_argument("--status", choices=["auto", "on", "off"], default="auto", help="live status table")
    p.add_argument("--mqtt", metavar="mqtt://HOST:PORT", help="publish to and take commands from this MQTT broker "
                   "(gcs.bridges.mqtt; default off)")
    p.add_argument("--mqtt-prefix", metavar="P", help="topic prefix (gcs.bridges.mqtt_prefix, default gcs)")
    p.add_argument("--http", metavar="[HOST:]PORT", help="serve the live map here; HOST defaults to 127.0.0.1 "
                   "(gcs.bridges.http; default off)")


def load_serve_config(args: argparse.Namespace) -> Config:
    cfg = load_live_config(
        args.config,
        {dotted: getattr(args, name, None) for name, dotted in SERVE_OVERRIDES.items()},
        {dotted: f"--{name.replace('_', '-')}" for name, dotted in SERVE_OVERRIDES.items()},
    )
    from gcs.model.planners import PLANNERS

    if cfg.planner.name not in PLANNERS:
        raise ConfigError(f"planner.name = {cfg.planner.name!r}: unknown planner (known: {', '.join(sorted(PLANNERS))})")
    check_envelope(cfg)
    return cfg


def add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="fly the planner over MAVLink (the live ground station)")
    add_serve_arguments(p)
    p.set_defaults(handler=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    cfg = load_serve_config(args)
    host, port = parse_udp(args.udp)
    log_dir = Path(args.log_dir) if args.log_dir else Path("logs") / time.strftime("serve-%Y%m%d-%H%M%S")
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--log-dir {log_dir}: cannot create: {exc.strerror}") from None
    setup_logging(log_dir)
    status = args.status == "on" or (args.status == "auto" and sys.stderr.isatty())
    outcome = asyncio.run(serve(cfg, host, port, log_dir, status=status, announce=lambda m: print(m, flush=True)))
    print(format_outcome(outcome))
    return outcome.code


def setup_logging(log_dir: Path) -> None:
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    fmt = logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s")
    fh = logging.FileHandler(log_dir / "gcs.log")
    fh.setFormatter(fmt)
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(fmt)
    sh.setLevel(logging.WARNING)
    root.addHandler(fh)
    root.addHandler(sh)


def format_outcome(o: Outcome) -> str:
    s = o.summary
    lines = [f"gcs serve: exit {o.code}: {o.reason}"]
    if s:
        lines.append(
            f"  steps {s.get('steps')}, believed g {s.get('believed_g', 0):.4f}, detections {s.get('detections')}, "
            f"lost {s.get('lost')}, setpoints expired {s.get('setpoints_expired')}, "
            f"min clearance {s.get('min_clearance_m')}"
        )
    return "\n".join(lines)


@dataclass
class Bridges:
    """The operators' side of one mission: the feed, its sinks, and the jobs to run beside the mission."""

    feed: MissionFeed | None = None
    mqtt: MqttBridge | None = None
    livemap: LiveMap | None = None
    jobs: list[tuple[str, Callable[[], Coroutine[Any, Any, None]]]] = field(default_factory=list)

    async def around(self, mission: Coroutine[Any, Any, Outcome]) -> Outcome:
        """Run the mission, then say how it ended and give the broker a moment to take it."""
        outcome = await mission
        if self.feed is not None:
            self.feed.publish_end(outcome)
        if self.mqtt is not None and not await self.mqtt.flush(FINAL_FLUSH_S):
            log.warning("MQTT: %d messages not delivered at the end (broker away)", self.mqtt.pending)
        if self.mqtt is not None or self.livemap is not None:
            outcome.summary["bridges"] = self.stats()
        return outcome

    def stats(self) -> dict:
        out: dict = {}
        if self.mqtt is not None:
            out["mqtt"] = {k: v for k, v in vars(self.mqtt.stats).items()}
        if self.livemap is not None:
            out["http"] = {"dropped": self.livemap.dropped}
        if self.feed is not None:
            out["feed_errors"] = self.feed.errors
        return out

    async def close(self) -> None:
        if self.livemap is not None:
            await self.livemap.close()


FINAL_FLUSH_S = 2.0


async def open_bridges(cfg: Config, mission: Mission, announce: Callable[[str], None] | None) -> Bridges:
    """Open what ``[gcs.bridges]`` asks for; a live-map port that cannot be bound is a config error."""
    b = cfg.gcs.bridges
    ops = Bridges()
    if b.mqtt is None and b.http is None:
        return ops
    from gcs.bridges.feed import MissionFeed
    from gcs.bridges.livemap import LiveMap
    from gcs.bridges.mqtt import MqttBridge

    sinks: list = []
    if b.http is not None:
        host, port = parse_http_address(b.http)
        ops.livemap = LiveMap(host, port)
        try:
            bound = await ops.livemap.start()
        except OSError as exc:
            raise ConfigError(f"--http {b.http}: cannot listen: {exc.strerror or exc}") from None
        sinks.append(ops.livemap)
        ops.jobs.append(("livemap", ops.livemap.run))
        if announce is not None:
            announce(f"gcs serve: live map on http://{host}:{bound}/")
    if b.mqtt is not None:
        host, port = parse_mqtt_url(b.mqtt)
        ops.mqtt = MqttBridge(host, port, prefix=b.mqtt_prefix, buffer=b.mqtt_buffer)
        sinks.append(ops.mqtt)
        ops.jobs.append(("mqtt", ops.mqtt.run))
        if announce is not None:
            announce(f"gcs serve: MQTT {b.mqtt} prefix {b.mqtt_prefix}/")
    mqtt = ops.mqtt
    ops.feed = MissionFeed(cfg, mission, sinks, dropped=(lambda: mqtt.stats.dropped) if mqtt else (lambda: 0))
    for bridge in (mqtt, ops.livemap):  # the same commands by MQTT and from the map page
        if bridge is not None:
            bridge.handler = ops.feed.handle
    ops.feed.publish_layout()
    ops.feed.publish_status()
    ops.jobs.append(("feed", ops.feed.run))
    return ops


async def supervised(name: str, job: Callable[[], Coroutine[Any, Any, None]], pause_s: float = 1.0) -> None:
    """Run a side job until cancelled; if it fails, log and start it again (it must not end the mission)."""
    while True:
        try:
            await job()
            return
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("%s failed; restarting it in %.0f s", name, pause_s)
            await asyncio.sleep(pause_s)


def make_factory(cfg: Config, link: MavLink, req: Requester, frame: RegionFrame, hub_box: list):
    from vehicles.adapters.pymavlink_vehicle import PymavlinkVehicle

    global_frame = cfg.gcs.frame == "global"

    def factory(state: VehicleState) -> Vehicle:
        if cfg.gcs.adapter_for(state.sysid) == "mavsdk":
            from vehicles.adapters.mavsdk_vehicle import MavsdkHub, MavsdkVehicle

            if not hub_box:
                hub_box.append(MavsdkHub(cfg.gcs.mavsdk_url))
            return MavsdkVehicle(state, frame, hub_box[0], global_frame, discover_timeout=cfg.gcs.wait_timeout_s)
        return PymavlinkVehicle(state, frame, link, req, global_frame)

    return factory


async def serve(cfg: Config, host: str, port: int, log_dir: Path, status: bool = False,
                ready: asyncio.Future | None = None, announce: Callable[[str], None] | None = None) -> Outcome:
    """Run one mission on ``host:port``; returns its :class:`Outcome` (never raises on a bad packet)."""
    g = cfg.gcs
    dialect = open_dialect()
    tlog = TlogWriter(log_dir / "mission.tlog")
    mlog = MissionLog(log_dir / "mission.jsonl")
    vclock = VehicleClock()
    link = MavLink(dialect, g.sysid, g.compid, g.link_timeout_s, recorder=tlog)
    hub_box: list = []
    ops: Bridges | None = None
    try:
        try:
            addr = await link.open(host, port)
        except OSError as exc:
            raise ConfigError(f"--udp {host}:{port}: cannot listen: {exc.strerror}") from None
        log.info("listening on %s:%d", *addr)
        if announce is not None:
            announce(f"gcs serve: listening on udp {addr[0]}:{addr[1]}, logs in {log_dir}")
        mlog.record("start", listen=list(addr), config=cfg.model_dump(mode="json"))
        fleet = Fleet(g.link_timeout_s, vehicle_clock=vclock)
        link.add_handler(fleet.feed)
        req = Requester(link, g.command_timeout_s, g.command_retries)
        frame = RegionFrame(Origin(cfg.origin.lat, cfg.origin.lon, cfg.origin.alt))
        streams = SetpointStreams(g.setpoint_hz, g.setpoint_expiry_s, vclock.wall)
        mission = Mission(cfg, fleet, frame, make_factory(cfg, link, req, frame, hub_box), streams, mlog, vclock)
        ops = await open_bridges(cfg, mission, announce)
        fleet.on_event = lambda e, v: mlog.record("link", event=e.value, sysid=v.sysid)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, mission.request_end, sig.name)
        loop.add_signal_handler(signal.SIGUSR1, mission.request_end, "operator (SIGUSR1)")
        if ready is not None and not ready.done():
            ready.set_result(addr)

        async def watchdog() -> None:
            period = min(0.25, g.link_timeout_s / 4)
            while True:
                fleet.watchdog()
                await asyncio.sleep(period)

        async def flusher() -> None:
            while True:
                await asyncio.sleep(0.5)
                tlog.flush()
                mlog.flush()

        async with asyncio.TaskGroup() as tg:
            helpers = [
                tg.create_task(link.heartbeat_loop(lambda: vclock.wall(1.0 / g.heartbeat_hz)), name="heartbeat"),
                tg.create_task(streams.run(), name="setpoints"),
                tg.create_task(watchdog(), name="watchdog"),
                tg.create_task(flusher(), name="flusher"),
            ]
            if status:
                from gcs.status_view import run_status_view

                helpers.append(tg.create_task(run_status_view(mission, link), name="status"))
            helpers += [tg.create_task(supervised(name, job), name=name) for name, job in ops.jobs]
            task = tg.create_task(ops.around(mission.run()), name="mission")
            task.add_done_callback(lambda _t: [h.cancel() for h in helpers])
        outcome = task.result()
        outcome.summary["link"] = {k: v for k, v in vars(link.stats).items() if k != "per_sysid_rx"}
        (log_dir / "summary.json").write_text(json.dumps({"code": outcome.code, "reason": outcome.reason,
                                                          **outcome.summary}, indent=2, default=str))
        return outcome
    finally:
        with contextlib.suppress(Exception):
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
                loop.remove_signal_handler(sig)
        for hub in hub_box:
            hub.close()
        if ops is not None:
            await ops.close()
        link.close()
        tlog.close()
        mlog.close()


__all__ = ["EXIT_OK", "add_serve", "cmd_serve", "serve"]
