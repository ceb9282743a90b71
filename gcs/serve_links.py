"""The station's links and vehicles for ``gcs serve``: every socket and serial line opened, one MAVSDK hub
when a vehicle wants it, and the adapter each vehicle gets.

Kept apart from the wiring in :mod:`gcs.serve` so that each refusal names its flag: a port that cannot
be bound is a ``--udp`` error, a device that cannot be opened a ``--serial`` one.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

from gcs.config import Config
from gcs.fleet.adapters.base import Vehicle
from gcs.fleet.frames import RegionFrame
from gcs.fleet.state import VehicleState
from gcs.onboard.limits import Firmware, OnboardPolicy, OnboardReport, secure
from vehicles.core.config import ConfigError
from vehicles.mavlink.link import MavLink
from vehicles.protocols.commands import Requester

log = logging.getLogger("gcs.serve")


async def open_links(
    link: MavLink,
    udp: Sequence[tuple[str, int]],
    serial: Sequence[tuple[str, int]],
    tcp: Sequence[tuple[str, int]],
) -> tuple[list[str], tuple[str, int] | None]:
    """Every link of the station; (what listens, for the log and the start record; the first UDP address)."""
    listening: list[str] = []
    addr: tuple[str, int] | None = None
    for h, p in udp:
        try:
            a = await link.open(h, p)
        except OSError as exc:
            raise ConfigError(f"--udp {h}:{p}: cannot listen: {exc.strerror}") from None
        addr = addr or a
        listening.append(f"udp {a[0]}:{a[1]}")
    for device, baud in serial:
        try:
            await link.open_serial(device, baud)
        except (OSError, ValueError) as exc:  # pyserial's SerialException is an OSError
            raise ConfigError(f"--serial {device}:{baud}: cannot open: {exc}") from None
        listening.append(f"serial {device} at {baud} baud")
    for h, p in tcp:
        listening.append(link.open_tcp(h, p))
    if not listening:
        raise ConfigError("no link: give --udp, --serial and/or --tcp")
    log.info("listening on %s", ", ".join(listening))
    return listening, addr


class SharedMavsdkHub:
    """The GCS's one MAVSDK hub, made when the first MAVSDK vehicle asks for it (never, if none does).

    Lazy because MAVSDK starts a server process and is an optional extra: a fleet of pymavlink
    vehicles neither needs it installed nor pays for it.
    """

    def __init__(self, url: str, link: MavLink) -> None:
        self.url, self.link = url, link
        self.hub: Any = None  # gcs.fleet.adapters.mavsdk_vehicle.MavsdkHub, once made

    def get(self) -> Any:
        if self.hub is None:
            from gcs.fleet.adapters.mavsdk_vehicle import MavsdkHub

            self.hub = MavsdkHub(self.url, link=self.link)
        return self.hub

    def close(self) -> None:
        hub = self.hub
        if hub is None:
            return
        if hub.raw:
            log.info(
                "MAVSDK raw connection: %d frames in, %d out, %d unroutable",
                hub.raw_in,
                hub.raw_out,
                hub.raw_unroutable,
            )
        hub.close()


def make_factory(cfg: Config, link: MavLink, req: Requester, frame: RegionFrame, mavsdk: SharedMavsdkHub):
    from gcs.fleet.adapters.pymavlink_vehicle import PymavlinkVehicle

    def factory(state: VehicleState) -> Vehicle:
        global_frame = cfg.gcs.frame == "global" or (cfg.gcs.frame == "auto" and state.flavour == "ardupilot")
        if cfg.gcs.adapter_for(state.sysid) == "mavsdk":
            from gcs.fleet.adapters.mavsdk_vehicle import MavsdkVehicle

            return MavsdkVehicle(
                state, frame, mavsdk.get(), global_frame, discover_timeout=cfg.gcs.wait_timeout_s
            )
        return PymavlinkVehicle(state, frame, link, req, global_frame)

    return factory


def onboard_securer(cfg: Config, req: Requester, frame: RegionFrame):
    """(vehicle state, verify_first) -> the vehicle's :class:`OnboardReport`: the fence and failsafes it carries."""
    g = cfg.gcs
    policy = OnboardPolicy(
        g.failsafe,
        frame.to_geodetic,
        cfg.region.length,
        cfg.region.width,
        g.geofence_margin_m,
        g.ceiling_m + g.failsafe.ceiling_margin_m,
        g.sysid,
        timeout_s=g.command_timeout_s,
    )

    async def secure_one(state: VehicleState, verify_first: bool = False) -> OnboardReport:
        return await secure(req, Firmware.of(state), policy, verify_first)

    return secure_one


def warm_up(cfg: Config) -> None:
    """The compiled kernels (planner, tracker, safety geometry) loaded before any link opens: compiled inside
    the running loop they held it for seconds, starving the heartbeats (a 5 s GCS failsafe fired)."""
    from gcs.mission.planning import LivePlanner
    from gcs.safety.geometry import warm_up as warm_up_safety

    began = time.perf_counter()
    LivePlanner(cfg).warm_up()
    warm_up_safety()
    log.info("compiled kernels ready in %.2f s", time.perf_counter() - began)
