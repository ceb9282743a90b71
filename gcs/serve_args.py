"""The command line of ``gcs serve`` (and ``gcs demo``): its arguments, how they parse, and which
config key each one overrides.  Apart from :mod:`gcs.serve` so that the process's wiring and its
options are read (and changed) one at a time."""

from __future__ import annotations

import argparse

from vehicles.core.config import ConfigError
from vehicles.mavlink.hostport import Address, parse_host_port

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
    "mqtt_username": "gcs.bridges.mqtt_username",
    "mqtt_password_file": "gcs.bridges.mqtt_password_file",
    "mqtt_ca_file": "gcs.bridges.mqtt_ca_file",
    "mqtt_cert_file": "gcs.bridges.mqtt_cert_file",
    "mqtt_key_file": "gcs.bridges.mqtt_key_file",
    "http_token_file": "gcs.bridges.http_token_file",
    "http_token_view": "gcs.bridges.http_token_view",
    "http_cert_file": "gcs.bridges.http_cert_file",
    "http_key_file": "gcs.bridges.http_key_file",
    "http_host": "gcs.bridges.http_hosts",
    "signing_key": "gcs.signing.key_file",
    "flavour": "gcs.flavour",
    "vehicle_clock": "gcs.vehicle_clock",
    "forward": "gcs.forward",
}


def parse_udp(value: str) -> Address:
    """``--udp [HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1, PORT 0 is any free port."""
    try:
        return parse_host_port("--udp", value, allow_zero=True, default_host="127.0.0.1")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def parse_tcp(value: str) -> Address:
    """``--tcp HOST:PORT`` -> (host, port): a TCP server to connect to (an ArduPilot SITL's 5760, a router)."""
    try:
        return parse_host_port("--tcp", value)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def parse_serial(value: str) -> tuple[str, int]:
    """``DEVICE[:BAUD]`` -> (device, baud); BAUD defaults to 57600 (a SiK radio's serial rate)."""
    device, sep, baud = value.rpartition(":")
    if not sep or not baud.isdigit():
        device, baud = value, "57600"
    b = int(baud)
    if not device:
        raise ConfigError(f"--serial {value!r}: DEVICE is missing")
    if not 300 <= b <= 4_000_000:
        raise ConfigError(f"--serial {value!r}: BAUD must be in 300..4000000")
    return device, b


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--udp",
        action="append",
        metavar="[HOST:]PORT",
        help="listen on this UDP address (repeatable; default 127.0.0.1:14550 unless --serial or --tcp "
        "is given)",
    )
    p.add_argument(
        "--tcp",
        action="append",
        metavar="HOST:PORT",
        help="connect to this TCP server, as QGroundControl does to an ArduPilot SITL's port 5760 or a "
        "companion's MAVLink router (repeatable; connects again after a drop)",
    )
    p.add_argument(
        "--serial",
        action="append",
        metavar="DEVICE[:BAUD]",
        help="a serial telemetry radio, e.g. /dev/ttyUSB0:57600 (repeatable; BAUD defaults to 57600); "
        "a vehicle heard on several links is one vehicle",
    )
    p.add_argument("--config", help="TOML config file (default: the embedded demo field, = config/demo.toml)")
    p.add_argument("--vehicles", type=int, help="number of vehicles to fly (mission.mavs)")
    p.add_argument("--steps", type=int, help="planning steps (mission.steps)")
    p.add_argument(
        "--log-dir", help="where mission.tlog, mission.jsonl and summary.json go (default logs/serve-TIME)"
    )
    p.add_argument(
        "--seed", type=int, help="seed of the tracker's guesses and the start nodes (simulation.seed)"
    )
    p.add_argument(
        "--adapter", choices=["pymavlink", "mavsdk"], help="adapter of every vehicle (gcs.adapter)"
    )
    p.add_argument(
        "--frame",
        choices=["auto", "local", "global"],
        help="setpoint frame (gcs.frame; default auto: global for ArduPilot, local for the others)",
    )
    p.add_argument("--step-policy", choices=["arrive", "period"], help="gcs.step_policy")
    p.add_argument("--mavsdk-url", help="MAVSDK connection (gcs.mavsdk_url)")
    p.add_argument(
        "--flavour",
        choices=["auto", "px4", "ardupilot", "generic"],
        help="how to speak to every autopilot (gcs.flavour; default auto: from HEARTBEAT/AUTOPILOT_VERSION)",
    )
    p.add_argument(
        "--forward",
        action="append",
        metavar="udp:HOST:PORT",
        help="mirror the vehicles' traffic to a monitor such as QGroundControl, and pass its read "
        "requests back (repeatable; gcs.forward)",
    )
    p.add_argument(
        "--vehicle-clock",
        type=float,
        metavar="SCALE",
        help="pin the vehicles' clock, vehicle s per wall s (gcs.vehicle_clock; 1.0 for real autopilots)",
    )
    p.add_argument("--status", choices=["auto", "on", "off"], default="auto", help="live status table")
    p.add_argument(
        "--mqtt",
        metavar="mqtt[s]://HOST:PORT",
        help="publish to and take commands from this MQTT "
        "broker; mqtts:// is TLS (gcs.bridges.mqtt; default off)",
    )
    p.add_argument("--mqtt-prefix", metavar="P", help="topic prefix (gcs.bridges.mqtt_prefix, default gcs)")
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key (gcs keygen FILE): sign everything, "
        "refuse unsigned and badly signed frames (gcs.signing.key_file; default off)",
    )
    p.add_argument(
        "--http",
        metavar="[HOST:]PORT",
        help="serve the live map here; HOST defaults to 127.0.0.1 (gcs.bridges.http; default off)",
    )
    # Secrets only by file or environment: a command line is visible to every user of the machine (ps).
    p.add_argument(
        "--mqtt-username",
        metavar="USER",
        help="MQTT user (gcs.bridges.mqtt_username); the password "
        "comes from --mqtt-password-file or $GCS_MQTT_PASSWORD",
    )
    p.add_argument(
        "--mqtt-password-file",
        metavar="FILE",
        help="file holding the MQTT password, mode 600 (gcs.bridges.mqtt_password_file)",
    )
    p.add_argument(
        "--mqtt-ca-file", metavar="PEM", help="CA of the broker's certificate (gcs.bridges.mqtt_ca_file)"
    )
    p.add_argument("--mqtt-cert-file", metavar="PEM", help="client certificate (gcs.bridges.mqtt_cert_file)")
    p.add_argument(
        "--mqtt-key-file", metavar="PEM", help="its private key, mode 600 (gcs.bridges.mqtt_key_file)"
    )
    p.add_argument(
        "--http-token-file",
        metavar="FILE",
        help="bearer token the live map's commands need, mode 600 (gcs.bridges.http_token_file)",
    )
    p.add_argument(
        "--http-token-view",
        action="store_const",
        const=True,
        help="viewing the live map needs the token too (gcs.bridges.http_token_view)",
    )
    p.add_argument(
        "--http-cert-file",
        metavar="PEM",
        help="serve the live map over HTTPS with this certificate (gcs.bridges.http_cert_file)",
    )
    p.add_argument(
        "--http-key-file", metavar="PEM", help="its private key, mode 600 (gcs.bridges.http_key_file)"
    )
    p.add_argument(
        "--http-host",
        metavar="NAME",
        action="append",
        help="a name or address operators reach the "
        "live map by (repeatable; gcs.bridges.http_hosts); loopback's are always allowed",
    )
