"""Bench: ``gcs serve`` flying 50 emulated vehicles at 10 Hz telemetry, real processes on loopback.

Measures what a field operator needs to know before trusting one Python process with a fleet:

* tick latency -- from the last detection taken into a step to the setpoints of the new plan
  leaving the socket (and, separately, from the end of the observation window, i.e. the pure
  tracker + planner + deconfliction + encode + send cost), p50 and p99 over the steps;
* messages per second the GCS handled (received and decoded, sent);
* CPU of each process (GCS and emulator) while the plan is flown.

The field is the paper's 4 km x 4 km (depth 5, root at 2048 m) so that 50 vehicles fit the
deconfliction envelope (50 altitude layers 2 m apart under the 128 m leaves); the ceiling is raised
accordingly -- this is a load test, not a flight plan.  Steps use the ``period`` policy (plan every
2 s) so the load does not depend on how far the vehicles fly.  The emulator runs at --speedup 1:
real time, so 10 Hz telemetry is 10 Hz on the wall clock.

    .venv/bin/python bench/bench_serve.py [--vehicles 50] [--steps 20] [--out results/bench_serve.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")

CONFIG = """
[region]
length = 4096.0
width = 4096.0
[camera]
fov_deg = 90.0
[tree]
depth = 5
[targets]
count = {targets}
speed = 5.0
[sensor]
noise = 1.0
[mission]
mavs = {vehicles}
steps = {steps}
step_seconds = 2.0
[simulation]
seed = 3
[emulator]
world_hz = 20.0
telemetry_hz = 10.0
detection_hz = 2.0
spawn_spacing = 5.0
ceiling = 2500.0
[gcs]
step_policy = "period"
period_s = 2.0
settle_s = 0.5
step_timeout_s = 5.0
takeoff_altitude_m = 5.0
vertical_spacing_m = 2.0
separation_m = 1.5
spread_m = 20.0
ceiling_m = 2200.0
link_timeout_s = 3.0
wait_timeout_s = 90.0
telemetry_hz = 10.0
"""


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime


def records(path: Path, kind: str) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("kind") == kind:
            out.append(r)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=50)
    ap.add_argument("--targets", type=int, default=20)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_serve.json")
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench-serve-"))
    cfg = work / "bench.toml"
    cfg.write_text(CONFIG.format(vehicles=args.vehicles, steps=args.steps, targets=args.targets))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    gcs = subprocess.Popen([sys.executable, "-m", "gcs.cli", "serve", "--udp", "127.0.0.1:0", "--config", str(cfg),
                            "--log-dir", str(work / "gcs"), "--status", "off"],
                           stdout=subprocess.PIPE, stderr=open(work / "gcs.err", "w"), text=True, env=env)  # noqa: SIM115
    port = int(re.search(r"listening on udp [\d.]+:(\d+)", gcs.stdout.readline()).group(1))
    emu = subprocess.Popen([sys.executable, "-m", "sim_vehicles.cli", "spawn", "--count", str(args.vehicles),
                            "--config", str(cfg), "--speedup", "1", "--out", f"127.0.0.1:{port}",
                            "--stats", str(work / "emu-stats.json")],
                           stdout=open(work / "emu.out", "w"), stderr=subprocess.STDOUT, env=env)  # noqa: SIM115
    mission = work / "gcs" / "mission.jsonl"
    t_start = cpu0 = None
    try:
        deadline = time.monotonic() + 60 + 5 * args.steps
        while time.monotonic() < deadline and gcs.poll() is None:
            if t_start is None and records(mission, "step"):
                t_start = time.monotonic()
                cpu0 = (cpu_seconds(gcs.pid), cpu_seconds(emu.pid))
            if len(records(mission, "step")) >= args.steps:
                break
            time.sleep(0.2)
        t_end = time.monotonic()
        cpu1 = (cpu_seconds(gcs.pid), cpu_seconds(emu.pid))
        gcs.send_signal(signal.SIGINT)  # steps done: land (the landing is not part of the measurement)
        gcs.wait(120)
    finally:
        if gcs.poll() is None:
            gcs.kill()
        emu.send_signal(signal.SIGINT)
        emu.wait(30)
    if t_start is None:
        print(f"no step was flown; see {work}", file=sys.stderr)
        return 1
    wall = t_end - t_start
    summary = json.loads((work / "gcs" / "summary.json").read_text())
    lat = records(mission, "latency")
    det = np.array([r["detection_to_setpoints_s"] for r in lat if r["detection_to_setpoints_s"] is not None])
    close = np.array([r["close_to_setpoints_s"] for r in lat])
    plan = np.array([r["plan_s"] for r in lat])
    steps = records(mission, "step")
    elapsed = steps[-1]["t"] - steps[0]["t"] if len(steps) > 1 else wall
    link = summary["link"]
    total_wall = max(r["t"] for r in records(mission, "end")) if records(mission, "end") else wall
    result = {
        "vehicles": args.vehicles,
        "targets": args.targets,
        "telemetry_hz": 10,
        "steps": len(steps),
        "plan_wall_s": round(elapsed, 2),
        "latency_detection_to_setpoints_ms": {"p50": 1e3 * float(np.percentile(det, 50)),
                                              "p99": 1e3 * float(np.percentile(det, 99))} if det.size else None,
        "latency_window_end_to_setpoints_ms": {"p50": 1e3 * float(np.percentile(close, 50)),
                                               "p99": 1e3 * float(np.percentile(close, 99))},
        "planner_step_ms": {"p50": 1e3 * float(np.percentile(plan, 50)), "p99": 1e3 * float(np.percentile(plan, 99))},
        "gcs_rx_msgs_per_s": link["rx_messages"] / total_wall,
        "gcs_tx_msgs_per_s": link["tx_messages"] / total_wall,
        "gcs_dropped": link["dropped_bad"] + link["dropped_hijack"],
        "cpu_gcs_percent": 100 * (cpu1[0] - cpu0[0]) / wall,
        "cpu_emulator_percent": 100 * (cpu1[1] - cpu0[1]) / wall,
        "setpoints_expired": summary.get("setpoints_expired"),
        "lost": summary.get("lost"),
        "work_dir": str(work),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    d, c, p = result["latency_detection_to_setpoints_ms"], result["latency_window_end_to_setpoints_ms"], result["planner_step_ms"]
    print("| vehicles | telemetry | steps | detection -> setpoints p50 / p99 | window end -> setpoints p50 / p99 "
          "| planner p50 / p99 | GCS rx msg/s | GCS tx msg/s | CPU GCS | CPU emulator |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    dtxt = f"{d['p50']:.0f} / {d['p99']:.0f} ms" if d else "-"
    print(f"| {args.vehicles} | 10 Hz | {len(steps)} | {dtxt} | {c['p50']:.1f} / {c['p99']:.1f} ms | "
          f"{p['p50']:.1f} / {p['p99']:.1f} ms | {result['gcs_rx_msgs_per_s']:.0f} | {result['gcs_tx_msgs_per_s']:.0f} | "
          f"{result['cpu_gcs_percent']:.0f} % | {result['cpu_emulator_percent']:.0f} % |")
    print(f"(setpoints expired: {result['setpoints_expired']}, lost: {result['lost']}; raw: {args.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
