"""``gcs serve`` refuses bad input before anything runs: exit 2, one line, no traceback."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e

DEMO = CONFIG_DIR / "demo.toml"
PAPER = CONFIG_DIR / "paper.toml"


def _serve(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", "serve", "--status", "off", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _one_line_exit_2(out: subprocess.CompletedProcess, *needles: str) -> None:
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    for n in needles:
        assert n in out.stderr


def test_envelope_violation_is_refused(tmp_path):
    # The paper's 4 km field puts the root at 2048 m: far above the 120 m ceiling.
    out = _serve("--config", str(PAPER), "--log-dir", str(tmp_path))
    _one_line_exit_2(out, "gcs.ceiling_m", "2048")


def test_bad_udp_and_bad_values_name_the_flag(tmp_path):
    _one_line_exit_2(
        _serve("--config", str(DEMO), "--udp", "127.0.0.1:x", "--log-dir", str(tmp_path)), "--udp"
    )
    _one_line_exit_2(_serve("--config", str(DEMO), "--udp", "70000", "--log-dir", str(tmp_path)), "--udp")
    _one_line_exit_2(
        _serve("--config", str(DEMO), "--vehicles", "0", "--log-dir", str(tmp_path)), "--vehicles"
    )


def test_unknown_planner_is_refused(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(DEMO.read_text().replace('name = "paper"', 'name = "nope"'))
    _one_line_exit_2(_serve("--config", str(cfg), "--log-dir", str(tmp_path / "l")), "planner.name", "nope")


def test_a_planner_that_cannot_plan_for_the_fleet_is_refused_before_take_off(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(DEMO.read_text().replace('name = "paper"', 'name = "optimal"'))
    out = _serve("--config", str(cfg), "--vehicles", "5", "--log-dir", str(tmp_path / "l"))
    _one_line_exit_2(out, "mission.mavs = 5", "at most 4", "--vehicles")


def test_port_in_use_is_refused(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = _serve("--config", str(DEMO), "--udp", f"127.0.0.1:{port}", "--log-dir", str(tmp_path))
    _one_line_exit_2(out, "cannot listen")


def test_no_vehicles_ends_with_a_reason_and_exit_4(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(DEMO.read_text().replace("[gcs]\n", "[gcs]\nwait_timeout_s = 1.0\n"))
    out = _serve("--config", str(cfg), "--udp", "127.0.0.1:0", "--log-dir", str(tmp_path / "logs"))
    assert out.returncode == 4
    assert "only 0 of 3 vehicles ready" in out.stdout and "Traceback" not in out.stderr
    assert "no vehicle heard" in out.stdout and "[gcs] wait_timeout_s" in out.stdout, out.stdout
    assert (tmp_path / "logs" / "mission.jsonl").exists() and (tmp_path / "logs" / "summary.json").exists()


def test_ctrl_c_held_down_while_waiting_ends_like_one_ctrl_c(tmp_path):
    """An operator's repeated Ctrl-C (here every 5 ms until it exits) ends ``gcs serve`` exactly as one does:
    exit 4 (no vehicles), its summary written, no traceback -- not killed by SIGINT (-2) nor "interrupted"
    (130) because a signal landed after the loop's own handlers were gone (seen before the fix: -2 or 130,
    three times in three)."""
    import json
    import signal

    from test_emulator_cli import hammer

    serve = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "serve",
            "--status",
            "off",
            "--config",
            str(DEMO),
            "--udp",
            "127.0.0.1:0",
            "--log-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "listening on udp" in serve.stdout.readline()
        code = hammer(serve, signal.SIGINT, signal.SIGINT)
    finally:
        if serve.poll() is None:
            serve.kill()
    err = serve.stderr.read()
    assert code == 4, err[-2000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "interrupted" not in err
    assert json.loads((tmp_path / "summary.json").read_text())["code"] == 4
