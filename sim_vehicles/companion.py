"""``sim_vehicles camera``: virtual targets for real vehicles -- the emulator's world and cameras, no autopilots.

A real autopilot (ArduPilot's SITL, a drone on an empty field) has no camera that sees the paper's
moving targets.  This process is the companion computer's camera beside each one: it hears every
vehicle's GLOBAL_POSITION_INT the way the GCS does (a TCP client to an autopilot's spare port, e.g. SITL
SERIAL1 on 5762 + 10 N, asking for the position stream as a companion would; or a UDP port a forwarder
mirrors the vehicles to), moves the targets of the emulator's world (same config, same seed, same
tracks as ``sim_vehicles spawn``), and sends each vehicle's detections (TARGET_RELATIVE, as the
emulator does) to the GCS at ``--out`` from the camera component (MAV_COMP_ID_CAMERA) under that
vehicle's sysid, with a HEARTBEAT of its own.  The truth log is the emulator's, so ``gcs evaluate``
scores the mission from ground truth.

Time: the world runs on the vehicles' own clock -- its time is the latest ``time_boot_ms`` of any
vehicle (what the GCS stamps its steps with), each vehicle's stamps mapped onto it by that vehicle's
offset -- so targets neither run ahead of a slow SITL nor stop for a stalled camera.  A detection is
made at the instant of the position it used (the world state of that instant) and is sent as an
offset from that position; a position older than :data:`STALE_S` vehicle seconds makes none.
Bad input -- a sysid not served, a position outside the earth -- is dropped and counted.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicles.camera import CameraModel, Detection, detect, footprint
from sim_vehicles.config import EmulatorFileConfig
from sim_vehicles.world import TargetWorld, TruthLog
from vehicles.clock import VehicleClock
from vehicles.geodesy import Origin
from vehicles.mavlink import dialect as dialect_pkg
from vehicles.mavlink.hostport import Address
from vehicles.mavlink.link import MavLink
from vehicles.mavlink.signing import Signing
from vehicles.protocols.commands import Requester
from vehicles.protocols.telemetry_rates import TelemetryRequests

log = logging.getLogger("sim_vehicles.camera")

MAV_COMP_ID_CAMERA = 100
MAV_TYPE_CAMERA = 30
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
TARGET_OBS_FRAME_LOCAL_OFFSET_NED = 2
LANDING_TARGET_TYPE_VISION_OTHER = 3
LISTEN_SYSID = 254  # the camera process's own identity on the links it listens to (never the GCS's 255)
STALE_S = 1.0  # vehicle seconds: a position older than this makes no detection
HISTORY_S = 5.0  # vehicle seconds of world states kept, to detect at a position's own instant
OFFBOARD_MODES = {3: {4}, 12: None}  # HEARTBEAT.autopilot -> custom modes that follow the GCS (PX4: main 6)


@dataclass
class Seen:
    """What the camera knows of one vehicle: its last position and its clock's offset onto world time."""

    sysid: int
    stamp_s: float = -math.inf  # vehicle time of the last position
    received: float = -math.inf  # wall time it arrived
    enu: tuple[float, float, float] | None = None
    offset_s: float = 0.0  # world time = vehicle time + offset
    armed: bool = False
    mode: str = "UNKNOWN"
    autopilot_compid: int | None = None


@dataclass
class CameraCounters:
    positions: int = 0
    detections_sent: int = 0
    frames: int = 0
    stale_frames: int = 0
    dropped_unknown_sysid: int = 0
    dropped_bad_position: int = 0
    heartbeats_sent: int = 0
    per_sysid: dict[int, int] = field(default_factory=dict)


class CompanionCamera:
    """The world, one camera per served vehicle, and the links in and out (see the module docstring)."""

    def __init__(
        self,
        cfg: EmulatorFileConfig,
        seed: int,
        sysids: list[int],
        out: Address,
        tcp: list[Address] = (),
        udp: list[Address] = (),
        truth_log: Path | None = None,
        signing_key: Path | None = None,
    ) -> None:
        from vehicles.core.randomness import run_streams

        self.cfg, self.seed, self.sysids, self.out = cfg, seed, list(sysids), out
        self.tcp, self.udp, self.truth_path = list(tcp), list(udp), truth_log
        self.dialect = dialect_pkg.load()
        self.origin = Origin(cfg.origin.lat, cfg.origin.lon, cfg.origin.alt)
        self.dt = 1.0 / cfg.emulator.world_hz
        self.camera = CameraModel(
            cfg.camera.fov_deg, cfg.sensor.noise, cfg.sensor.miss_probability, cfg.sensor.false_positive_rate
        )
        streams = run_streams(seed, 0)
        self.world = TargetWorld(cfg.target_model(), streams.world)
        rngs = streams.sensor.spawn(len(self.sysids))
        self.rng = dict(zip(self.sysids, rngs, strict=True))
        self.seen = {s: Seen(s) for s in self.sysids}
        self.counters = CameraCounters()
        self.world_t = 0.0
        self.ticks = 0
        self.history: deque[tuple[float, np.ndarray]] = deque(
            maxlen=max(2, int(HISTORY_S * cfg.emulator.world_hz))
        )
        self.history.append((0.0, self.world.states.copy()))
        self.signing_key = signing_key
        self._signing = self._signings()
        self.encoders = {
            s: self.dialect.MAVLink(None, srcSystem=s, srcComponent=MAV_COMP_ID_CAMERA) for s in self.sysids
        }
        for s, enc in self.encoders.items():
            self._signing[s].attach(enc)
        self.link = MavLink(
            self.dialect,
            LISTEN_SYSID,
            MAV_COMP_ID_CAMERA,
            link_timeout_s=3.0,
            signing=self._signing.get("listen", Signing(None)),
        )
        self.link.add_handler(self._on_message)
        self.truth: TruthLog | None = None
        self._out: asyncio.DatagramTransport | None = None
        self.clock = VehicleClock()
        self.clock.follow(set(self.sysids))

    def _signings(self) -> dict[Any, Signing]:
        if self.signing_key is None:
            return {s: Signing(None) for s in [*self.sysids, "listen"]}
        from vehicles.mavlink.signing import load_key, state_path_for

        key = load_key(self.signing_key)
        out: dict[Any, Signing] = {
            s: Signing(key, state_path=state_path_for(self.signing_key, 1000 + s)) for s in self.sysids
        }
        out["listen"] = Signing(key, state_path=state_path_for(self.signing_key, LISTEN_SYSID))
        return out

    # ------------------------------------------------------------------ in
    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind not in ("GLOBAL_POSITION_INT", "HEARTBEAT"):
            return
        sysid = msg.get_srcSystem()
        v = self.seen.get(sysid)
        if v is None:
            if kind == "GLOBAL_POSITION_INT":
                self.counters.dropped_unknown_sysid += 1
            return
        if kind == "HEARTBEAT":
            if msg.autopilot == MAV_AUTOPILOT_INVALID or (
                v.autopilot_compid not in (None, msg.get_srcComponent())
            ):
                return
            v.autopilot_compid = msg.get_srcComponent()
            v.armed = bool(msg.base_mode & 128)
            v.mode = mode_name(int(msg.autopilot), int(msg.custom_mode))
            return
        if v.autopilot_compid is not None and msg.get_srcComponent() != v.autopilot_compid:
            return  # another component's idea of the position: the autopilot's counts
        enu = self._position(msg)
        if enu is None:
            self.counters.dropped_bad_position += 1
            return
        now = time.monotonic()
        stamp = int(msg.time_boot_ms) / 1000.0
        v.stamp_s, v.received, v.enu = stamp, now, enu
        self.counters.positions += 1
        self.clock.observe(sysid, int(msg.time_boot_ms))
        self._align(v)

    def _position(self, m: Any) -> tuple[float, float, float] | None:
        """Region ENU of a GLOBAL_POSITION_INT, or None for what is no position (ArduPilot's zeros before its
        EKF origin, latitudes and longitudes outside the earth)."""
        from vehicles.geodesy import geodetic_to_enu

        lat, lon, alt = m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0
        if (m.lat == 0 and m.lon == 0) or (m.alt == 0 and m.relative_alt == 0):
            return None
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -1000 < alt < 20_000):
            return None
        e, n, u = geodetic_to_enu(self.origin, lat, lon, alt)
        out = (float(e), float(n), float(u))
        return out if all(map(math.isfinite, out)) else None

    def _estimate(self, v: Seen, now: float) -> float:
        """Vehicle ``v``'s own clock now, extrapolated from its last stamp (at most STALE_S ahead)."""
        return v.stamp_s + min((now - v.received) * self.rate(), STALE_S)

    def _align(self, v: Seen) -> None:
        """World time is the latest vehicle clock (the leader's, offset 0); every other keeps its lag as offset."""
        now = time.monotonic()
        heard = [s for s in self.seen.values() if s.enu is not None]
        lead = max(self._estimate(s, now) for s in heard)
        for s in heard:
            s.offset_s = lead - self._estimate(s, now)

    def rate(self) -> float:
        """Vehicle seconds per wall second (a SITL's own speed), estimated as the GCS does; 1 until known."""
        return self.clock.scale

    def vehicle_now(self) -> float | None:
        """World time now (None before any position)."""
        heard = [s for s in self.seen.values() if s.enu is not None]
        if not heard:
            return None
        now = time.monotonic()
        return max(self._estimate(s, now) + s.offset_s for s in heard)

    # ------------------------------------------------------------------ out
    def _send(self, sysid: int, msg: Any) -> None:
        if self._out is None:
            return
        enc = self.encoders[sysid]
        self._signing[sysid].prepare(enc)
        buf = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        self._out.sendto(bytes(buf))

    def heartbeat(self) -> None:
        d = self.dialect
        for s in self.sysids:
            self._send(
                s,
                d.MAVLink_heartbeat_message(
                    MAV_TYPE_CAMERA, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3
                ),
            )
            self.counters.heartbeats_sent += 1

    def frame(self) -> list[list[int]]:
        """One camera frame of every served vehicle with a fresh position, at that position's own instant."""
        seen_ids = []
        d = self.dialect
        for s in self.sysids:
            v = self.seen[s]
            if v.enu is None or self.world_t - (v.stamp_s + v.offset_s) > STALE_S:
                self.counters.stale_frames += 1
                seen_ids.append([])
                continue
            instant = v.stamp_s + v.offset_s
            states = self.states_at(instant)
            dets = detect(self.camera, np.asarray(v.enu), states, self.rng[s])  # (nothing from the ground)
            self.counters.frames += 1
            for det in dets:
                self._send(s, offset_message(d, det, v))
            self.counters.detections_sent += len(dets)
            self.counters.per_sysid[s] = self.counters.per_sysid.get(s, 0) + len(dets)
            seen_ids.append([det.target for det in dets if not det.false_positive])
        return seen_ids

    def states_at(self, t: float) -> np.ndarray:
        """The true targets at world time ``t`` (the nearest tick kept)."""
        return min(self.history, key=lambda h: abs(h[0] - t))[1]

    # ------------------------------------------------------------------ the world on the vehicles' clock
    def advance(self, seen: list[list[int]] | None = None) -> int:
        """Step the world to the vehicles' current time; returns the ticks made."""
        now = self.vehicle_now()
        made = 0
        while now is not None and self.world_t + self.dt <= now:
            self.world.step(self.dt)
            self.ticks += 1
            self.world_t = self.ticks * self.dt
            self.history.append((self.world_t, self.world.states.copy()))
            if self.truth is not None:
                self.truth.tick(self.ticks, self.world_t, self.world.states, self.truth_vehicles(seen))
                seen = None
            made += 1
        return made

    def truth_vehicles(self, seen: list[list[int]] | None) -> list[dict[str, Any]]:
        fov = self.cfg.camera.fov_deg
        out = []
        for i, s in enumerate(self.sysids):
            v = self.seen[s]
            x, y, z = v.enu if v.enu is not None else (0.0, 0.0, 0.0)
            row: dict[str, Any] = {
                "sysid": s,
                "pos": [round(x, 3), round(y, 3), round(z, 3)],
                "footprint": [round(c, 3) for c in footprint(fov, x, y, z)],
                "armed": v.armed,
                "mode": v.mode,
            }
            if seen is not None:
                row["detected"] = seen[i]
            out.append(row)
        return out

    def header(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "origin": cfg.origin.model_dump(),
            "region": cfg.region.model_dump(),
            "fov_deg": cfg.camera.fov_deg,
            "world_hz": cfg.emulator.world_hz,
            "detection_hz": cfg.emulator.detection_hz,
            "speedup": None,
            "seed": self.seed,
            "targets": int(self.world.states.shape[0]),
            "sysids": self.sysids,
            "source": "sim_vehicles camera (the vehicles' own clock)",
            "frame": "local ENU (x east, y north, z up) from the origin; target state (x, vx, y, vy)",
        }

    # ------------------------------------------------------------------ run
    async def run(self, stop: asyncio.Event, announce: Any = print) -> None:
        loop = asyncio.get_running_loop()
        links = []
        for host, port in self.udp:
            a = await self.link.open(host, port)
            links.append(f"udp {a[0]}:{a[1]}")
        for host, port in self.tcp:
            links.append(self.link.open_tcp(host, port))
        self._out, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0), remote_addr=self.out
        )
        if self.truth_path is not None:
            self.truth = TruthLog(open(self.truth_path, "w", encoding="utf-8"))  # noqa: ASYNC230, SIM115 - the truth log is open for the whole run, closed at its end
            self.truth.header(self.header())
        announce(
            f"sim_vehicles camera: ready: sysids {self.sysids}, {self.world.states.shape[0]} target(s), "
            f"telemetry from {', '.join(links)}, detections to {self.out[0]}:{self.out[1]}"
        )
        try:
            async with asyncio.TaskGroup() as tg:
                jobs = [tg.create_task(self._world_loop()), tg.create_task(self._heartbeats())]
                if self.tcp:  # a spare autopilot port streams nothing until asked (ArduPilot SRn_* = 0)
                    req = Requester(self.link, timeout_s=1.0, retries=2)
                    ask = TelemetryRequests(req, lambda: [v for v in self.link_vehicles()], 10.0)
                    jobs.append(tg.create_task(ask.run()))
                await stop.wait()
                for j in jobs:
                    j.cancel()
        finally:
            self.close()
            announce("sim_vehicles camera: stopped: " + json.dumps(self.report(), separators=(",", ":")))

    def link_vehicles(self) -> list[Any]:
        """The served vehicles heard on a link, as the telemetry requests want them (sysid, lat, home)."""
        out = []
        for s in self.sysids:
            if s in self.link.peers and self.seen[s].autopilot_compid is not None:
                v = self.seen[s]
                out.append(_Asked(s, None if v.enu is None else v.enu[1], home=True))
        return out

    async def _world_loop(self) -> None:
        frame_period = 1.0 / self.cfg.emulator.detection_hz
        next_frame = frame_period
        while True:
            await asyncio.sleep(self.dt / max(self.rate(), 0.05) / 2)
            seen = None
            if self.world_t + 1e-9 >= next_frame:
                next_frame += frame_period
                seen = self.frame()
            self.advance(seen)

    async def _heartbeats(self) -> None:
        while True:
            self.heartbeat()
            await asyncio.sleep(1.0)

    def report(self) -> dict[str, Any]:
        c = self.counters
        return {
            "ticks": self.ticks,
            "world_time": round(self.world_t, 3),
            "rate": round(self.rate(), 3),
            "positions": c.positions,
            "frames": c.frames,
            "stale_frames": c.stale_frames,
            "detections_sent": c.detections_sent,
            "per_sysid": {str(k): n for k, n in c.per_sysid.items()},
            "dropped_unknown_sysid": c.dropped_unknown_sysid,
            "dropped_bad_position": c.dropped_bad_position,
            "link": {k: v for k, v in vars(self.link.stats).items() if k != "per_sysid_rx"},
        }

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()
            self.truth = None
        if self._out is not None:
            self._out.close()
        self.link.close()


@dataclass
class _Asked:
    """A vehicle as ``telemetry_rates.TelemetryRequests`` reads it: no position yet asks again."""

    sysid: int
    lat: float | None
    home: bool


def mode_name(autopilot: int, custom_mode: int) -> str:
    """The truth log's mode word: OFFBOARD when the autopilot follows the GCS (ArduPilot GUIDED, PX4 offboard)."""
    if autopilot == 3:
        return (
            "OFFBOARD"
            if custom_mode == 4
            else {9: "LAND", 6: "RTL", 5: "HOLD", 17: "HOLD"}.get(custom_mode, "OTHER")
        )
    if (custom_mode >> 16) & 0xFF == 6:
        return "OFFBOARD"
    return "OTHER"


def offset_message(d: Any, det: Detection, v: Seen) -> Any:
    """TARGET_RELATIVE in LOCAL_OFFSET_NED: the target from the position the detection was made at."""
    e0, n0, _ = v.enu  # type: ignore[misc]
    return d.MAVLink_target_relative_message(
        int(v.stamp_s * 1e6),
        det.target,
        TARGET_OBS_FRAME_LOCAL_OFFSET_NED,
        det.y - n0,
        det.x - e0,
        0.0,
        [det.std, det.std, 0.0],
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        LANDING_TARGET_TYPE_VISION_OTHER,
    )
