"""``sim_vehicles``: the command line of the vehicle emulator.

``sim_vehicles spawn --count N [--out HOST:PORT ...] [--sysid-start S] [--targets B] [--seed S]
[--config PATH] [--speedup K] [--autopilot px4|ardupilot|generic] [--truth-log PATH] [--stats PATH]
[--battery-minutes M] [--battery-swap-seconds S] [--battery-fault SYSID:KIND ...]``

``sim_vehicles proxy --listen HOST:PORT --to HOST:PORT [--loss P] ...``: the link impairment proxy
(``sim_vehicles.netem``), placed between the vehicles and the GCS.

``sim_vehicles camera --tcp HOST:PORT ... | --udp [HOST:]PORT --out HOST:PORT [--truth-log PATH]``: virtual
targets for real vehicles (``sim_vehicles.companion``): their cameras' detections to the GCS.

A configuration problem is one line on stderr and exit status 2, before any socket is opened.
SIGINT and SIGTERM stop the fleet cleanly: sockets closed, truth log flushed, link counters
logged (and written to ``--stats``), exit status 0.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim_vehicles.config import load_emulator_config
from sim_vehicles.netem.impairment import Outage, parse_outage
from vehicles.core.config import ConfigError
from vehicles.exit_status import ignore_further_stops, run_command
from vehicles.mavlink.hostport import Address, parse_host_port


def parse_address(text: str) -> Address:
    """``--out HOST:PORT`` -> (host, port), with a one-line reason when it is not one."""
    try:
        return parse_host_port("--out", text)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def parse_serial_outage(text: str) -> Outage:
    """``--serial-outage START:DURATION`` in wall seconds -> an outage of the radio (as the proxy's)."""
    try:
        return parse_outage(text)
    except ValueError:
        raise ConfigError(
            f"--serial-outage = {text!r}: expected START:DURATION in seconds, START >= 0 and DURATION > 0"
        ) from None


def parse_battery_fault(text: str) -> tuple[int, str]:
    """``--battery-fault SYSID:KIND`` -> (sysid, kind); the kind is checked against the fleet's list later."""
    sysid, sep, kind = text.partition(":")
    try:
        number = int(sysid)
    except ValueError:
        number = -1
    if not sep or number < 1 or not kind:
        raise ConfigError(f"--battery-fault = {text!r}: expected SYSID:KIND, e.g. 2:stuck")
    return number, kind


def parse_battery_charge(text: str) -> tuple[int, float]:
    """``--battery-charge SYSID:FRACTION`` -> (sysid, charge at boot in (0, 1])."""
    sysid, sep, value = text.partition(":")
    try:
        number, charge = int(sysid), float(value)
    except ValueError:
        number, charge = -1, -1.0
    if not sep or number < 1 or not 0.0 < charge <= 1.0:
        raise ConfigError(
            f"--battery-charge = {text!r}: expected SYSID:FRACTION with FRACTION in (0, 1], e.g. 2:0.6"
        )
    return number, charge


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sim_vehicles", description="Emulated PX4 multirotors over MAVLink 2"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("spawn", help="start N emulated vehicles sharing one world of moving targets")
    p.add_argument("--count", type=int, help="number of vehicles (default: mission.mavs)")
    p.add_argument(
        "--out",
        action="append",
        metavar="HOST:PORT",
        help="where every vehicle sends (repeatable; 127.0.0.1:14550)",
    )
    p.add_argument("--sysid-start", type=int, default=1, help="system id of the first vehicle (default 1)")
    p.add_argument("--targets", type=int, help="B, number of moving targets (targets.count)")
    p.add_argument("--seed", type=int, help="seed of the targets and the sensors (simulation.seed)")
    p.add_argument("--config", help="TOML config file (default: the embedded demo field, = config/demo.toml)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    p.add_argument(
        "--truth-log", type=Path, help="write true targets and footprints per world tick (JSON lines)"
    )
    p.add_argument(
        "--autopilot",
        choices=["px4", "ardupilot", "generic"],
        default="px4",
        help="which autopilot the vehicles behave like: PX4 (default), ArduCopter, or a generic "
        "MAVSDK-server-like stack (sim_vehicles.flavours)",
    )
    p.add_argument("--stats", type=Path, help="write each vehicle's link counters as JSON on exit")
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing key (gcs keygen FILE): sign everything, refuse unsigned frames",
    )
    p.add_argument(
        "--trust-setup-signing",
        action="store_true",
        help="accept SETUP_SIGNING (key provisioning) over these UDP links; off by default, as PX4 "
        "accepts it over USB only",
    )
    p.add_argument(
        "--serial",
        action="store_true",
        help="every vehicle also gets a telemetry radio on a pseudo-terminal (path printed); "
        "open it with gcs serve --serial PATH:BAUD",
    )
    p.add_argument("--serial-baud", type=int, default=57600, help="the radios' air rate, 8N1 (default 57600)")
    p.add_argument(
        "--serial-outage",
        action="append",
        metavar="START:DURATION",
        default=[],
        help="a radio fade: nothing crosses from START for DURATION wall seconds (repeatable)",
    )
    p.add_argument("--serial-only", action="store_true", help="the radio is the only link (no UDP output)")
    p.add_argument(
        "--serial-fade-on-signal",
        type=float,
        default=5.0,
        metavar="SECONDS",
        help="kill -USR1 makes every radio fade for this long, from then (default 5)",
    )
    p.add_argument(
        "--battery-minutes",
        type=float,
        metavar="M",
        help="the realistic battery: M simulated minutes of hover from full (emulator.battery_minutes); "
        "default: the flat battery of emulator.battery_flight_time",
    )
    p.add_argument(
        "--battery-swap-seconds",
        type=float,
        metavar="S",
        help="a ground crew fits a full pack to a vehicle landed and disarmed for S simulated seconds "
        "(emulator.battery_swap_seconds; default 0 = never)",
    )
    p.add_argument(
        "--battery-fault",
        action="append",
        metavar="SYSID:KIND",
        default=[],
        help="what vehicle SYSID reports of its battery: none, minus-one, jump, contradict or stuck "
        "(sim_vehicles.battery_gauge; repeatable)",
    )
    p.add_argument(
        "--battery-charge",
        action="append",
        metavar="SYSID:FRACTION",
        default=[],
        help="vehicle SYSID boots with this charge instead of emulator.battery_initial (repeatable)",
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    p.set_defaults(handler=cmd_spawn)
    cam = sub.add_parser(
        "camera",
        help="the emulator's world and one downward camera per vehicle, beside real "
        "autopilots: their telemetry in, their detections (TARGET_RELATIVE) out to the GCS",
    )
    cam.add_argument(
        "--tcp",
        action="append",
        metavar="HOST:PORT",
        default=[],
        help="an autopilot's spare MAVLink port to hear it on, e.g. SITL SERIAL1 (5762 + 10 N); repeatable",
    )
    cam.add_argument(
        "--udp",
        action="append",
        metavar="[HOST:]PORT",
        default=[],
        help="listen here for the vehicles' telemetry a forwarder mirrors (gcs serve --forward); repeatable",
    )
    cam.add_argument(
        "--out",
        metavar="HOST:PORT",
        default="127.0.0.1:14550",
        help="where the detections go: the GCS's UDP port (default 127.0.0.1:14550)",
    )
    cam.add_argument(
        "--sysids",
        metavar="S[,S...]",
        help="the vehicles served (default 1..mission.mavs); others are dropped and counted",
    )
    cam.add_argument("--targets", type=int, help="B, number of moving targets (targets.count)")
    cam.add_argument("--seed", type=int, help="seed of the targets and the sensors (simulation.seed)")
    cam.add_argument(
        "--config", help="TOML config file (default: the embedded demo field, = config/demo.toml)"
    )
    cam.add_argument(
        "--truth-log", type=Path, help="write true targets and footprints per world tick (JSON lines)"
    )
    cam.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing key: sign the detections, refuse unsigned telemetry",
    )
    cam.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    cam.set_defaults(handler=cmd_camera)
    from sim_vehicles.netem.cli import add_proxy_arguments, cmd_proxy

    proxy = sub.add_parser(
        "proxy", help="a UDP proxy that impairs the link: loss, bursts, reordering, delay, outages"
    )
    add_proxy_arguments(proxy)
    proxy.set_defaults(handler=cmd_proxy)
    return parser


def cmd_spawn(args: argparse.Namespace) -> int:
    from sim_vehicles.fleet import EmulatedFleet, FleetSpec

    logging.basicConfig(level=args.log_level, format="%(name)s: %(message)s", stream=sys.stderr)
    cfg = load_emulator_config(
        args.config,
        {
            "targets.count": args.targets,
            "simulation.seed": args.seed,
            "emulator.battery_minutes": args.battery_minutes,
            "emulator.battery_swap_seconds": args.battery_swap_seconds,
        },
        {
            "targets.count": "--targets",
            "simulation.seed": "--seed",
            "emulator.battery_minutes": "--battery-minutes",
            "emulator.battery_swap_seconds": "--battery-swap-seconds",
        },
    )
    outs = tuple(parse_address(a) for a in (args.out or ["127.0.0.1:14550"]))
    spec = FleetSpec(
        count=args.count if args.count is not None else cfg.mission.mavs,
        sysid_start=args.sysid_start,
        outs=outs,
        speedup=args.speedup,
        truth_log=args.truth_log,
        stats=args.stats,
        serial=args.serial or args.serial_only,
        serial_baud=args.serial_baud,
        serial_outages=tuple(parse_serial_outage(o) for o in args.serial_outage),
        serial_only=args.serial_only,
        serial_fade_s=args.serial_fade_on_signal,
        signing_key=args.signing_key,
        trust_setup_signing=args.trust_setup_signing,
        autopilot=args.autopilot,
        battery_faults=tuple(parse_battery_fault(f) for f in args.battery_fault),
        battery_charges=tuple(parse_battery_charge(c) for c in args.battery_charge),
    )
    if not 300 <= args.serial_baud <= 4_000_000:
        raise ConfigError(f"--serial-baud = {args.serial_baud}: must be in 300..4000000")
    if args.truth_log is not None and not args.truth_log.parent.is_dir():
        raise ConfigError(f"--truth-log = {str(args.truth_log)!r}: no such directory")
    fleet = EmulatedFleet(cfg, spec, cfg.simulation.seed)
    asyncio.run(_serve(fleet))
    return 0


def parse_sysids(text: str | None, mavs: int) -> list[int]:
    """``--sysids 1,2,3`` (default 1..mission.mavs) -> the sysids a camera serves."""
    if text is None:
        return list(range(1, mavs + 1))
    try:
        out = sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise ConfigError(f"--sysids = {text!r}: expected system ids like 1,2,3") from None
    if not out or not all(1 <= s <= 254 for s in out):
        raise ConfigError(f"--sysids = {text!r}: system ids must be in 1..254")
    return out


def cmd_camera(args: argparse.Namespace) -> int:
    from sim_vehicles.companion import CompanionCamera
    from vehicles.mavlink.hostport import parse_host_port

    logging.basicConfig(level=args.log_level, format="%(name)s: %(message)s", stream=sys.stderr)
    cfg = load_emulator_config(
        args.config,
        {"targets.count": args.targets, "simulation.seed": args.seed},
        {"targets.count": "--targets", "simulation.seed": "--seed"},
    )
    if not args.tcp and not args.udp:
        raise ConfigError(
            "sim_vehicles camera: no telemetry to see the vehicles by: give --tcp (an autopilot's "
            "spare port) and/or --udp (where a forwarder mirrors them)"
        )
    try:
        tcp = [parse_host_port("--tcp", t) for t in args.tcp]
        udp = [parse_host_port("--udp", u, allow_zero=True, default_host="127.0.0.1") for u in args.udp]
        out = parse_host_port("--out", args.out)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if args.truth_log is not None and not args.truth_log.parent.is_dir():
        raise ConfigError(f"--truth-log = {str(args.truth_log)!r}: no such directory")
    if args.signing_key is not None:
        from vehicles.mavlink.signing import SigningError, load_key

        try:
            load_key(args.signing_key)
        except SigningError as exc:
            raise ConfigError(str(exc)) from None
    camera = CompanionCamera(
        cfg,
        cfg.simulation.seed,
        parse_sysids(args.sysids, cfg.mission.mavs),
        out,
        tcp,
        udp,
        args.truth_log,
        args.signing_key,
    )
    asyncio.run(_run_camera(camera))
    return 0


async def _run_camera(camera: Any) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await camera.run(stop, lambda line: print(line, flush=True))
    finally:
        ignore_further_stops(loop)


async def _serve(fleet: EmulatedFleet) -> None:  # type: ignore[name-defined]  # noqa: F821
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    loop.add_signal_handler(signal.SIGUSR1, fleet.fade_radios)  # a radio fade "now" (--serial-fade-on-signal)

    def announce(line: str) -> None:
        print(line, flush=True)

    try:
        await fleet.run(stop, announce)
    finally:
        ignore_further_stops(loop)  # stopped: what is left is the loop closing and the process exiting


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command("sim_vehicles", lambda: args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
