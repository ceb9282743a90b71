"""The ``[gcs]`` section: how the live ground station talks to and flies the vehicles.

Everything a field operator may want to tune without touching code lives here: the GCS's own
MAVLink identity, link-loss timeouts (MAVSDK #2727 asks for exactly this), setpoint rate and
expiry, the step policy, the safety envelope (separation, vertical spacing, geofence, ceiling,
minimum altitude), the adapter of every vehicle, and the operators' bridges (``[gcs.bridges]``).

Times are in *vehicle seconds*: the GCS follows the vehicles' own clock (``time_boot_ms``), so an
emulator running ``--speedup 10`` and a real autopilot are flown by the same numbers.

The section alone cannot check the flight envelope, because that depends on the tree and the
number of MAVs of the root config; :func:`gcs.config.check_envelope` does, and ``gcs serve`` calls it
right after loading, so a config that would command a vehicle above the ceiling or into the ground is
refused before anything flies.
"""

from __future__ import annotations

import re
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from gcs.bridges.addresses import WILDCARDS, check_prefix, is_loopback, parse_http_address, parse_mqtt_url
from gcs.config_failsafe import FailsafeConfig

AdapterName = Literal["pymavlink", "mavsdk"]
_HOST_NAME = re.compile(r"^(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?)$")
FlavourName = Literal["auto", "px4", "ardupilot", "generic"]


class BridgesConfig(BaseModel):
    """``[gcs.bridges]``: the operators' view -- MQTT bridge and live map; both off unless configured.

    ``mqtt = "mqtt[s]://HOST[:PORT]"`` publishes the mission under ``mqtt_prefix`` and takes operator
    commands (``gcs serve --mqtt``); ``http = "[HOST:]PORT"`` serves the live map (``--http``; HOST
    defaults to 127.0.0.1).  Rates are wall-clock: they are for people and dashboards, not autopilots.

    Only *where* secrets are lives here (files; the MQTT password may also come from
    ``$GCS_MQTT_PASSWORD``), never a secret itself: this section is copied into the mission log.
    The validators refuse combinations that would authenticate nobody or everybody (TLS options on
    plain ``mqtt://``, a map reachable from other machines without a token, every interface without
    ``http_hosts``); :mod:`gcs.bridges.credentials` checks the files themselves.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    mqtt: str | None = Field(None, description="broker URL mqtt[s]://HOST[:PORT]; None = no MQTT bridge")
    mqtt_prefix: str = Field("gcs", description="topic prefix P of every topic (P/status, P/cmd/<verb>, ...)")
    mqtt_buffer: int = Field(
        1000, ge=10, le=1_000_000, description="outgoing messages kept while the broker is away"
    )
    http: str | None = Field(None, description="live map address [HOST:]PORT; None = no live map")
    state_hz: float = Field(2.0, gt=0, le=20, description="per-vehicle state messages per second (wall)")
    status_period_s: float = Field(
        5.0, gt=0, le=3600, description="status re-sent this often besides phase changes"
    )
    # --- authenticated operators: secrets come from files (or the environment), never from here
    mqtt_username: str | None = Field(
        None,
        min_length=1,
        description="MQTT user of the GCS (password: mqtt_password_file or $GCS_MQTT_PASSWORD)",
    )
    mqtt_password_file: str | None = Field(None, description="file holding the MQTT password (mode 600)")
    mqtt_ca_file: str | None = Field(
        None, description="PEM CA that signed the broker's certificate (mqtts://; default: the system's CAs)"
    )
    mqtt_cert_file: str | None = Field(None, description="PEM client certificate, if the broker asks for one")
    mqtt_key_file: str | None = Field(
        None, description="its private key (mode 600), unless in mqtt_cert_file"
    )
    http_token_file: str | None = Field(
        None, description="file holding the live map's bearer token (mode 600); commands need it"
    )
    http_cert_file: str | None = Field(None, description="PEM certificate: serve the live map over HTTPS")
    http_key_file: str | None = Field(
        None, description="its private key (mode 600), unless in http_cert_file"
    )
    http_token_view: bool = Field(False, description="viewing (/events, /api/snapshot) needs the token too")
    http_hosts: list[str] = Field(
        default_factory=list,
        description="host names the live map answers to "
        "besides loopback's (Host and Origin are checked against them)",
    )
    http_max_clients: int = Field(16, ge=1, le=1000, description="live-map event streams open at once")
    log_lines_per_s: float = Field(
        10.0, gt=0, le=1000, description="log lines per second per bridge logger; the rest are counted"
    )

    @model_validator(mode="before")
    @classmethod
    def _no_secret_in_url(cls, data: object) -> object:
        """A URL with credentials is refused here, on the whole section, so the error shows no value."""
        url = data.get("mqtt") if isinstance(data, dict) else None
        if isinstance(url, str) and "@" in url.partition("//")[2].partition("/")[0]:
            parse_mqtt_url(url)  # raises, naming the host only (never the password)
        return data

    @field_validator("mqtt", "http")
    @classmethod
    def _address(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is not None:
            (parse_mqtt_url if info.field_name == "mqtt" else parse_http_address)(v)
        return v

    @field_validator("mqtt_prefix")
    @classmethod
    def _prefix(cls, v: str) -> str:
        return check_prefix(v)

    @field_validator("http_hosts")
    @classmethod
    def _hosts(cls, v: list[str]) -> list[str]:
        for name in v:
            if not _HOST_NAME.match(name):
                raise ValueError(f"{name!r}: a host name or IP address, without scheme, port or path")
        return v

    @model_validator(mode="after")
    def _operators(self) -> BridgesConfig:
        """Combinations that would authenticate nobody, or everybody, are refused here."""
        problems = []
        if self.mqtt is not None and not parse_mqtt_url(self.mqtt).tls:
            for key in ("mqtt_ca_file", "mqtt_cert_file", "mqtt_key_file"):
                if getattr(self, key) is not None:
                    problems.append(f"{key} needs an mqtts:// broker URL (mqtt = {self.mqtt!r})")
        if self.mqtt_key_file is not None and self.mqtt_cert_file is None:
            problems.append("mqtt_key_file without mqtt_cert_file")
        if self.http is not None:
            host, _ = parse_http_address(self.http)
            if not is_loopback(host) and self.http_token_file is None:
                problems.append(
                    f"http = {self.http!r} is reachable from other machines: set http_token_file "
                    "(--http-token-file), or bind to 127.0.0.1"
                )
            if host in WILDCARDS and not self.http_hosts:
                problems.append(
                    f"http = {self.http!r} listens on every interface: name the addresses operators "
                    "use in http_hosts (--http-host), so a forged Host (DNS rebinding) is refused"
                )
        if self.http_key_file is not None and self.http_cert_file is None:
            problems.append("http_key_file without http_cert_file")
        if self.http_token_view and self.http_token_file is None:
            problems.append("http_token_view needs http_token_file")
        if problems:
            raise ValueError("; ".join(problems))
        return self


# ---- signing and the named vehicles of a mission (vehicles/mavlink/signing.py, gcs/roster.py) ----
class SigningConfig(BaseModel):
    """``[gcs.signing]``: MAVLink 2 signing; off unless a key file is given (``gcs serve --signing-key``).

    With a key every frame we send is signed and every frame we get must be signed with it and
    fresh; ``allow_unsigned`` names the few types accepted unsigned anyway (each logged, and never
    used to keep a vehicle alive or to learn its address).  ``state_file`` keeps our timestamp and
    the replay state across restarts (default: beside the key, ``KEY.sysid255.state.json``).
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    key_file: str | None = Field(None, description="32-byte key written by `gcs keygen`; None = signing off")
    allow_unsigned: list[str] = Field(
        default_factory=lambda: ["RADIO_STATUS"],
        description="message names accepted unsigned (narrow; logged)",
    )
    state_file: str | None = Field(None, description="timestamp and replay state; default beside the key")

    @field_validator("allow_unsigned")
    @classmethod
    def _names(cls, v: list[str]) -> list[str]:
        for name in v:
            if not name.isidentifier() or name.upper() != name:
                raise ValueError(f"{name!r} is not a MAVLink message name (upper case, like RADIO_STATUS)")
            if name in ("SETUP_SIGNING", "HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK"):
                raise ValueError(f"{name!r} may never be accepted unsigned")
        return v


class NamedVehicle(BaseModel):
    """One vehicle of the mission: its sysid and, optionally, its AUTOPILOT_VERSION uid (int or "0x..." hex)."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    sysid: int = Field(ge=1, le=254)
    uid: int | str | None = Field(
        None, description="AUTOPILOT_VERSION.uid; the vehicle must report exactly this"
    )

    @field_validator("uid")
    @classmethod
    def _uid(cls, v: int | str | None) -> int | str | None:
        if isinstance(v, str):
            try:
                n = int(v, 0)
            except ValueError:
                raise ValueError(f'uid {v!r}: not an integer (decimal, or hex like "0x1f2e")') from None
            v = n
        if v is not None and not 0 < v < 2**64:
            raise ValueError(f"uid {v}: must be in 1..2^64-1 (0 means 'no uid' in MAVLink)")
        return v


class SpeedsConfig(BaseModel):
    """``[gcs.speeds]``: the vehicles' guided speeds, and how long a leg may take at them.

    Unset speeds are read from each vehicle (ArduCopter WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN,
    WPNAV_ACCEL; PX4 MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/_DN, MPC_ACC_HOR_MAX); set ones are written to every
    vehicle and read back.  A leg's deadline is ``deadline_factor`` x its time at those speeds +
    ``deadline_slack_s`` (never less than ``[gcs] step_timeout_s``): a vehicle late past it is "stalled".
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    horizontal_mps: float | None = Field(
        None, gt=0, le=50, description="guided horizontal speed; None = read"
    )
    up_mps: float | None = Field(None, gt=0, le=20, description="guided climb rate; None = read")
    down_mps: float | None = Field(None, gt=0, le=20, description="guided descent rate; None = read")
    deadline_factor: float = Field(
        2.0, ge=1.0, le=20.0, description="a leg may take this many times its time"
    )
    deadline_slack_s: float = Field(
        10.0, ge=0.0, le=600.0, description="plus this (vehicle s): settling, wind"
    )

    def wanted(self) -> dict[str, float | None]:
        return {"horizontal": self.horizontal_mps, "up": self.up_mps, "down": self.down_mps}


class GcsConfig(BaseModel):
    """The live ground station (``gcs serve``); every key has a field-sensible default."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    sysid: int = Field(255, ge=1, le=255, description="the GCS's own MAVLink system id")
    compid: int = Field(190, ge=1, le=255, description="MAV_COMP_ID_MISSIONPLANNER")
    heartbeat_hz: float = Field(1.0, gt=0, le=50)
    telemetry_hz: float = Field(10.0, gt=0, le=100, description="rate requested for position streams")
    # Large fleets and thin radios: a PX4 streams ATTITUDE, VFR_HUD, SYSTEM_TIME and its POSITION_TARGET
    # echoes whoever listens -- about a quarter of a vehicle's messages, none read by the mission.  "off"
    # asks each vehicle to stop them (SET_MESSAGE_INTERVAL -1, what PX4 and ArduPilot take); "leave" keeps
    # what the autopilot sends, for a second ground station (QGroundControl) watching the same vehicles.
    unread_streams: Literal["leave", "off"] = Field(
        "leave", description="'off': ask the vehicles to stop the streams the mission never reads"
    )
    link_timeout_s: float = Field(3.0, gt=0, le=600, description="silence after which a vehicle is lost")
    wait_timeout_s: float = Field(60.0, gt=0, description="wall seconds to wait for the configured vehicles")
    command_timeout_s: float = Field(1.0, gt=0, le=60, description="per attempt, vehicle seconds")
    command_retries: int = Field(3, ge=0, le=20)
    # Loss tolerance: re-send an unanswered command this often within its budget of
    # command_timeout_s x (command_retries + 1); >= command_timeout_s: once per command_timeout_s.
    command_resend_s: float | None = Field(
        0.25, gt=0, le=60, description="re-send interval of a command (wall s)"
    )

    # 10 Hz: PX4's COM_OF_LOSS_T is 1 s by default; at 20 % independent loss a window of 1 s goes without a
    # setpoint with probability 0.2^10 = 1e-7 (5 Hz: 0.2^5 = 3e-4, about once per vehicle in 10 minutes).
    setpoint_hz: float = Field(10.0, ge=4.0, le=100, description="stream rate per vehicle (>= 4 Hz)")
    setpoint_expiry_s: float = Field(1.0, gt=0, le=30, description="a setpoint not renewed in time stops")
    frame: Literal["auto", "local", "global"] = Field(
        "auto",
        description="setpoint frame: local NED through each vehicle's origin, or WGS-84 with altitude above "
        "home; auto = global for ArduPilot (its LOCAL_NED origin is the EKF's, which HOME_POSITION does not say), "
        "local for the others",
    )

    step_policy: Literal["arrive", "period"] = "arrive"
    arrive_tolerance_m: float = Field(3.0, gt=0)
    step_timeout_s: float = Field(
        60.0,
        gt=0,
        description="a leg's deadline at least (vehicle s); longer legs get "
        "theirs from the vehicle's speeds ([gcs.speeds])",
    )
    period_s: float = Field(10.0, gt=0, description="period policy: plan every period_s")
    settle_s: float = Field(0.5, ge=0, description="dwell at the node before the step's observations count")

    takeoff_altitude_m: float = Field(10.0, gt=0)
    takeoff_margin_m: float = Field(
        5.0,
        gt=0,
        le=50,
        description="take-off guard: a climb past its altitude "
        "plus this (or past the ceiling) is stopped at once",
    )
    end_action: Literal["land", "return"] = "land"
    land_timeout_s: float = Field(120.0, gt=0)

    min_battery: float = Field(0.2, ge=0, le=1, description="pre-flight: minimum remaining charge")
    battery_reserve: float = Field(
        0.25,
        ge=0,
        lt=1,
        description="a vehicle goes home when its battery, less the "
        "energy to get there, falls to this (fraction)",
    )
    battery_unknown: Literal["refuse", "estimate"] = Field(
        "estimate",
        description="a battery reported as nothing, -1, NaN, one that jumps up in flight or that its "
        "voltage contradicts: estimate it from flight time and battery_endurance_s, or refuse (not flown; brought "
        "home at once in flight)",
    )
    battery_endurance_s: float = Field(
        900.0,
        gt=0,
        le=36_000,
        description="hover endurance on a full battery "
        "(vehicle s), for the estimate until the drain is learnt from the reports",
    )
    battery_full: float = Field(
        0.95, gt=0, le=1, description="a landed vehicle whose battery reads this again (swapped) is a spare"
    )
    battery_swap_wait_s: float = Field(
        120.0,
        ge=0,
        le=36_000,
        description="with nobody left in the plan, how long "
        "(vehicle s) the mission waits for a landed vehicle's swap before it ends",
    )
    return_altitude_m: float | None = Field(
        None,
        gt=0,
        description="the altitude returns cross the field at; "
        "None = below the lowest hover layer by separation_m + 1 m",
    )
    min_gps_fix: int = Field(3, ge=0, le=8, description="arming waits for at least this GPS_RAW_INT.fix_type")
    arm_timeout_s: float = Field(
        120.0,
        gt=0,
        le=3600,
        description="vehicle seconds the arming rounds may take "
        "(an autopilot refuses until its GPS and EKF are ready: ArduCopter ~40 s after "
        "boot); then the mission stops in pre-flight, naming what each autopilot said",
    )

    separation_m: float = Field(3.0, gt=0, description="no two vehicles closer than this")
    vertical_spacing_m: float = Field(4.0, gt=0, description="altitude between the layers of vehicles")
    spread_m: float = Field(4.0, ge=0, description="radius of the per-vehicle offsets around a node centre")
    # "layers" = one altitude layer per vehicle (fleets of a few); "cells" = a column of its
    # own inside the node's cell for each vehicle there, a few transit layers shared (hundreds)
    deconfliction: Literal["layers", "cells"] = Field(
        "layers", description="how vehicles are kept apart: an altitude layer each, or columns in the cell"
    )
    transit_layers: int = Field(
        3,
        ge=1,
        le=32,
        description="cells: altitudes (vertical_spacing_m apart) above a level that horizontal legs share",
    )
    column_pitch_m: float | None = Field(
        None,
        gt=0,
        description="cells: distance between the columns of one "
        "node; None = separation_m + 2 x arrive_tolerance_m",
    )
    ceiling_m: float = Field(120.0, gt=0, description="no command above this (relative to home)")
    min_altitude_m: float = Field(5.0, ge=0, description="no command below this while flying the plan")
    geofence_margin_m: float = Field(0.0, ge=0, description="fence = region grown by this margin")

    # safety layer: who flies a vehicle its autopilot took back
    retake_control: bool = Field(
        False,
        description="take back (offboard again) a vehicle whose autopilot left offboard/guided by itself",
    )

    adapter: AdapterName = "pymavlink"
    adapters: dict[str, AdapterName] = Field(
        default_factory=dict, description="per-vehicle override: sysid (as a string key) -> adapter"
    )
    mavsdk_url: str = Field(
        "raw://",
        description="MAVSDK adapters' connection: raw:// = fed from the GCS's own "
        "link (one port); or a MAVSDK URL it listens on itself, e.g. udpin://127.0.0.1:14551",
    )
    flavour: FlavourName = Field(
        "auto",
        description="how to speak to each autopilot; auto = from HEARTBEAT "
        "and AUTOPILOT_VERSION (logged with the reason)",
    )
    flavours: dict[str, FlavourName] = Field(
        default_factory=dict, description="per-vehicle override: sysid (as a string key) -> flavour"
    )
    forward: list[str] = Field(
        default_factory=list,
        description="udp:HOST:PORT monitors (QGroundControl, "
        "MAVProxy) that get the vehicles' traffic; only their read requests come back",
    )
    vehicle_clock: float | None = Field(
        None,
        ge=0.05,
        le=100,
        description="pin the vehicles' clock "
        "(vehicle s per wall s; 1.0 for real autopilots); None = estimate",
    )

    bridges: BridgesConfig = BridgesConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    speeds: SpeedsConfig = SpeedsConfig()

    # signing, and the vehicles of the mission by name (empty = any vehicle heard, lowest sysids)
    signing: SigningConfig = SigningConfig()
    vehicles: list[NamedVehicle] = Field(
        default_factory=list,
        description="the mission's vehicles; others are watched and reported, never commanded",
    )

    @model_validator(mode="after")
    def _sysid_keys(self) -> GcsConfig:
        for name, table in (("adapters", self.adapters), ("flavours", self.flavours)):
            for key in table:
                if not key.isdigit() or not 1 <= int(key) <= 255:
                    raise ValueError(f"{name} key {key!r} is not a sysid in 1..255")
        seen: set[int] = set()
        for v in self.vehicles:
            if v.sysid in seen:
                raise ValueError(f"vehicles: sysid {v.sysid} named twice")
            if v.sysid == self.sysid:
                raise ValueError(f"vehicles: sysid {v.sysid} is the GCS's own sysid")
            seen.add(v.sysid)
        if self.signing.key_file is not None:
            mavsdk = sorted(k for k, a in self.adapters.items() if a == "mavsdk")
            if self.adapter == "mavsdk" or mavsdk:
                raise ValueError(
                    "signing.key_file: the mavsdk adapter speaks on its own unsigned link; "
                    "use the pymavlink adapter with signing"
                )
        return self

    @field_validator("forward")
    @classmethod
    def _forward(cls, v: list[str]) -> list[str]:
        from gcs.forward import parse_forward

        for item in v:
            parse_forward(item)
        return v

    def adapter_for(self, sysid: int) -> AdapterName:
        return self.adapters.get(str(sysid), self.adapter)

    def flavour_for(self, sysid: int) -> FlavourName:
        return self.flavours.get(str(sysid), self.flavour)


def column_pitch(g: GcsConfig) -> float:
    """The distance between two columns of one node (cells): by default two vehicles, each up to the
    arrival tolerance off its point toward the other, are still ``separation_m`` apart."""
    return g.column_pitch_m if g.column_pitch_m is not None else g.separation_m + 2 * g.arrive_tolerance_m
