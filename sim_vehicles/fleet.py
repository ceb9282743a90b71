"""The fleet: N vehicles and one world of targets in one asyncio process.

Why one process: SITL runs one heavy autopilot per process and knows nothing of targets; here N
light vehicles share one world, so every camera sees the same targets at the same instant.
Each vehicle has its own UDP socket (127.0.0.1, ephemeral port) so ground stations see N
separate links exactly as with N SITL instances.  One task runs the world clock: each tick
moves the targets, advances every autopilot, sends due telemetry and camera frames, and writes
the truth log; inbound datagrams are handled by the sockets' callbacks between ticks.  The ticks
are paced by :class:`sim_vehicles.pacing.Pacer`: after a stall the world advances one step, never
a burst, so simulated time dilates rather than skips (and the failsafes count only time the
vehicles simulated with their sockets served).
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicles import telemetry
from sim_vehicles.autopilot import Autopilot, Fence, default_params
from sim_vehicles.battery import battery_of
from sim_vehicles.battery_gauge import FAULTS, Gauge
from sim_vehicles.camera import CameraModel, detect, footprint
from sim_vehicles.config import EmulatorFileConfig
from sim_vehicles.flavours import FLAVOURS
from sim_vehicles.netem.impairment import Outage
from sim_vehicles.pacing import Pacer, SpeedWatch
from sim_vehicles.radio import PtyRadio
from sim_vehicles.vehicle import EmulatedVehicle
from sim_vehicles.vehicle_udp import configure_signing
from sim_vehicles.world import TargetWorld, TruthLog
from vehicles.core.config import ConfigError
from vehicles.core.randomness import run_streams
from vehicles.geodesy import Origin, local_to_global
from vehicles.mavlink import dialect as dialect_pkg
from vehicles.mavlink.hostport import Address

log = logging.getLogger("sim_vehicles.fleet")

MAX_TARGET_ID = 256  # TARGET_RELATIVE.id is a uint8
SPEED_WINDOW_S = 5.0  # wall seconds over which the effective speed is checked against --speedup


@dataclass(frozen=True)
class FleetSpec:
    """What ``sim_vehicles spawn`` was asked for, on top of the config file."""

    count: int
    sysid_start: int = 1
    outs: tuple[Address, ...] = (("127.0.0.1", 14550),)
    speedup: float = 1.0
    truth_log: Path | None = None
    stats: Path | None = None
    serial: bool = False  # --serial: every vehicle also has a telemetry radio on a pseudo-terminal
    serial_baud: int = 57600
    serial_outages: tuple[Outage, ...] = ()  # --serial-outage: radio fades, wall seconds after start
    serial_only: bool = False  # --serial-only: no UDP output at all
    serial_fade_s: float = 5.0  # --serial-fade-on-signal: how long SIGUSR1 cuts every radio
    signing_key: Path | None = None  # --signing-key: sign and check from boot
    trust_setup_signing: bool = False  # --trust-setup-signing: accept SETUP_SIGNING (provisioning)
    autopilot: str = "px4"  # sim_vehicles.flavours: px4, ardupilot, generic
    battery_faults: tuple[
        tuple[int, str], ...
    ] = ()  # --battery-fault SYSID:KIND (sim_vehicles.battery_gauge)
    battery_charges: tuple[tuple[int, float], ...] = ()  # --battery-charge SYSID:FRACTION (charge at boot)

    def check(self, cfg: EmulatorFileConfig) -> None:
        """Refuse what cannot work, before any socket is opened (ConfigError: exit 2)."""
        if self.count < 1:
            raise ConfigError(f"--count = {self.count}: need at least one vehicle")
        if not 1 <= self.sysid_start <= 255 or self.sysid_start + self.count - 1 > 255:
            raise ConfigError(
                f"--sysid-start = {self.sysid_start} with --count = {self.count}: "
                "system ids must stay within 1..255"
            )
        if not (math.isfinite(self.speedup) and 0 < self.speedup <= 1000):
            raise ConfigError(f"--speedup = {self.speedup}: must be in (0, 1000]")
        if self.autopilot not in FLAVOURS:
            raise ConfigError(f"--autopilot = {self.autopilot!r}: one of {', '.join(FLAVOURS)}")
        last = self.sysid_start + self.count - 1
        for sysid, kind in self.battery_faults:
            if not self.sysid_start <= sysid <= last:
                raise ConfigError(
                    f"--battery-fault {sysid}:{kind}: no vehicle {sysid} (sysids {self.sysid_start}..{last})"
                )
            if kind not in FAULTS:
                raise ConfigError(f"--battery-fault {sysid}:{kind}: KIND is one of {', '.join(FAULTS)}")
        if len({sysid for sysid, _ in self.battery_faults}) < len(self.battery_faults):
            raise ConfigError("--battery-fault: one fault per vehicle")
        if cfg.targets.count > MAX_TARGET_ID:
            raise ConfigError(
                f"targets.count = {cfg.targets.count}: "
                f"TARGET_RELATIVE carries a uint8 id, at most {MAX_TARGET_ID} targets"
            )


def ceiling_of(cfg: EmulatorFileConfig) -> float:
    """GF_MAX_VER_DIST: explicit, or 1.25 x the altitude of the quad-tree's root node."""
    if cfg.emulator.ceiling is not None:
        return cfg.emulator.ceiling
    return 1.25 * cfg.z0 * 2 ** (cfg.tree.depth - 1)


def homes_of(cfg: EmulatorFileConfig, count: int) -> np.ndarray:
    """(count, 3) take-off points: rows eastwards from the spawn point (default: region centre).

    One row unless ``emulator.spawn_row`` says how many stand in a row: a fleet of hundreds then
    fits the field as a block, every take-off column ``spawn_spacing`` from its neighbours."""
    emu = cfg.emulator
    x0 = emu.spawn_x if emu.spawn_x is not None else cfg.region.length / 2.0
    y0 = emu.spawn_y if emu.spawn_y is not None else cfg.region.width / 2.0
    homes = np.zeros((count, 3))
    row = emu.spawn_row or max(count, 1)
    i = np.arange(count)
    homes[:, 0] = x0 + emu.spawn_spacing * (i % row)
    homes[:, 1] = y0 + emu.spawn_spacing * (i // row)
    return homes


class EmulatedFleet:
    """N vehicles over one world; :meth:`run` until ``stop`` is set."""

    def __init__(self, cfg: EmulatorFileConfig, spec: FleetSpec, seed: int) -> None:
        spec.check(cfg)
        self.cfg, self.spec, self.seed = cfg, spec, seed
        emu = cfg.emulator
        self.dialect = dialect_pkg.load()
        self.origin = Origin(cfg.origin.lat, cfg.origin.lon, cfg.origin.alt)
        self.dt = 1.0 / emu.world_hz
        self._geo_pos: np.ndarray | None = (
            None  # the positions of the last WGS-84 conversion, and its answers
        )
        self._geo = np.zeros((0, 3))
        self.camera = CameraModel(
            fov_deg=cfg.camera.fov_deg,
            noise=cfg.sensor.noise,
            miss_probability=cfg.sensor.miss_probability,
            false_positive_rate=cfg.sensor.false_positive_rate,
        )
        streams = run_streams(seed, 0)
        self.world = TargetWorld(cfg.target_model(), streams.world)
        self.sensor_rngs = streams.sensor.spawn(spec.count)
        m = emu.fence_margin
        fence = Fence(
            -m, -m, cfg.region.length + m, cfg.region.width + m, ceiling_of(cfg), emu.fence_max_distance
        )
        homes = homes_of(cfg, spec.count)
        self.epoch0 = time.time()
        flavour = FLAVOURS[spec.autopilot]
        faults = dict(spec.battery_faults)
        charges = dict(spec.battery_charges)
        rates = telemetry.default_rates(emu, flavour.streams_on_request)
        self.vehicles: list[EmulatedVehicle] = []
        for i in range(spec.count):
            sysid = spec.sysid_start + i
            if fence.violation(homes[i], homes[i]) is not None:
                raise ConfigError(
                    f"emulator.spawn_x/spawn_y: vehicle {sysid} would start at ({homes[i][0]:.0f}, "
                    f"{homes[i][1]:.0f}), outside the fence"
                )
            ap = Autopilot(
                sysid=sysid,
                home=homes[i],
                params=default_params(emu, fence.ceiling, sysid, flavour),
                fence=fence,
                battery_flight_time=emu.battery_flight_time,
                soc=charges.get(sysid, emu.battery_initial),
                flavour=flavour,
                battery=battery_of(emu, charges.get(sysid)),
                gauge=Gauge(faults.get(sysid)),
                battery_swap_s=emu.battery_swap_seconds,
                prearm_seconds=emu.prearm_seconds,
            )
            uid = int.from_bytes(
                hashlib.sha256(f"{os.getpid()}:{self.epoch0}:{sysid}".encode()).digest()[:8], "little"
            )
            self.vehicles.append(
                EmulatedVehicle(
                    self.dialect,
                    ap,
                    self.origin,
                    [] if spec.serial_only else list(spec.outs),
                    rates,
                    self.epoch0,
                    uid,
                )
            )
        configure_signing(self.vehicles, spec.signing_key, spec.trust_setup_signing)
        self.pacer = Pacer(spec.speedup, self.dt, time.monotonic())
        self.watch = SpeedWatch(spec.speedup, self.dt, self.pacer.wall0, window=SPEED_WINDOW_S)
        self.ticks = 0
        self.truth: TruthLog | None = None

    # ------------------------------------------------------------------ lifecycle
    async def run(self, stop: asyncio.Event, announce: Any = print) -> None:
        loop = asyncio.get_running_loop()
        transports = []
        self.radios: dict[int, PtyRadio] = {}
        try:
            for v in self.vehicles:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda v=v: v.link, local_addr=("127.0.0.1", 0)
                )
                transports.append(transport)
                if self.spec.serial:
                    # The air rate counts simulated seconds, like every rate of the emulator: at --speedup K
                    # a 57600-baud radio carries K x 5760 bytes per wall second.
                    radio = PtyRadio(
                        self.spec.serial_baud * self.spec.speedup,
                        v.link.stream_received,
                        outages=self.spec.serial_outages,
                    )
                    radio.open()
                    v.link.attach_radio(radio)
                    self.radios[v.sysid] = radio
            if self.spec.truth_log is not None:
                self.truth = TruthLog(open(self.spec.truth_log, "w", encoding="utf-8"))  # noqa: ASYNC230, SIM115 - the truth log is open for the whole run, closed at its end
                self.truth.header(self._header())
            outs = "" if self.spec.serial_only else ", ".join(f"{h}:{p}" for h, p in self.spec.outs)
            for v in self.vehicles:
                announce(
                    f"sim_vehicles: sysid {v.sysid} on udp 127.0.0.1:{v.link.port} -> {outs or 'nowhere'}"
                )
                if v.sysid in self.radios:
                    announce(
                        f"sim_vehicles: sysid {v.sysid} on serial {self.radios[v.sysid].path} "
                        f"at {self.spec.serial_baud} baud"
                    )
            announce(
                f"sim_vehicles: ready: {len(self.vehicles)} vehicle(s), "
                f"{self.world.states.shape[0]} target(s), speedup {self.spec.speedup:g}, "
                f"autopilot {self.spec.autopilot}"
            )
            self.pacer = Pacer(self.spec.speedup, self.dt, time.monotonic())
            self.watch = SpeedWatch(self.spec.speedup, self.dt, self.pacer.wall0, window=SPEED_WINDOW_S)
            async with asyncio.TaskGroup() as tg:
                world = tg.create_task(self._world_loop())
                await stop.wait()
                world.cancel()
        finally:
            for t in transports:
                t.close()
            for radio in self.radios.values():
                radio.close()
            if self.truth is not None:
                self.truth.close()
            self._report()

    def fade_radios(self) -> None:
        """Every radio fades now for ``serial_fade_s`` (SIGUSR1); nothing if the fleet has none."""
        for radio in getattr(self, "radios", {}).values():
            radio.fade(self.spec.serial_fade_s)
        if getattr(self, "radios", None):
            log.warning("radios fade for %.1f s (SIGUSR1)", self.spec.serial_fade_s)

    def _header(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "origin": cfg.origin.model_dump(),
            "region": cfg.region.model_dump(),
            "fov_deg": cfg.camera.fov_deg,
            "world_hz": cfg.emulator.world_hz,
            "detection_hz": cfg.emulator.detection_hz,
            "speedup": self.spec.speedup,
            "seed": self.seed,
            "targets": int(self.world.states.shape[0]),
            "sysids": [v.sysid for v in self.vehicles],
            "epoch0": self.epoch0,
            "frame": "local ENU (x east, y north, z up) from the origin; target state (x, vx, y, vy)",
        }

    def stats(self) -> dict[str, Any]:
        now = time.monotonic()
        return {
            "ticks": self.ticks,
            "sim_time": round(self.ticks * self.dt, 6),
            "wall_time": round(now - self.pacer.wall0, 3),
            "speedup": self.spec.speedup,
            "effective_speed": round(self.pacer.effective_speed(self.ticks, now), 4),
            "slowest_speed": None if self.watch.slowest is None else round(self.watch.slowest, 4),
            "dilations": self.pacer.dilations,
            "dilated_wall_s": round(self.pacer.dilated_wall_s, 3),
            "vehicles": {str(v.sysid): v.link.counters.as_dict() for v in self.vehicles},
            "radios": {
                str(sysid): {**r.stats.as_dict(), "baud": self.spec.serial_baud, "path": r.path}
                for sysid, r in getattr(self, "radios", {}).items()
            },
        }

    def _report(self) -> None:
        stats = self.stats()
        log.info("stats %s", json.dumps(stats, separators=(",", ":")))
        if self.spec.stats is not None:
            tmp = self.spec.stats.with_suffix(self.spec.stats.suffix + ".tmp")
            tmp.write_text(json.dumps(stats, indent=1), encoding="utf-8")
            os.replace(tmp, self.spec.stats)

    # ------------------------------------------------------------------ the world clock
    async def _world_loop(self) -> None:
        dt = self.dt
        frame_period = 1.0 / self.cfg.emulator.detection_hz
        next_frame = frame_period
        while True:
            # sleep until the next tick is due; when behind, still yield so sockets are served first
            await asyncio.sleep(max(0.0, self.pacer.delay(self.ticks + 1, time.monotonic())))
            now = time.monotonic()
            self.pacer.start(self.ticks + 1, now)  # late: one step only, the schedule moves on (dilation)
            slow = self.watch.check(self.ticks, now)
            if slow is not None:
                log.warning(
                    "simulated time ran at x%.2f over the last %.0f s instead of --speedup %g: time dilates "
                    "(the machine is busy; fewer vehicles, lower rates or a lower speedup would keep up)",
                    slow,
                    SPEED_WINDOW_S,
                    self.spec.speedup,
                )
            self.ticks += 1
            t = self.ticks * dt
            self.world.step(dt)
            for v in self.vehicles:
                v.advance(t, dt)
            self._geodetic(t)
            for v in self.vehicles:
                v.publish(t)
            frame = t + 1e-9 >= next_frame
            if frame:
                next_frame += frame_period
                seen = self._camera_frame(t)
            if self.truth is not None:
                self.truth.tick(
                    self.ticks, t, self.world.states, self._truth_vehicles(seen if frame else None)
                )

    def _geodetic(self, t: float) -> None:
        """WGS-84 of every vehicle in one vectorised pymap3d call (per vehicle it dominated the CPU), for
        the vehicles that moved since the last tick only: one on the ground or holding still keeps its
        exact last answer (the conversion was a fifth of a small fleet's CPU at --speedup 10)."""
        pos = np.array([v.ap.pos for v in self.vehicles], dtype=float).reshape(-1, 3)
        last = self._geo_pos
        moved = (
            np.ones(len(pos), dtype=bool)
            if last is None or last.shape != pos.shape
            else np.any(pos != last, axis=1)
        )
        if moved.any():
            lat, lon, alt = local_to_global(self.origin, pos[moved, 0], pos[moved, 1], pos[moved, 2])
            if last is None or last.shape != pos.shape:
                self._geo = np.zeros_like(pos)
            self._geo[moved] = np.column_stack([lat, lon, alt])
            self._geo_pos = pos
        for v, (la, lo, al) in zip(self.vehicles, self._geo.tolist()):
            v.set_geodetic(t, la, lo, al)

    def _camera_frame(self, t: float) -> list[list[int]]:
        seen = []
        for v, rng in zip(self.vehicles, self.sensor_rngs):
            dets = detect(self.camera, v.ap.pos, self.world.states, rng)
            v.send_detections(dets, t)
            seen.append([d.target for d in dets if not d.false_positive])
        return seen

    def _truth_vehicles(self, seen: list[list[int]] | None) -> list[dict[str, Any]]:
        out = []
        fov = self.cfg.camera.fov_deg
        for i, v in enumerate(self.vehicles):
            x, y, z = (float(c) for c in v.ap.pos)
            row: dict[str, Any] = {
                "sysid": v.sysid,
                "pos": [round(x, 3), round(y, 3), round(z, 3)],
                "footprint": [round(c, 3) for c in footprint(fov, x, y, z)],
                "armed": v.ap.armed,
                "mode": v.ap.mode.name,
                "battery": round(
                    v.ap.battery.remaining, 5
                ),  # the true remaining fraction, whatever is reported
            }
            if seen is not None:
                row["detected"] = seen[i]
            out.append(row)
        return out
