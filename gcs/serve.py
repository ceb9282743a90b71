"""``gcs serve``: the ground station process -- wiring only.

One asyncio.TaskGroup, one task per concern: the mission, our HEARTBEAT, the setpoint streams,
the link watchdog, the record flusher, (on a terminal) the status view and, when configured, the
operators' bridges: the MQTT bridge, the live map and the feed that publishes to both
(``gcs.bridges``; their secrets are read from files or the environment and checked with the rest of
the config, so a bad one is refused before anything flies).  A bridge's trouble is logged and
retried, never passed to the mission.  When the mission coroutine returns, the helpers are
cancelled and the socket and files closed -- also on SIGINT/SIGTERM, which ask the mission to
land everyone first (a second one stops waiting).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.bridges.addresses import parse_http_address, parse_mqtt_url
from gcs.config import Config, check_envelope, load_live_config
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import Event, Fleet, VehicleClock, VehicleState
from gcs.mission.flight import EXIT_OK, Mission, Outcome
from gcs.mission.journal import Journal, JournalError, config_differences, config_hash, load_journal
from gcs.mission.setpoints import SetpointStreams
from gcs.records import MissionLog, TlogWriter
from gcs.roster import Roster
from gcs.serve_args import SERVE_OVERRIDES, add_serve_arguments, parse_serial, parse_tcp, parse_udp
from gcs.serve_links import SharedMavsdkHub, make_factory, onboard_securer, open_links, warm_up
from gcs.serve_tasks import flusher, station_summary, supervised, watchdog
from vehicles.core.config import ConfigError
from vehicles.exit_status import ignore_further_stops
from vehicles.geodesy import Origin
from vehicles.mavlink.link import MavLink, open_dialect
from vehicles.protocols.commands import Requester
from vehicles.protocols.telemetry_rates import TelemetryRequests

if TYPE_CHECKING:  # imported when configured: a GCS without bridges does not load aiohttp or aiomqtt
    from gcs.bridges.credentials import Credentials
    from gcs.bridges.feed import MissionFeed
    from gcs.bridges.livemap import LiveMap
    from gcs.bridges.mqtt import MqttBridge

log = logging.getLogger("gcs.serve")


def load_serve_config(args: argparse.Namespace) -> Config:
    cfg = load_live_config(
        args.config,
        {dotted: getattr(args, name, None) for name, dotted in SERVE_OVERRIDES.items()},
        {dotted: f"--{name.replace('_', '-')}" for name, dotted in SERVE_OVERRIDES.items()},
    )
    return check_serve_config(cfg)


def resume_config(args: argparse.Namespace) -> tuple[Journal, Config, Path]:
    """``--resume LOGDIR``: its journal, the mission's config and the log dir, or a ConfigError saying why not."""
    from pydantic import ValidationError

    log_dir = Path(args.resume)
    if args.log_dir is not None and Path(args.log_dir).resolve() != log_dir.resolve():
        raise ConfigError(
            f"--log-dir {args.log_dir} with --resume {args.resume}: a resumed mission appends to "
            "its own logs; give --resume alone"
        )
    try:
        journal = load_journal(log_dir)
    except JournalError as exc:
        raise ConfigError(f"--resume {args.resume}: {exc}") from None
    if journal.ended is not None:
        raise ConfigError(
            f"--resume {args.resume}: the mission already ended after step {journal.state.step + 1} "
            f"(exit {journal.ended.get('code')}: {journal.ended.get('reason')}): nothing to resume"
        )
    if args.config is not None or any(getattr(args, name, None) is not None for name in SERVE_OVERRIDES):
        cfg = load_serve_config(args)
        now = cfg.model_dump(mode="json")
        if config_hash(now) != journal.config_hash:
            raise ConfigError(
                f"--resume {args.resume}: this config (hash {config_hash(now)}) is not the one the "
                f"mission flew ({journal.config_hash}): "
                + "; ".join(config_differences(journal.config, now))
                + " -- give the first run's --config and flags, or none (the journal's config is used)"
            )
        return journal, cfg, log_dir
    try:
        cfg = Config.model_validate(journal.config)
    except ValidationError as exc:
        e = exc.errors()[0]
        raise ConfigError(
            f"--resume {args.resume}: the journal's config is not valid: "
            f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}"
        ) from None
    return journal, check_serve_config(cfg), log_dir


def _check_adapters(cfg: Config) -> None:
    """The MAVSDK adapter without its package is refused now, not once the vehicles are waited for."""
    import importlib.util

    from vehicles.extras import missing_extra

    wanted = cfg.gcs.adapter == "mavsdk" or "mavsdk" in cfg.gcs.adapters.values()
    if wanted and importlib.util.find_spec("mavsdk") is None:
        reason = missing_extra(ModuleNotFoundError(name="mavsdk"))
        raise ConfigError(f"{reason}; or fly with the pymavlink adapter ([gcs] adapter, adapters; --adapter)")


def check_serve_config(cfg: Config) -> Config:
    """What ``gcs serve`` refuses beyond the schema: planner, envelope, secrets, roster, signing key."""
    from gcs.model.planners import planner_problem

    problem = planner_problem(cfg.planner.name, cfg.mission.mavs)
    if problem is not None:  # (refused here, not at the first step with the fleet in the air)
        raise ConfigError(f"{problem} ([planner] name; --vehicles, [mission] mavs)")
    check_envelope(cfg)
    _check_adapters(cfg)
    credentials(cfg)  # a missing, empty or world-readable secret is refused before anything runs
    from gcs.roster import check_roster

    problems = check_roster(cfg)
    if cfg.gcs.signing.key_file is not None:  # a key that cannot be used is refused before the log dir exists
        from vehicles.mavlink.signing import SigningError, load_key

        try:
            load_key(Path(cfg.gcs.signing.key_file))
        except SigningError as exc:
            problems.append(str(exc))
    if problems:
        raise ConfigError("\n".join(problems))
    return cfg


def credentials(cfg: Config) -> Credentials:
    """The bridges' secrets and TLS context, or a ConfigError with one line per problem."""
    from gcs.bridges.credentials import CredentialError, load_credentials

    try:
        return load_credentials(cfg.gcs.bridges)
    except CredentialError as exc:
        raise ConfigError("\n".join(f"gcs.bridges.{line}" for line in str(exc).splitlines())) from None


def add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="fly the planner over MAVLink (the live ground station)")
    add_serve_arguments(p)
    p.add_argument(
        "--resume",
        metavar="LOGDIR",
        help="take back the airborne fleet of the mission logged in LOGDIR "
        "(a GCS that crashed): no take-off, the step and tracker from its journal, appending to its "
        "logs; its config is the journal's (a --config or config flag given must be the same)",
    )
    p.set_defaults(handler=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    journal = None
    if getattr(args, "resume", None):
        journal, cfg, log_dir = resume_config(args)
    else:
        cfg = load_serve_config(args)
        log_dir = Path(args.log_dir) if args.log_dir else Path("logs") / time.strftime("serve-%Y%m%d-%H%M%S")
    serial = [parse_serial(v) for v in args.serial or []]
    tcp = [parse_tcp(v) for v in args.tcp or []]
    udp = [parse_udp(v) for v in args.udp or ([] if serial or tcp else ["127.0.0.1:14550"])]
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--log-dir {log_dir}: cannot create: {exc.strerror}") from None
    setup_logging(log_dir)
    status = args.status == "on" or (args.status == "auto" and sys.stderr.isatty())
    host, port = udp[0] if udp else (None, 0)
    outcome = asyncio.run(
        serve(
            cfg,
            host,
            port,
            log_dir,
            status=status,
            announce=lambda m: print(m, flush=True),
            extra_udp=udp[1:],
            serial=serial,
            tcp=tcp,
            journal=journal,
        )
    )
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
    from vehicles.mavlink.lograte import RateLimitFilter

    fh.addFilter(
        RateLimitFilter(max_lines_per_s=20.0)
    )  # whatever a peer sends, the log grows by a bounded number of lines a second
    sh.addFilter(
        RateLimitFilter(period_s=60.0, burst=3, max_lines_per_s=5.0)
    )  # the operator's terminal: fewer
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
    log_limits: dict = field(default_factory=dict)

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
            out["http"] = dict(vars(self.livemap.stats))
        if self.log_limits:
            out["log_lines_suppressed"] = sum(limit.suppressed for limit in self.log_limits.values())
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
    from gcs.bridges.credentials import PASSWORD_ENV
    from gcs.bridges.feed import MissionFeed
    from gcs.bridges.livemap import LiveMap
    from gcs.bridges.loglimit import install
    from gcs.bridges.mqtt import MqttBridge

    ops.log_limits = install(b.log_lines_per_s)
    secrets = credentials(cfg)
    os.environ.pop(PASSWORD_ENV, None)  # read: child processes (mavsdk_server) need not inherit it
    sinks: list = []
    if b.http is not None:
        host, port = parse_http_address(b.http)
        ops.livemap = LiveMap(
            host,
            port,
            token=secrets.http_token,
            token_view=b.http_token_view,
            hosts=tuple(b.http_hosts),
            max_clients=b.http_max_clients,
            tls=secrets.http_tls,
        )
        try:
            bound = await ops.livemap.start()
        except OSError as exc:
            raise ConfigError(f"--http {b.http}: cannot listen: {exc.strerror or exc}") from None
        sinks.append(ops.livemap)
        ops.jobs.append(("livemap", ops.livemap.run))
        if announce is not None:
            guard = (
                "token needed for commands" + (" and viewing" if b.http_token_view else "")
                if secrets.http_token
                else "commands from this machine's browser only"
            )
            announce(f"gcs serve: live map on {ops.livemap.scheme}://{host}:{bound}/ ({guard})")
    if b.mqtt is not None:
        address = parse_mqtt_url(b.mqtt)
        ops.mqtt = MqttBridge(
            address.host,
            address.port,
            prefix=b.mqtt_prefix,
            buffer=b.mqtt_buffer,
            username=secrets.mqtt_username,
            password=secrets.mqtt_password,
            tls=secrets.mqtt_tls,
        )
        sinks.append(ops.mqtt)
        ops.jobs.append(("mqtt", ops.mqtt.run))
        if announce is not None:
            who = f" as {secrets.mqtt_username}" if secrets.mqtt_username else ""
            announce(f"gcs serve: MQTT {b.mqtt}{who} prefix {b.mqtt_prefix}/")
    mqtt = ops.mqtt
    ops.feed = MissionFeed(cfg, mission, sinks, dropped=(lambda: mqtt.stats.dropped) if mqtt else (lambda: 0))
    for bridge in (mqtt, ops.livemap):  # the same commands by MQTT and from the map page
        if bridge is not None:
            bridge.handler = ops.feed.handle
    ops.feed.publish_layout()
    ops.feed.publish_status()
    ops.jobs.append(("feed", ops.feed.run))
    return ops


async def serve(
    cfg: Config,
    host: str | None,
    port: int,
    log_dir: Path,
    status: bool = False,
    ready: asyncio.Future | None = None,
    announce: Callable[[str], None] | None = None,
    extra_udp: Sequence[tuple[str, int]] = (),
    serial: Sequence[tuple[str, int]] = (),
    tcp: Sequence[tuple[str, int]] = (),
    journal: Journal | None = None,
) -> Outcome:
    """Run one mission on ``host:port`` (None: no UDP), further UDP sockets and serial lines; returns its
    :class:`Outcome` (never raises on a bad packet).  With ``journal`` (``--resume``) the mission takes its
    airborne fleet back and both logs are appended to (a torn last record cut off first)."""
    warm_up(cfg)
    st = Station(cfg, log_dir, journal)
    try:
        udp = ([(host, port)] if host is not None else []) + list(extra_udp)
        listening, addr = await open_links(st.link, udp, serial, tcp)
        early = st.catch_early_stops()
        if announce is not None:
            announce(f"gcs serve: listening on {', '.join(listening)}, logs in {log_dir}")
        st.record_start(listening, addr)
        mission = await st.build_mission()
        st.ops = await open_bridges(cfg, mission, announce)
        st.hand_stops_to(mission, early)
        if ready is not None and not ready.done():
            ready.set_result(addr)
        async with asyncio.TaskGroup() as tg:
            helpers = [tg.create_task(job, name=name) for name, job in st.side_tasks(mission, status)]
            task = tg.create_task(st.ops.around(mission.run()), name="mission")
            task.add_done_callback(lambda _t: [h.cancel() for h in helpers])
        outcome = task.result()
        outcome.summary.update(station_summary(st.link, mission.roster, st.vclock, st.fleet, st.forwarder))
        (log_dir / "summary.json").write_text(
            json.dumps(
                {"code": outcome.code, "reason": outcome.reason, **outcome.summary}, indent=2, default=str
            )
        )
        return outcome
    finally:
        await st.close()


class Station:
    """What one ``gcs serve`` owns from start to close: the logs, the link, the fleet's state, the clock and the
    side tasks' inputs; :meth:`close` releases every one of them, whatever happened."""

    def __init__(self, cfg: Config, log_dir: Path, journal: Journal | None) -> None:
        from gcs.keys import signing_from_config

        g = self.gcs_cfg = cfg.gcs
        self.cfg, self.journal = cfg, journal
        resuming = journal is not None
        dialect = open_dialect()
        self.tlog = TlogWriter(log_dir / "mission.tlog", append=resuming)
        self.mlog = MissionLog(log_dir / "mission.jsonl", append=resuming)
        if resuming and (self.tlog.repaired or self.mlog.repaired):
            log.warning(
                "resume: cut a torn last record off the logs (tlog %d bytes, journal %d bytes)",
                self.tlog.repaired,
                self.mlog.repaired,
            )
        self.vclock = VehicleClock(fixed=g.vehicle_clock)
        self.link = MavLink(
            dialect,
            g.sysid,
            g.compid,
            g.link_timeout_s,
            recorder=self.tlog,
            signing=signing_from_config(g, dialect),
        )
        self.mavsdk = SharedMavsdkHub(g.mavsdk_url, self.link)
        self.fleet = Fleet(g.link_timeout_s, vehicle_clock=self.vclock, flavour_for=g.flavour_for)
        self.req = Requester(self.link, g.command_timeout_s, g.command_retries, g.command_resend_s)
        self.ops: Bridges | None = None
        self.forwarder: Any = None
        self.telemetry: TelemetryRequests | None = None

    def catch_early_stops(self) -> list[str]:
        """A Ctrl-C between "listening" and the mission's own handlers is kept for the mission."""
        early: list[str] = []
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, early.append, sig.name)
        return early

    def hand_stops_to(self, mission: Mission, early: list[str]) -> None:
        """SIGINT/SIGTERM (and SIGUSR1) ask the mission to land everyone; one caught early is passed on."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, mission.request_end, sig.name)
        loop.add_signal_handler(signal.SIGUSR1, mission.request_end, "operator (SIGUSR1)")
        for name in early[:2]:  # (a second one: stop waiting for the landing, as after the handlers)
            mission.request_end(name)

    def record_start(self, listening: list[str], addr: tuple[str, int] | None) -> None:
        dump, j = self.cfg.model_dump(mode="json"), self.journal
        self.mlog.record(
            "start",
            listen=list(addr) if addr else None,
            links=listening,
            config=dump,
            config_hash=config_hash(dump),
            resume=None
            if j is None
            else {
                "from_step": j.state.step + 1,
                "run": j.runs + 1,
                "repaired_bytes": {"tlog": self.tlog.repaired, "journal": self.mlog.repaired},
            },
        )

    async def build_mission(self) -> Mission:
        """The fleet fed by the link, the forwarder (if any), and the mission with its roster wired in."""
        cfg, g, link, fleet = self.cfg, self.gcs_cfg, self.link, self.fleet
        link.add_handler(fleet.feed)
        if g.forward:
            from gcs.forward import Forwarder, parse_forward

            self.forwarder = Forwarder(link, [parse_forward(f) for f in g.forward])
            await self.forwarder.open()
        frame = RegionFrame(Origin(cfg.origin.lat, cfg.origin.lon, cfg.origin.alt))
        streams = SetpointStreams(g.setpoint_hz, g.setpoint_expiry_s, self.vclock.wall)
        mission = Mission(
            cfg,
            fleet,
            frame,
            make_factory(cfg, link, self.req, frame, self.mavsdk),
            streams,
            self.mlog,
            self.vclock,
        )
        mission.secure_vehicle = onboard_securer(cfg, self.req, frame)
        mission.resume_journal = self.journal
        mission.routes_of = link.routes_of
        self.wire_roster(mission.roster)
        return mission

    def wire_roster(self, roster: Roster) -> None:
        """Who the station listens to, logs and asks telemetry of: the roster's named vehicles (any, if none)."""
        mlog, link, fleet = self.mlog, self.link, self.fleet
        telemetry = self.telemetry = TelemetryRequests(
            self.req,
            fleet.alive,
            self.gcs_cfg.telemetry_hz,
            wanted=lambda sysids: [s for s in sysids if roster.may_command(s)],
        )

        def on_event(e: Any, v: VehicleState) -> None:
            if (
                roster.open or v.sysid in roster.named
            ):  # strays' events are counted (fleet.events), not logged
                mlog.record("link", event=e.value, sysid=v.sysid)
            roster.on_fleet_event(e, v)
            if e is Event.REBOOTED:
                telemetry.renew(v.sysid)  # a rebooted autopilot forgot the rates it was asked for

        fleet.on_event = on_event
        link.on_conflict = roster.on_link_conflict
        link.mission_sysids = set(roster.named) or None  # unnamed: bounded tlog budget, no HEARTBEAT from us
        self.vclock.follow(set(roster.named) or None)  # only the named vehicles' clocks set ours
        roster.on_change = lambda what, sysid, why: mlog.record("roster", what=what, sysid=sysid, why=why)

    def side_tasks(self, mission: Mission, status: bool) -> list[tuple[str, Coroutine[Any, Any, None]]]:
        """One coroutine per concern beside the mission (cancelled when it returns)."""
        g, link, vclock = self.gcs_cfg, self.link, self.vclock
        assert self.telemetry is not None and self.ops is not None
        jobs: list[tuple[str, Coroutine[Any, Any, None]]] = [
            ("heartbeat", link.heartbeat_loop(lambda: vclock.wall(1.0 / g.heartbeat_hz))),
            ("setpoints", mission.streams.run()),
            ("watchdog", watchdog(self.fleet, link, self.mlog, g.link_timeout_s)),
            ("flusher", flusher(self.tlog, self.mlog)),
            ("identify", mission.roster.identify(self.fleet, self.req.autopilot_version)),
            ("telemetry", self.telemetry.run()),
        ]
        if status:
            from gcs.status_view import run_status_view

            jobs.append(("status", run_status_view(mission, link)))
        return jobs + [(name, supervised(name, job)) for name, job in self.ops.jobs]

    async def close(self) -> None:
        """Everything released, in order: signal handlers, the MAVSDK hub, the bridges, the forwarder, the link,
        then the logs (a repeated Ctrl-C no longer cuts their closing)."""
        with contextlib.suppress(Exception):
            loop = asyncio.get_running_loop()
            loop.remove_signal_handler(signal.SIGUSR1)
            ignore_further_stops(loop)  # the mission is over (its ending already ran)
        self.mavsdk.close()
        if self.ops is not None:
            await self.ops.close()
        if self.forwarder is not None:
            self.forwarder.close()
        self.link.close()
        self.tlog.close()
        self.mlog.close()


__all__ = ["EXIT_OK", "add_serve", "cmd_serve", "serve"]
