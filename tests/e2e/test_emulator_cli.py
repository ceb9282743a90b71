"""``sim_vehicles spawn`` refuses bad arguments and configs up front, and stops cleanly on SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess

import pytest

from sim_vehicles.config import load_emulator_config
from sim_vehicles.fleet import EmulatedFleet, FleetSpec
from sim_vehicles.testing import MavClient, fleet_command, spawn_fleet, write_config
from vehicles.core.config import CONFIG_DIR

pytestmark = pytest.mark.e2e


def spawn(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [*fleet_command(), "spawn", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--out", "localhost"], "--out = 'localhost': expected HOST:PORT"),
        (["--out", "127.0.0.1:99999"], "outside 1..65535"),
        (["--count", "0"], "--count = 0"),
        (["--count", "10", "--sysid-start", "250"], "1..255"),
        (["--targets", "300"], "targets.count = 300"),
        (["--speedup", "-2"], "--speedup = -2.0"),
        (["--targets", "0"], "--targets: targets.count = 0"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(args, needle):
    out = spawn("--count", "1", *args) if "--count" not in args else spawn(*args)
    assert out.returncode == 2
    assert needle in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.stderr and out.stdout == ""


def test_bad_emulator_config_names_the_field(tmp_path):
    cfg = write_config(tmp_path, "[emulator]\nworld_hz = 0.5\nmax_sped_xy = 3.0\n[origin]\nlat = 100.0\n")
    out = spawn("--count", "1", "--config", str(cfg))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    for needle in (
        "emulator.world_hz = 0.5",
        "emulator.max_sped_xy = 3.0: unknown key",
        "origin.lat = 100.0",
    ):
        assert needle in out.stderr


def test_spawn_outside_the_fence_is_refused(tmp_path):
    cfg = write_config(tmp_path, "[emulator]\nspawn_x = 9000.0\n")
    out = spawn("--count", "1", "--config", str(cfg))
    assert out.returncode == 2 and "outside the fence" in out.stderr


def hammer(proc: subprocess.Popen, first: signal.Signals, then: signal.Signals, timeout: float = 60.0) -> int:
    """``first``, then ``then`` every 5 ms until the process exits (an operator's repeated Ctrl-C, a
    supervisor's SIGTERM after our SIGINT): the exit status."""
    import time

    proc.send_signal(first)
    deadline = time.monotonic() + timeout
    while proc.poll() is None:
        assert time.monotonic() < deadline, f"still running {timeout:.0f} s after {first.name}"
        try:
            proc.send_signal(then)
        except ProcessLookupError:
            break
        try:
            proc.wait(0.005)  # the pace of the repeated signals, and the wait for the exit
        except subprocess.TimeoutExpired:
            pass
    return proc.wait()


def test_signals_repeated_while_stopping_still_end_in_a_clean_exit(tmp_path):
    """A clean stop must survive more stop signals while it closes down: the loop's handlers go with the
    loop, and Python's default SIGINT handler used to turn the last moments into a KeyboardInterrupt (exit
    -2, seen once under load as SIGTERM then the test's SIGINT)."""
    client = MavClient()
    truth = tmp_path / "truth.jsonl"
    with spawn_fleet(
        "--out", client.out, "--speedup", "20", "--truth-log", str(truth), tmp=tmp_path, count=2
    ) as proc:
        client.wait_heartbeats({1, 2})
        code = hammer(proc.proc, signal.SIGTERM, signal.SIGINT)
        err = proc.proc.stderr.read() if proc.proc.stderr else ""
    client.close()
    assert code == 0, err[-2000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert json.loads(truth.read_text().splitlines()[-1])["tick"] > 0  # the truth log was closed whole


def test_sigterm_stops_cleanly_and_truth_log_is_complete(tmp_path):
    client = MavClient()
    truth = tmp_path / "truth.jsonl"
    args = ("--out", client.out, "--speedup", "20", "--truth-log", str(truth), "--targets", "3")
    with spawn_fleet(*args, tmp=tmp_path, count=2) as proc:
        client.wait_heartbeats({1, 2})
        # some world ticks logged: five simulated seconds (0.25 s of wall time at x20 when the machine keeps up)
        client.wait("GLOBAL_POSITION_INT", 1, pred=lambda m: m.time_boot_ms > 5000)
        proc.proc.send_signal(signal.SIGTERM)
        assert proc.stop() == 0
    client.close()
    assert "Traceback" not in proc.stderr and "stats" in proc.stderr
    lines = [json.loads(x) for x in truth.read_text().splitlines()]
    header = lines[0]["header"]
    assert header["sysids"] == [1, 2] and header["targets"] == 3 and header["speedup"] == 20.0
    ticks = [row["tick"] for row in lines[1:]]
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) >= 100  # 0.5 s x 20 x 20 Hz
    row = lines[-1]
    assert len(row["targets"]) == 3 and [v["sysid"] for v in row["vehicles"]] == [1, 2]
    assert row["t"] == pytest.approx(row["tick"] / 20.0)
    assert proc.stats()["ticks"] == ticks[-1]


def test_seed_names_the_target_tracks():
    cfg = load_emulator_config(CONFIG_DIR / "paper.toml", overrides={"targets.count": 6})
    a, b, c = (EmulatedFleet(cfg, FleetSpec(count=2), seed) for seed in (5, 5, 6))
    assert (a.world.states == b.world.states).all() and not (a.world.states == c.world.states).all()
    for _ in range(10):
        for f in (a, b):
            f.world.step(f.dt)
    assert (a.world.states == b.world.states).all()
    assert a.world.states[:, [0, 2]].min() >= 0 and a.world.states[:, 0].max() <= cfg.region.length
    homes = [v.ap.home.tolist() for v in a.vehicles]
    assert homes == [[2048.0, 2048.0, 0.0], [2053.0, 2048.0, 0.0]]  # a row from the centre, 5 m apart
