"""The ``[gcs]`` section: how the live ground station talks to and flies the vehicles.

Everything a field operator may want to tune without touching code lives here: the GCS's own
MAVLink identity, link-loss timeouts (MAVSDK #2727 asks for exactly this), setpoint rate and
expiry, the step policy, the safety envelope (separation, vertical spacing, geofence, ceiling,
minimum altitude), the adapter of every vehicle, and the operators' bridges (``[gcs.bridges]``).

Times are in *vehicle seconds*: the GCS follows the vehicles' own clock (``time_boot_ms``), so an
emulator running ``--speedup 10`` and a real autopilot are flown by the same numbers.

The section alone cannot check the flight envelope, because that depends on the tree and the
number of MAVs of the root config; :func:`check_envelope` does, and ``gcs serve`` calls it right
after loading, so a config that would command a vehicle above the ceiling or into the ground is
refused before anything flies.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from gcs.bridges.addresses import check_prefix, parse_http_address, parse_mqtt_url

if TYPE_CHECKING:  # the root config imports us; avoid the cycle at run time
    from gcs.config import Config

AdapterName = Literal["pymavlink", "mavsdk"]


class BridgesConfig(BaseModel):
    """``[gcs.bridges]``: the operators' view -- MQTT bridge and live map; both off unless configured.

    ``mqtt = "mqtt://HOST[:PORT]"`` publishes the mission under ``mqtt_prefix`` and takes operator
    commands (``gcs serve --mqtt``); ``http = "[HOST:]PORT"`` serves the live map (``--http``; HOST
    defaults to 127.0.0.1).  Rates are wall-clock: they are for people and dashboards, not autopilots.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    mqtt: str | None = Field(None, description="broker URL mqtt://HOST[:PORT]; None = no MQTT bridge")
    mqtt_prefix: str = Field("gcs", description="topic prefix P of every topic (P/status, P/cmd/<verb>, ...)")
    mqtt_buffer: int = Field(1000, ge=10, le=1_000_000, description="outgoing messages kept while the broker is away")
    http: str | None = Field(None, description="live map address [HOST:]PORT; None = no live map")
    state_hz: float = Field(2.0, gt=0, le=20, description="per-vehicle state messages per second (wall)")
    status_period_s: float = Field(5.0, gt=0, le=3600, description="status re-sent this often besides phase changes")

    @field_validator("mqtt")
    @classmethod
    def _mqtt_url(cls, v: str | None) -> str | None:
        if v is not None:
            parse_mqtt_url(v)
        return v

    @field_validator("mqtt_prefix")
    @classmethod
    def _prefix(cls, v: str) -> str:
        return check_prefix(v)

    @field_validator("http")
    @classmethod
    def _http(cls, v: str | None) -> str | None:
        if v is not None:
            parse_http_address(v)
        return v


class GcsConfig(BaseModel):
    """The live ground station (``gcs serve``); every key has a field-sensible default."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    sysid: int = Field(255, ge=1, le=255, description="the GCS's own MAVLink system id")
    compid: int = Field(190, ge=1, le=255, description="MAV_COMP_ID_MISSIONPLANNER")
    heartbeat_hz: float = Field(1.0, gt=0, le=50)
    telemetry_hz: float = Field(10.0, gt=0, le=100, description="rate requested for position streams")
    link_timeout_s: float = Field(3.0, gt=0, le=600, description="silence after which a vehicle is lost")
    wait_timeout_s: float = Field(60.0, gt=0, description="wall seconds to wait for the configured vehicles")
    command_timeout_s: float = Field(1.0, gt=0, le=60, description="per attempt, vehicle seconds")
    command_retries: int = Field(3, ge=0, le=20)

    setpoint_hz: float = Field(5.0, ge=4.0, le=100, description="stream rate per vehicle (>= 4 Hz)")
    setpoint_expiry_s: float = Field(1.0, gt=0, le=30, description="a setpoint not renewed in time stops")
    frame: Literal["local", "global"] = "local"

    step_policy: Literal["arrive", "period"] = "arrive"
    arrive_tolerance_m: float = Field(3.0, gt=0)
    step_timeout_s: float = Field(60.0, gt=0, description="arrive policy: plan again after this at the latest")
    period_s: float = Field(10.0, gt=0, description="period policy: plan every period_s")
    settle_s: float = Field(0.5, ge=0, description="dwell at the node before the step's observations count")

    takeoff_altitude_m: float = Field(10.0, gt=0)
    end_action: Literal["land", "return"] = "land"
    land_timeout_s: float = Field(120.0, gt=0)

    min_battery: float = Field(0.2, ge=0, le=1, description="pre-flight: minimum remaining charge")
    min_gps_fix: int = Field(3, ge=0, le=8, description="pre-flight: minimum GPS_RAW_INT.fix_type")

    separation_m: float = Field(3.0, gt=0, description="no two vehicles closer than this")
    vertical_spacing_m: float = Field(4.0, gt=0, description="altitude between the layers of vehicles")
    spread_m: float = Field(4.0, ge=0, description="radius of the per-vehicle offsets around a node centre")
    ceiling_m: float = Field(120.0, gt=0, description="no command above this (relative to home)")
    min_altitude_m: float = Field(5.0, ge=0, description="no command below this while flying the plan")
    geofence_margin_m: float = Field(0.0, ge=0, description="fence = region grown by this margin")

    # safety layer (issue 10): who flies a vehicle its autopilot took back
    retake_control: bool = Field(
        False, description="take back (offboard again) a vehicle whose autopilot left offboard/guided by itself"
    )

    adapter: AdapterName = "pymavlink"
    adapters: dict[str, AdapterName] = Field(
        default_factory=dict, description="per-vehicle override: sysid (as a string key) -> adapter"
    )
    mavsdk_url: str = Field("udpin://127.0.0.1:14551", description="connection MAVSDK adapters listen on")

    bridges: BridgesConfig = BridgesConfig()

    @model_validator(mode="after")
    def _sysid_keys(self) -> GcsConfig:
        for key in self.adapters:
            if not key.isdigit() or not 1 <= int(key) <= 255:
                raise ValueError(f"adapters key {key!r} is not a sysid in 1..255")
        return self

    def adapter_for(self, sysid: int) -> AdapterName:
        return self.adapters.get(str(sysid), self.adapter)


def layer_offsets(cfg: Config) -> list[float]:
    """Altitude added to a node's altitude for each vehicle slot: slot i flies i spacings higher."""
    return [i * cfg.gcs.vertical_spacing_m for i in range(cfg.mission.mavs)]


def check_envelope(cfg: Config) -> None:
    """Refuse a config whose commanded positions could leave the safety envelope.

    Every hover point is ``z_node + i * vertical_spacing`` (slot i), so the highest is the root's
    altitude plus (A - 1) spacings, the lowest the leaves' altitude.  Layers of two tree levels
    must not interleave (else two vehicles could fly level with each other), and the smallest
    vertical gap between any two layers must keep the separation.  Raises ``ConfigError``.
    """
    from gcs.config import ConfigError

    g = cfg.gcs
    tree = cfg.tree_geometry()
    a = cfg.mission.mavs
    top = float(tree.altitude[0]) + (a - 1) * g.vertical_spacing_m
    bottom = float(tree.z0)
    problems = []
    if top > g.ceiling_m:
        problems.append(
            f"gcs.ceiling_m = {g.ceiling_m}: the root's altitude {tree.altitude[0]:.1f} m plus {a - 1} x "
            f"gcs.vertical_spacing_m = {top:.1f} m is above the ceiling (smaller region, wider camera, or fewer levels)"
        )
    if bottom < g.min_altitude_m:
        problems.append(
            f"gcs.min_altitude_m = {g.min_altitude_m}: the leaves' altitude z0 = {bottom:.1f} m is below the minimum"
        )
    stack = (a - 1) * g.vertical_spacing_m
    if a > 1 and stack >= bottom:
        problems.append(
            f"gcs.vertical_spacing_m = {g.vertical_spacing_m}: {a} layers span {stack:.1f} m, not less than the "
            f"leaves' altitude {bottom:.1f} m, so layers of two tree levels would interleave"
        )
    gap = min(g.vertical_spacing_m, bottom - stack) if a > 1 else math.inf
    if gap < g.separation_m:
        problems.append(
            f"gcs.separation_m = {g.separation_m}: the smallest vertical gap between layers is {gap:.1f} m"
        )
    leaf_side = min(cfg.region.length, cfg.region.width) / tree.leaves_per_side
    if a > 1 and g.spread_m > 0:
        chord = 2 * g.spread_m * math.sin(math.pi / a)
        if chord < g.separation_m:
            problems.append(
                f"gcs.spread_m = {g.spread_m}: slots around a node are only {chord:.1f} m apart, less than "
                f"gcs.separation_m = {g.separation_m}"
            )
    if leaf_side / math.sqrt(2) - 2 * g.spread_m < g.separation_m:
        problems.append(
            f"gcs.spread_m = {g.spread_m}: slots of neighbouring nodes could come closer than gcs.separation_m "
            f"(leaf side {leaf_side:.1f} m)"
        )
    if g.takeoff_altitude_m + stack > g.ceiling_m:
        problems.append(f"gcs.takeoff_altitude_m = {g.takeoff_altitude_m}: the take-off layers exceed the ceiling")
    if g.setpoint_expiry_s * g.setpoint_hz < 2:
        problems.append(
            f"gcs.setpoint_expiry_s = {g.setpoint_expiry_s}: shorter than two setpoint periods at "
            f"gcs.setpoint_hz = {g.setpoint_hz}, so a stream would expire between two renewals"
        )
    if problems:
        raise ConfigError("\n".join(problems))
