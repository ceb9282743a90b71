"""``gcs demo``: an emulated fleet and the ground station together on loopback, one command.

Starts ``sim_vehicles spawn`` as a separate process (the GCS never imports the emulator), pointed
at the port the GCS actually bound, flies the mission of ``config/demo.toml`` with ``gcs serve``'s
code, stops the fleet, and prints the summary: the exit status, the believed g, g from the
emulator's ground truth (``gcs evaluate``) and, for comparison, ``gcs simulate``'s g for the same
config and seed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from gcs.evaluate import evaluate, format_result, read_truth
from gcs.mission.flight import Outcome
from gcs.records import read_jsonl
from gcs.serve import format_outcome, load_serve_config, serve, setup_logging
from gcs.serve_args import add_serve_arguments
from vehicles.core.config import LIVE_DEFAULT_CONFIG, ConfigError

DEMO_CONFIG = LIVE_DEFAULT_CONFIG  # = config/demo.toml, shipped inside the package
DEMO_SPEEDUP = 2.0  # the default mission (~80 simulated seconds) in about 40 s of wall time


def add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="fly config/demo.toml with an emulated fleet on loopback and report g")
    add_serve_arguments(p)
    p.set_defaults(config=str(DEMO_CONFIG), udp="127.0.0.1:0")
    p.add_argument("--speedup", type=float, help=f"emulator speedup (default {DEMO_SPEEDUP:g})")
    p.add_argument("--no-simulate", action="store_true", help="skip the offline comparison")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.set_defaults(handler=cmd_demo)


def emulator_command() -> list[str]:
    here = Path(sys.executable).parent / "sim_vehicles"
    exe = str(here) if here.exists() else shutil.which("sim_vehicles")
    if exe is None:
        raise ConfigError("sim_vehicles: the emulator's command is not installed (make .venv/.installed)")
    return [exe]


def cmd_demo(args: argparse.Namespace) -> int:
    cfg = load_serve_config(args)
    log_dir = Path(args.log_dir) if args.log_dir else Path("logs") / time.strftime("demo-%Y%m%d-%H%M%S")
    log_dir.mkdir(parents=True, exist_ok=True)
    setup_logging(log_dir)
    speedup = args.speedup if args.speedup is not None else DEMO_SPEEDUP
    status = args.status == "on" or (args.status == "auto" and sys.stderr.isatty())
    outcome, emu_rc = asyncio.run(_demo(cfg, args.config, speedup, log_dir, status))
    report: dict = {
        "code": outcome.code,
        "reason": outcome.reason,
        "summary": outcome.summary,
        "emulator_exit": emu_rc,
        "log_dir": str(log_dir),
    }
    truth = log_dir / "truth.jsonl"
    if truth.exists():
        steps = [
            r["vehicle_time"]
            for r in read_jsonl(log_dir / "mission.jsonl")
            if r.get("kind") == "step" and r.get("vehicle_time") is not None
        ]
        report["ground_truth"] = evaluate(read_truth(truth), cfg, steps or None)
    if not args.no_simulate:
        report["simulate"] = offline_g(cfg)
    if args.json:
        json.dump(report, sys.stdout, default=str)
        sys.stdout.write("\n")
    else:
        print(format_outcome(outcome))
        if "ground_truth" in report:
            print(format_result(report["ground_truth"]))
        if "simulate" in report:
            print(f"  gcs simulate, same config and seed: g = {report['simulate']['g']:.4f}")
        print(f"  records in {log_dir}/ (mission.tlog, mission.jsonl, truth.jsonl, gcs.log)")
    return outcome.code


def offline_g(cfg) -> dict:
    """``gcs simulate`` for this config: the same seed's run 0, the same number of steps."""
    from gcs.model.spec import MissionSpec
    from gcs.montecarlo import Summary, run_many

    spec = MissionSpec.from_config(cfg)
    return Summary(spec, run_many(spec, 1)).as_dict()


async def _demo(
    cfg, config_path: str, speedup: float, log_dir: Path, status: bool
) -> tuple[Outcome, int | None]:
    loop = asyncio.get_running_loop()
    ready: asyncio.Future = loop.create_future()
    gcs_task = asyncio.create_task(serve(cfg, "127.0.0.1", 0, log_dir, status=status, ready=ready))
    done, _ = await asyncio.wait({ready, gcs_task}, return_when=asyncio.FIRST_COMPLETED)
    if gcs_task in done:
        return gcs_task.result(), None
    host, port = ready.result()
    cmd = emulator_command() + [
        "spawn",
        "--count",
        str(cfg.mission.mavs),
        "--config",
        config_path,
        "--speedup",
        str(speedup),
        "--seed",
        str(cfg.simulation.seed),
        "--truth-log",
        str(log_dir / "truth.jsonl"),
        "--out",
        f"{host}:{port}",
    ]
    if cfg.gcs.adapter == "mavsdk" or cfg.gcs.adapters:
        url = cfg.gcs.mavsdk_url
        if url.startswith("udpin://"):
            cmd += ["--out", url.removeprefix("udpin://")]
    emu = _start(cmd, log_dir / "emulator.log")
    try:
        outcome = await gcs_task
    finally:
        rc = _stop(emu)
    return outcome, rc


def _start(cmd: list[str], log_path: Path) -> subprocess.Popen:
    """The fleet in its own session, so a terminal's Ctrl-C reaches the GCS only (which lands first)."""
    with open(log_path, "w") as out:
        return subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True
        )


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(timeout)
    return proc.returncode
