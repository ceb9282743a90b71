"""The open-world knobs refuse bad values before anything flies: exit 2, the key or flag named, no traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e

DEMO = CONFIG_DIR / "demo.toml"


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=60, check=False
    )


def _refused(out: subprocess.CompletedProcess, *needles: str) -> None:
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr


def test_vehicle_clock_and_flavour_are_checked(tmp_path):
    serve = ("gcs.cli", "serve", "--status", "off", "--config", str(DEMO), "--log-dir", str(tmp_path))
    _refused(_run(*serve, "--vehicle-clock", "0"), "--vehicle-clock")
    _refused(_run(*serve, "--vehicle-clock", "500"), "--vehicle-clock")
    _refused(_run(*serve, "--flavour", "betaflight"), "--flavour")
    _refused(_run(*serve, "--forward", "tcp:127.0.0.1:5760"), "--forward", "udp:HOST:PORT")
    cfg = tmp_path / "c.toml"
    cfg.write_text(DEMO.read_text().replace("[gcs]\n", '[gcs]\nflavours = { "x1" = "px4" }\n'))
    _refused(
        _run("gcs.cli", "serve", "--status", "off", "--config", str(cfg), "--log-dir", str(tmp_path)),
        "flavours",
        "x1",
    )


def test_emulator_autopilot_is_checked():
    _refused(
        _run("sim_vehicles.cli", "spawn", "--config", str(DEMO), "--autopilot", "betaflight"), "--autopilot"
    )
