"""Bench: ``gcs serve`` flying 50 to 500 emulated vehicles, real processes on loopback, in real time.

What a field operator needs to know before trusting one Python process with a fleet, per fleet size:

* setpoints-out latency -- from the end of a step's observation window to the first setpoints of
  the new plan leaving the socket (tracker + planner + deconfliction + encode + send), and from the
  last detection taken into the step, p50 and p99 over the steps;
* messages per second the GCS received (decoded) and sent;
* CPU of each process (GCS and emulator, psutil, children included), in % of one core;
* dropped frames: the share of the vehicles' frames the GCS never saw (MAVLink sequence gaps),
  and beside it the kernel's receive drops of the GCS socket (``/proc/net/udp``) while measured;
* the emulator's real-time factor (simulated seconds per wall second; 1.0 = it keeps up).

A fleet above 254 is not flown: MAVLink names a vehicle by a one-byte system id, and the bench
says so instead of starting an emulator that would refuse (``sim_vehicles spawn --count 500``).

The field is real: the demo's 360 m x 360 m square under a 120 m ceiling, with a 120 deg camera and
a depth-3 tree (root at 104 m, 16 leaves of 90 m at 26 m).  It fits hundreds of vehicles with
``gcs.deconfliction = "cells"`` (a column each in the node's cell, 1.8 m apart for a 1.2 m
separation and 0.3 m arrival tolerance, six shared
transit layers 2.5 m apart; gcs/mission/deconflict.py).  The vehicles spawn as a block, 25 to a row, 3 m
apart.  Telemetry 5 Hz, detections 2 Hz, setpoints 5 Hz per vehicle; ``period`` steps (4 s).

    .venv/bin/python bench/bench_serve.py [--vehicles 50 100 200 250 500] [--steps 5] [--out results/bench_serve.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parent.parent
MAX_SYSIDS = 254
"""MAVLink's system id is one byte (1..255) and the GCS is 255: the largest fleet one network can name."""

CONFIG = """
[region]
length = 360.0
width = 360.0
[camera]
fov_deg = 120.0
[tree]
depth = 3
[targets]
count = {targets}
speed = 3.0
[sensor]
noise = 1.0
[mission]
mavs = {vehicles}
steps = {steps}
step_seconds = 4.0
[simulation]
seed = 3
[emulator]
world_hz = 20.0
telemetry_hz = 5.0
detection_hz = 2.0
spawn_x = 140.0
spawn_y = 140.0
spawn_spacing = 3.0
spawn_row = 25
max_speed_xy = 12.0
max_speed_up = 8.0
max_speed_down = 4.0
ceiling = 120.0
offboard_loss_timeout = 5.0
[gcs]
deconfliction = "cells"
separation_m = 1.2
vertical_spacing_m = 2.5
transit_layers = 6
step_policy = "period"
period_s = 4.0
settle_s = 0.5
step_timeout_s = 60.0
arrive_tolerance_m = 0.3
takeoff_altitude_m = 10.0
ceiling_m = 120.0
min_altitude_m = 5.0
link_timeout_s = 5.0
wait_timeout_s = 300.0
telemetry_hz = 5.0
setpoint_hz = 5.0
setpoint_expiry_s = 2.0
unread_streams = "{unread}"
[gcs.failsafe]
on_gcs_loss = "land"
gcs_loss_timeout_s = 30.0
on_offboard_loss = "hold"
offboard_loss_timeout_s = 5.0
on_fence_breach = "hold"
on_mismatch = "fix"
"""


class Cpu:
    """CPU seconds of a process and its children, read through psutil."""

    def __init__(self, pid: int) -> None:
        self.proc = psutil.Process(pid)
        self.last = 0.0

    def seconds(self) -> float:
        total = 0.0
        try:
            procs = [self.proc, *self.proc.children(recursive=True)]
        except psutil.NoSuchProcess:
            return self.last
        for p in procs:
            try:
                t = p.cpu_times()
            except psutil.NoSuchProcess:
                continue
            total += t.user + t.system
        self.last = total
        return total


def udp_drops(port: int) -> int | None:
    """The kernel's receive drops of the UDP socket bound to ``port`` (last column of /proc/net/udp)."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()
        if int(f[1].split(":")[1], 16) == port:
            return int(f[-1])
    return None


def _parse(line: str) -> dict | None:
    try:
        return json.loads(line)
    except json.JSONDecodeError:
        return None  # the line the GCS is writing right now


def records(path: Path, kind: str) -> list[dict]:
    """The ``kind`` records of a mission.jsonl (a partial last line is skipped)."""
    rows = [_parse(line) for line in path.read_text().splitlines()] if path.exists() else []
    return [r for r in rows if r is not None and r.get("kind") == kind]


def pct(a: np.ndarray, q: float) -> float | None:
    return 1e3 * float(np.percentile(a, q)) if a.size else None


def run(vehicles: int, steps: int, targets: int, profile: Path | None, unread: str = "leave") -> dict:
    """One fleet size: start both processes, measure from the first step to the last, land, collect."""
    work = Path(tempfile.mkdtemp(prefix=f"bench-serve-{vehicles}-"))
    cfg = work / "bench.toml"
    # one step more than measured: step k's latency is recorded as the move of step k + 1 begins
    cfg.write_text(CONFIG.format(vehicles=vehicles, steps=steps + 1, targets=targets, unread=unread))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    prof = ["-m", "cProfile", "-o", str(profile)] if profile else []
    gcs_cmd = [
        sys.executable,
        *prof,
        "-m",
        "gcs.cli",
        "serve",
        "--udp",
        "127.0.0.1:0",
        "--config",
        str(cfg),
        "--log-dir",
        str(work / "gcs"),
        "--status",
        "off",
    ]
    gcs = subprocess.Popen(
        gcs_cmd,
        stdout=subprocess.PIPE,
        stderr=open(work / "gcs.err", "w"),  # noqa: SIM115
        text=True,
        env=env,
    )
    port = int(re.search(r"listening on udp [\d.]+:(\d+)", gcs.stdout.readline()).group(1))
    # the rest of its stdout to a file, read as it comes: a full pipe would block the GCS at its last words
    drain = threading.Thread(
        target=shutil.copyfileobj,
        args=(gcs.stdout, open(work / "gcs.out", "w")),  # noqa: SIM115
        daemon=True,
    )
    drain.start()
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_vehicles.cli",
            "spawn",
            "--count",
            str(vehicles),
            "--config",
            str(cfg),
            "--speedup",
            "1",
            "--out",
            f"127.0.0.1:{port}",
            "--stats",
            str(work / "emu-stats.json"),
        ],
        stdout=open(work / "emu.out", "w"),  # noqa: SIM115 - closed with the process
        stderr=subprocess.STDOUT,
        env=env,
    )
    mission = work / "gcs" / "mission.jsonl"
    cpu = (Cpu(gcs.pid), Cpu(emu.pid))
    t_start = cpu0 = drops0 = None
    drops1 = None
    try:
        deadline = time.monotonic() + 600 + 60 * steps
        while time.monotonic() < deadline and gcs.poll() is None:
            if t_start is None and records(mission, "step"):
                t_start = time.monotonic()
                cpu0 = tuple(c.seconds() for c in cpu)
                drops0 = udp_drops(port)
            if len(records(mission, "latency")) >= steps:  # ``steps`` planning steps, their setpoints out
                break
            time.sleep(0.5)
        t_end = time.monotonic()
        cpu1 = tuple(c.seconds() for c in cpu)
        drops1 = udp_drops(port)
        gcs.send_signal(signal.SIGINT)  # steps done: land (the landing is not part of the measurement)
        gcs.wait(300)
    finally:
        if gcs.poll() is None:
            gcs.kill()
        emu.send_signal(signal.SIGINT)
        try:
            emu.wait(60)
        except subprocess.TimeoutExpired:
            emu.kill()
    if t_start is None:
        end = records(mission, "end")
        why = end[-1].get("reason", "")[:500] if end else "no end record"
        raise RuntimeError(f"{vehicles} vehicles: no step was flown ({why}); see {work}")
    wall = t_end - t_start
    summary = json.loads((work / "gcs" / "summary.json").read_text())
    lat = records(mission, "latency")[:steps]
    det = np.array([r["detection_to_setpoints_s"] for r in lat if r["detection_to_setpoints_s"] is not None])
    close = np.array([r["close_to_setpoints_s"] for r in lat])
    plan = np.array([r["plan_s"] for r in lat])
    steps_done = records(mission, "step")[:steps]
    waves = records(mission, "waves")
    link = summary["link"]
    total_wall = max((r["t"] for r in records(mission, "end")), default=wall) or wall
    emu_stats = (
        json.loads((work / "emu-stats.json").read_text()) if (work / "emu-stats.json").exists() else {}
    )
    t = [r["t"] for r in steps_done]
    vt = [r["vehicle_time"] for r in steps_done]
    rtf = (vt[-1] - vt[0]) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else None
    return {
        "vehicles": vehicles,
        "unread_streams": unread,
        "targets": targets,
        "steps": len(steps_done),
        "measured_wall_s": round(wall, 1),
        "window_end_to_setpoints_ms": {"p50": pct(close, 50), "p99": pct(close, 99)},
        "detection_to_setpoints_ms": {"p50": pct(det, 50), "p99": pct(det, 99)},
        "planner_step_ms": {"p50": pct(plan, 50), "p99": pct(plan, 99)},
        "waves_per_move": {
            "max": max((w["stages"] // 3 for w in waves), default=None),
            "unordered": sum(not w["ordered"] for w in waves),
        },
        "gcs_rx_msgs_per_s": link["rx_messages"] / total_wall,
        "gcs_tx_msgs_per_s": link["tx_messages"] / total_wall,
        "frame_loss_percent": frame_loss(summary),
        "dropped_bad": link["dropped_bad"] + link["dropped_hijack"],
        "udp_kernel_drops": None if drops0 is None or drops1 is None else drops1 - drops0,
        "cpu_gcs_percent": 100 * (cpu1[0] - cpu0[0]) / wall,
        "cpu_emulator_percent": 100 * (cpu1[1] - cpu0[1]) / wall,
        "emulator_rtf": rtf,
        "emulator_effective_speed": emu_stats.get("effective_speed"),
        "emulator_slowest_speed": emu_stats.get("slowest_speed"),
        "min_measured_separation_m": summary.get(
            "min_measured_separation_m", (summary.get("safety") or {}).get("min_measured_separation_m")
        ),
        "setpoints_expired": summary.get("setpoints_expired"),
        "lost": summary.get("lost"),
        "exit": gcs.returncode,
        "work_dir": str(work),
    }


def frame_loss(summary: dict) -> float | None:
    """Frames the GCS never saw, in %: the MAVLink sequence gaps of every vehicle's route (the link's
    own estimate, vehicles/mavlink/routes.py, over about its last 200 frames), averaged over the fleet."""
    loss = [r["loss"] for routes in summary.get("routes", {}).values() for r in routes]
    return 100 * float(np.mean(loss)) if loss else None


def ms(d: dict) -> str:
    return "-" if d["p50"] is None else f"{d['p50']:.1f} / {d['p99']:.1f} ms"


def table(rows: list[dict]) -> str:
    out = [
        (
            "| vehicles | unread streams | window end -> setpoints p50 / p99 "
            "| detection -> setpoints p50 / p99 | planner p50 / p99 "
            "| GCS rx / tx msg/s | frames lost (kernel drops) | CPU GCS | CPU emulator | emulator RTF | max waves |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rtf = "-" if r["emulator_rtf"] is None else f"{r['emulator_rtf']:.2f}"
        drop = "-" if r["frame_loss_percent"] is None else f"{r['frame_loss_percent']:.1f} %"
        out.append(
            f"| {r['vehicles']} | {r.get('unread_streams', 'leave')} | {ms(r['window_end_to_setpoints_ms'])} "
            f"| {ms(r['detection_to_setpoints_ms'])} "
            f"| {ms(r['planner_step_ms'])} | {r['gcs_rx_msgs_per_s']:.0f} / {r['gcs_tx_msgs_per_s']:.0f} "
            f"| {drop} ({r['udp_kernel_drops']}) | {r['cpu_gcs_percent']:.0f} % | "
            f"{r['cpu_emulator_percent']:.0f} % | {rtf} | {r['waves_per_move']['max']} |"
        )
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, nargs="+", default=[50, 100, 200, 250, 500])
    ap.add_argument("--targets", type=int, default=20)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--profile", type=Path, help="write the GCS's cProfile here (one fleet size)")
    ap.add_argument(
        "--unread-streams",
        nargs="+",
        choices=["leave", "off"],
        default=["leave"],
        help="gcs.unread_streams; both (leave off) fly each fleet size twice, one after the other",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_serve.json")
    args = ap.parse_args()
    rows, refused = [], []
    for n in args.vehicles:
        if n > MAX_SYSIDS:
            refused.append(n)
            continue
        for unread in args.unread_streams:
            r = run(n, args.steps, args.targets, args.profile, unread)
            rows.append(r)
            print(
                f"{n} vehicles: {json.dumps({k: v for k, v in r.items() if k != 'work_dir'})}",
                file=sys.stderr,
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2))
    print("live: gcs serve + sim_vehicles spawn --speedup 1, telemetry 5 Hz, detections 2 Hz, setpoints 5 Hz")
    print(table(rows))
    for n in refused:
        print(
            f"{n} vehicles: not flown -- one MAVLink network has system ids 1..255 (255 is the GCS), so one "
            f"GCS link and one emulator address at most {MAX_SYSIDS} vehicles"
        )
    print(f"(raw, with setpoints expired, lost and work dirs: {args.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
