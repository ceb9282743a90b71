"""The JSON the ground station publishes on MQTT and the commands it accepts, as pydantic models.

Every message carries ``schema_version`` so consumers can refuse what they do not understand;
bump :data:`SCHEMA_VERSION` on any incompatible change.  Topics (``P`` is the configured prefix):

| topic                      | model             | QoS | retained |
|----------------------------|-------------------|-----|----------|
| ``P/vehicles/<sysid>/state`` | :class:`VehicleReport` | 0 | yes |
| ``P/targets``              | :class:`Tracks`   | 0   | no       |
| ``P/plan``                 | :class:`Plan`     | 0   | no       |
| ``P/metrics``              | :class:`Metrics`  | 0   | no       |
| ``P/layout``               | :class:`Layout`   | 1   | yes      |
| ``P/status``               | :class:`Status`   | 1   | yes (last will: state "offline") |
| ``P/cmd/<verb>``           | :class:`CommandRequest` (verbs: pause, resume, land, rtl, set_alpha) | 1 | no |
| ``P/cmd/<verb>/result``    | :class:`CommandResult` | 1 | no |
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

SCHEMA_VERSION = 1

MissionState = Literal[
    "starting", "waiting", "preflight", "takeoff", "flying", "paused", "landing", "done", "failed", "offline"
]
VERBS = ("pause", "resume", "land", "rtl", "set_alpha", "unblock")


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_version: int = SCHEMA_VERSION
    time: float = Field(description="seconds since the Unix epoch when the GCS produced the message")


class RouteReport(BaseModel):
    """One link a vehicle is heard on (a UDP socket or a serial radio)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    link: str = Field(description="e.g. 'udp 127.0.0.1:14550' or 'serial /dev/ttyUSB0'")
    live: bool = Field(description="heard within a third of the link timeout")
    best: bool = Field(description="the one commands and setpoints go over")
    loss: float = Field(ge=0, le=1, description="recent share of frames lost on this link (sequence gaps)")


class VehicleReport(Message):
    sysid: int = Field(ge=1, le=255)
    mode: str
    armed: bool
    landed: bool
    x: float | None = Field(None, description="local ENU east (m)")
    y: float | None = Field(None, description="local ENU north (m)")
    z: float | None = Field(None, description="altitude above the origin (m)")
    lat: float | None = None
    lon: float | None = None
    node: int | None = Field(None, description="quad-tree node the vehicle is assigned to")
    depth: int | None = None
    battery: float | None = Field(
        None,
        description="remaining charge, 0..1, as the GCS believes it (the "
        "vehicle's report, or the GCS's estimate when the report is not trusted)",
    )
    battery_source: Literal["reported", "estimate", "unknown"] | None = Field(
        None, description="where `battery` comes from: the vehicle's report, the GCS's estimate, or neither"
    )
    return_in_s: float | None = Field(
        None,
        ge=0,
        description="vehicle seconds until the GCS sends it home for its "
        "battery (None: not in the plan, or no drain known)",
    )
    relief: str | None = Field(
        None,
        description="its part in the relief: plan, queued, homing, landing, landed, spare, launching, ready",
    )
    link: Literal["ok", "lost"] = "ok"
    last_heard: float | None = Field(None, description="seconds since the last packet")
    link_quality: float | None = Field(
        None, description="share of the autopilot's frames received (sequence gaps)"
    )
    routes: list[RouteReport] = Field(default_factory=list, description="every link the vehicle is heard on")
    fence: str | None = Field(None, description="on-board fence: verified, not carried (best effort), off")
    failsafe: str | None = Field(
        None, description="failsafe parameters before take-off: ok, fixed, differs, unknown"
    )


class Track(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    id: int = Field(ge=0)
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    position_std: float | None = Field(
        None, description="sqrt of the position variance (m); None if never seen"
    )
    seen: bool


class Tracks(Message):
    step: int = Field(ge=0)
    targets: list[Track]


class Assignment(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    sysid: int = Field(ge=1, le=255)
    node: int = Field(ge=0)
    depth: int = Field(ge=1)
    x: float
    y: float
    z: float


class Plan(Message):
    step: int = Field(ge=0)
    alpha: float = Field(ge=0, le=1)
    planner: str
    assignments: list[Assignment]


class Metrics(Message):
    step: int = Field(ge=0)
    g_t: float = Field(description="believed instantaneous score (Eq. 15) at this step")
    g: float = Field(description="believed running score (Eq. 11) so far")
    observed: int = Field(ge=0, description="targets believed observed at this step")
    targets: int = Field(ge=0)
    mqtt_dropped: int = Field(0, ge=0, description="bridge messages dropped so far (buffer full)")


class Layout(Message):
    """The fixed geometry of the mission, so a viewer can draw the region and the tree."""

    length: float = Field(gt=0, description="region extent east (m)")
    width: float = Field(gt=0, description="region extent north (m)")
    eps: int = Field(ge=1, le=9, description="quad-tree depth")
    z0: float = Field(gt=0, description="lowest altitude (m)")
    planner: str = "paper"
    origin_lat: float | None = None
    origin_lon: float | None = None


class Status(Message):
    state: MissionState
    step: int = Field(0, ge=0)
    steps: int | None = None
    alpha: float | None = None
    vehicles: int = Field(0, ge=0)
    message: str = ""


class CommandRequest(BaseModel):
    """A command on ``P/cmd/<verb>``; the payload may be empty for verbs without arguments."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    request_id: str | None = Field(None, max_length=128)
    alpha: float | None = Field(None, ge=0, le=1, description="for set_alpha")
    sysid: int | None = Field(None, ge=1, le=255, description="for unblock: the sysid an operator clears")


class CommandResult(Message):
    verb: str
    request_id: str | None = None
    ok: bool
    error: str | None = None
