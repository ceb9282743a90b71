"""The README's first two commands, exactly as a new user types them, from a directory outside the checkout.

    gcs serve --udp PORT                                   (terminal 1)
    sim_vehicles spawn --count 3 --out 127.0.0.1:PORT      (terminal 2)

No --config, no --speedup, no --steps: both use the embedded live default (the demo field) and fly
its mission in real time; the GCS waits for the vehicles, flies, lands everyone and exits 0.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
MISSION_DEADLINE_S = 600.0  # wall: the mission is ~80 s of simulated time; under load time dilates


def console_script(name: str) -> str:
    path = BIN / name
    assert path.exists(), (
        f"the {name!r} console script is not installed beside {sys.executable} (make .venv/.installed)"
    )
    return str(path)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_until(proc: subprocess.Popen, needle: str, deadline_s: float, what: str) -> list[str]:
    lines: list[str] = []
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError(
        f"{what}: no line with {needle!r} within {deadline_s:.0f} s; got {''.join(lines)[-2000:]}"
    )


def test_the_two_headline_commands_fly_a_mission_and_exit_0(tmp_path):
    assert not tmp_path.resolve().is_relative_to(ROOT), "must run outside the checkout"
    port = free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    serve = subprocess.Popen(
        [console_script("gcs"), "serve", "--udp", str(port)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fleet = None
    try:
        read_until(serve, f"listening on udp 127.0.0.1:{port}", 60, "gcs serve")
        # the serve waits for the vehicles: they come from a second terminal, a little later
        fleet = subprocess.Popen(
            [console_script("sim_vehicles"), "spawn", "--count", "3", "--out", f"127.0.0.1:{port}"],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        read_until(fleet, "ready: 3 vehicle(s)", 60, "sim_vehicles spawn")
        try:
            out, err = serve.communicate(timeout=MISSION_DEADLINE_S)
        except subprocess.TimeoutExpired:
            serve.kill()
            out, err = serve.communicate()
            raise AssertionError(
                f"gcs serve did not end its mission within {MISSION_DEADLINE_S:.0f} s: {err[-3000:]}"
            )
        assert serve.returncode == 0, f"gcs serve exited {serve.returncode}:\n{out}\n{err[-3000:]}"
        assert "exit 0: 8 steps done: all vehicles down and disarmed" in out, out
    finally:
        if serve.poll() is None:
            serve.kill()
            serve.wait()
        if fleet is not None and fleet.poll() is None:
            fleet.send_signal(signal.SIGINT)
    _f_out, f_err = fleet.communicate(timeout=60)
    assert fleet.returncode == 0, f_err[-3000:]
    assert "Traceback" not in f_err

    (log_dir,) = list((tmp_path / "logs").iterdir())  # default --log-dir, under the current directory
    summary = json.loads((log_dir / "summary.json").read_text())
    assert summary["code"] == 0 and summary["lost"] == [] and summary["setpoints_expired"] == 0
    assert sorted(summary["vehicles"]) == [1, 2, 3]
    records = [json.loads(x) for x in (log_dir / "mission.jsonl").read_text().splitlines() if x.strip()]
    start = next(r for r in records if r["kind"] == "start")
    assert start["config"]["region"] == {"length": 360.0, "width": 360.0}, "the embedded demo field"
    steps = [r for r in records if r["kind"] == "step"]
    assert steps, "the mission log has its steps"
    # about a minute: the last observation within two simulated minutes of the vehicles' boot
    assert steps[-1]["vehicle_time"] < 120, steps[-1]["vehicle_time"]
