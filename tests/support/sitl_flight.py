"""Flying ``gcs serve`` against ArduPilot's SITL, and reading the flight back from the GCS's own tlog.

:func:`fly` starts the GCS as a user would -- ``--tcp`` to each SITL's SERIAL0, or ``--udp`` behind
:mod:`mav_forwarder` (ArduPilot's ``sim_vehicle.py`` layout) -- with the embedded default config
unless told otherwise, and waits for it to end.  :class:`TlogView` reads the tlog with pymavlink:
what each vehicle reported (armed, altitude, position, its clock) and every command and setpoint the
GCS sent, so a test checks the flight from the vehicles' side, not from the GCS's summary alone.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from procs import read_until, stop_process
from serve_harness import ENV, Gcs
from sitl_harness import Sitl

from gcs.fleet.frames import RegionFrame
from gcs.records import read_jsonl
from vehicles.geodesy import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)  # the embedded default's [origin]
LISTEN = re.compile(r"listening on (?:udp ([\d.]+):(\d+))?")
FORWARDER = Path(__file__).with_name("mav_forwarder.py")
GCS_SYSID = 255


@dataclass
class TlogView:
    """The vehicles' reports and the GCS's commands in one tlog (wall times in seconds)."""

    positions: dict[int, list[tuple[float, float, float, float]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    boot: dict[int, list[tuple[float, int]]] = field(default_factory=lambda: defaultdict(list))
    armed: dict[int, list[tuple[float, bool]]] = field(default_factory=lambda: defaultdict(list))
    modes: dict[int, list[tuple[float, int]]] = field(default_factory=lambda: defaultdict(list))
    sent: list[tuple[float, object]] = field(default_factory=list)  # every frame from the GCS
    statustext: dict[int, list[str]] = field(default_factory=lambda: defaultdict(list))

    @classmethod
    def read(cls, path: Path) -> TlogView:
        from pymavlink import mavutil

        frame = RegionFrame(ORIGIN)
        out = cls()
        conn = mavutil.mavlink_connection(str(path), dialect="common")
        while (m := conn.recv_match()) is not None:
            t, kind, sysid = m._timestamp, m.get_type(), m.get_srcSystem()
            if sysid == GCS_SYSID:
                if m.get_srcComponent() == 190:
                    out.sent.append((t, m))
                continue
            if m.get_srcComponent() != 1:
                continue
            if kind == "GLOBAL_POSITION_INT" and (m.lat or m.lon) and (m.alt or m.relative_alt):
                e, n, u = frame.to_enu(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
                out.positions[sysid].append((t, e, n, u))
                out.boot[sysid].append((t, int(m.time_boot_ms)))
            elif kind == "HEARTBEAT" and m.autopilot == 3:
                out.armed[sysid].append((t, bool(m.base_mode & 128)))
                out.modes[sysid].append((t, int(m.custom_mode)))
            elif kind == "STATUSTEXT":
                out.statustext[sysid].append(str(m.text))
        return out

    def flew(self, sysid: int, above_m: float) -> bool:
        return any(u > above_m for _, _, _, u in self.positions[sysid])

    def armed_then_disarmed(self, sysid: int) -> bool:
        states = [a for _, a in self.armed[sysid]]
        return True in states and not states[-1]

    def speed(self, sysid: int) -> float:
        """The SITL's own speed: its time_boot_ms against the wall clock over the whole flight."""
        b = self.boot[sysid]
        (t0, b0), (t1, b1) = b[0], b[-1]
        return (b1 - b0) / 1000.0 / (t1 - t0)

    def min_separation(self, airborne_m: float = 0.5, dt: float = 0.1) -> float:
        """Smallest 3-D distance between two airborne vehicles, their tracks interpolated on a common clock."""
        tracks = {s: np.array(p) for s, p in self.positions.items() if len(p) > 1}
        if len(tracks) < 2:
            return math.inf
        t0 = max(p[0, 0] for p in tracks.values())
        t1 = min(p[-1, 0] for p in tracks.values())
        grid = np.arange(t0, t1, dt)
        at = np.stack(
            [
                np.stack([np.interp(grid, p[:, 0], p[:, k]) for k in (1, 2, 3)], axis=1)
                for p in tracks.values()
            ]
        )  # (vehicles, time, 3)
        d = np.linalg.norm(at[:, None] - at[None], axis=-1)  # (v, v, time)
        up = at[:, :, 2] > airborne_m
        both = up[:, None] & up[None]
        d[~both] = np.inf
        idx = np.arange(len(tracks))
        d[idx, idx] = np.inf
        return float(d.min())

    def non_finite_sent(self) -> list[str]:
        """Every command, setpoint or parameter the GCS sent with a NaN or infinite number in it."""
        bad = []
        for t, m in self.sent:
            kind = m.get_type()
            if kind == "COMMAND_LONG":
                values = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
            elif kind == "COMMAND_INT":
                values = [m.param1, m.param2, m.param3, m.param4, m.z]
            elif kind.startswith("SET_POSITION_TARGET"):
                values = [
                    getattr(m, f)
                    for f in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
                    if hasattr(m, f)
                ]
            elif kind in ("PARAM_SET", "FENCE_POINT", "MISSION_ITEM_INT"):
                values = [
                    getattr(m, f)
                    for f in ("param_value", "lat", "lng", "param1", "param2", "param3", "param4", "z")
                    if hasattr(m, f)
                ]
            else:
                continue
            if not all(math.isfinite(float(v)) for v in values):
                bad.append(f"{t:.3f} {kind} to sysid {m.target_system}: {values}")
        return bad


@dataclass
class SitlFlight:
    code: int
    log_dir: Path
    gcs: Gcs
    sitls: list[Sitl]

    @property
    def summary(self) -> dict:
        return json.loads((self.log_dir / "summary.json").read_text())

    def records(self, kind: str) -> list[dict]:
        return [r for r in read_jsonl(self.log_dir / "mission.jsonl") if r.get("kind") == kind]

    def tlog(self) -> TlogView:
        return TlogView.read(self.log_dir / "mission.tlog")

    def explain(self) -> str:
        dead = [s.crashed() for s in self.sitls if s.crashed()]
        return f"exit {self.code}\n{self.gcs.stdout[-2000:]}\n{self.gcs.stderr[-4000:]}\n" + "\n".join(dead)


@contextlib.contextmanager
def gcs_process(log_dir: Path, links: list[str], *args: str) -> Gcs:
    cmd = [
        sys.executable,
        "-m",
        "gcs.cli",
        "serve",
        *links,
        "--log-dir",
        str(log_dir),
        "--status",
        "off",
        *args,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    gcs = Gcs(proc, 0, log_dir)
    try:
        lines: list[str] = []
        m = read_until(proc, LISTEN, "gcs serve to say where it listens", lines)
        gcs.stdout += "".join(lines)
        gcs.port = int(m.group(2)) if m.group(2) else 0
        yield gcs
    finally:
        stop_process(proc, 30, signal.SIGINT)


def fly(log_dir: Path, sitls: list[Sitl], *args: str, via: str = "tcp", timeout: float = 600.0) -> SitlFlight:
    """One mission of ``gcs serve`` against ``sitls`` (``via`` "tcp" or "forwarder"), to its end."""
    if via == "tcp":
        links = [a for s in sitls for a in ("--tcp", f"127.0.0.1:{s.port}")]
        with gcs_process(log_dir, links, *args) as gcs:
            code = gcs.wait(timeout)
        return SitlFlight(code, log_dir, gcs, sitls)
    with gcs_process(log_dir, ["--udp", "127.0.0.1:0"], *args) as gcs:
        cmd = [
            sys.executable,
            str(FORWARDER),
            *(a for s in sitls for a in ("--tcp", f"127.0.0.1:{s.port}")),
            "--to",
            f"127.0.0.1:{gcs.port}",
        ]
        fwd = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
        try:
            read_until(fwd, "forwarding", "the forwarder to connect to every SITL", [], timeout=60)
            code = gcs.wait(timeout)
        finally:
            stop_process(fwd, 5)
    return SitlFlight(code, log_dir, gcs, sitls)


SEPARATION_M = 3.0  # the embedded default's [gcs] separation_m
STEPS = 8  # the embedded default's [mission] steps


def check_flight(flight: SitlFlight, steps: int = STEPS, legacy_fence: bool = False) -> None:
    """The sitl layer's bar for a whole flight (the camera flight, test_sitl_camera_e2e.py, is its flight of the
    embedded default over TCP): exit 0, the steps flown, nobody
    stalled or taken over, the fence verified on board, every vehicle armed, up and down and disarmed (its own
    reports), no SITL died, separation kept, the clock estimate within 10 % of the SITL's speed, no NaN sent."""
    assert flight.code == 0, flight.explain()
    for s in flight.sitls:
        assert s.alive, s.crashed()
        assert "Floating point exception" not in s.text()
    summary = flight.summary
    assert summary["steps"] == steps, summary
    assert summary["left_plan"] == {}, summary["left_plan"]
    assert not [r for r in flight.records("left") if "stalled" in r["reason"]]
    for onboard in summary["onboard"].values():
        assert onboard["fence"] == "verified", onboard
        assert onboard["fence_protocol"].startswith("legacy" if legacy_fence else "mission"), onboard
    view = flight.tlog()
    for s in flight.sitls:
        assert view.armed_then_disarmed(s.sysid), f"sysid {s.sysid}: {view.armed[s.sysid][-3:]}"
        assert view.flew(s.sysid, 10.0), f"sysid {s.sysid} never climbed above 10 m"
        speed = view.speed(s.sysid)
        assert abs(summary["vehicle_clock"]["scale"] - speed) <= 0.1 * speed, (
            summary["vehicle_clock"],
            speed,
        )
    assert view.min_separation() >= SEPARATION_M, view.min_separation()
    assert view.non_finite_sent() == []
