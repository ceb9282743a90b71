"""Real processes on loopback for the end-to-end tests: ``gcs serve`` and ``sim_vehicles spawn``.

Both are started as the user would (``python -m gcs.cli serve`` / ``python -m sim_vehicles.cli spawn``),
the GCS on a port it binds itself (``--udp 127.0.0.1:0``, announced on its stdout), the fleet
pointed at that port.  Every wait is bounded; every process is stopped by the context managers.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from procs import read_until, stop_process
from waiting import wait_until

from vehicles.core.config import LIVE_DEFAULT_CONFIG

# The demo field with the timers that must not fire in these tests sized for a busy machine at --speedup 10.
# The emulator's time dilates when *it* stalls, but when only the GCS is descheduled the vehicles keep
# counting: PX4's COM_OF_LOSS_T of 3 s would be 0.3 s of wall time, COM_DL_LOSS_T 30 s would be 3 s, and the
# GCS's own setpoint expiry of 1 vehicle second 0.1 s.  The failsafes themselves are tested on their own
# (test_emulator_failsafes.py, test_serve_setpoints.py); here they are set far out of the way.
TEST_TIMERS = {
    "offboard_loss_timeout": "30.0",  # 3 s of wall time at x10
    "datalink_loss_timeout": "300",  # 30 s of wall time at x10
    "setpoint_expiry_s": "10.0",  # 1 s of wall time at x10
    # ... and the failsafe policy the GCS checks (and fixes) before take-off must say the same, or it would set
    # the vehicles' timers back to the demo's ([gcs.failsafe], gcs/onboard/limits.py)
    "offboard_loss_timeout_s": "30.0",
    "gcs_loss_timeout_s": "300.0",
    "telemetry_hz": "5.0",  # [emulator]: see TEST_GCS_SETTINGS
}


# ... and less telemetry than a ground station in the field would ask for, at no cost to what is tested: the
# streams the mission never reads (ATTITUDE, VFR_HUD, SYSTEM_TIME, POSITION_TARGET_*) stopped, as
# `unread_streams = "off"` asks every vehicle before take-off, and positions at 5 Hz instead of 10 (the
# emulator's own rate too: the GCS asks for its rate, the emulator starts at its own).  At --speedup 10 these
# streams were most of what the GCS decoded and the emulator encoded, and most of each flight's CPU on the
# two shared cores of a test run.  (The emulator's stream rates have tests of their own.)
TEST_GCS_SETTINGS = {"unread_streams": '"off"', "telemetry_hz": "5.0"}


def _test_config() -> Path:
    text = LIVE_DEFAULT_CONFIG.read_text()
    for key, value in TEST_TIMERS.items():
        text, n = re.subn(
            rf"^{key} = .*$",
            f"{key} = {value}  # tests: see serve_harness.TEST_TIMERS",
            text,
            flags=re.MULTILINE,
        )
        assert n == 1, (
            f"{key} is no longer set once in {LIVE_DEFAULT_CONFIG}: update serve_harness.TEST_TIMERS"
        )
    head, found, rest = text.partition("\n[gcs]\n")
    assert found, f"{LIVE_DEFAULT_CONFIG} has no [gcs] section: update serve_harness"
    section = rest.split("\n[", 1)[0]
    for key, value in TEST_GCS_SETTINGS.items():
        assert not re.search(rf"^{key} = ", section, flags=re.MULTILINE), (
            f"[gcs] {key} is now set in {LIVE_DEFAULT_CONFIG}: update serve_harness.TEST_GCS_SETTINGS"
        )
        rest = f"{key} = {value}  # tests: see serve_harness\n" + rest
    text = head + found + rest
    directory = tempfile.mkdtemp(prefix="gcs-tests-")
    atexit.register(shutil.rmtree, directory, True)
    path = Path(directory) / "demo-tests.toml"
    path.write_text(text)
    return path


DEMO = _test_config()
LISTEN = re.compile(r"listening on udp ([\d.]+):(\d+)")
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


class RecordTail:
    """A JSON-lines log read as it grows: each call parses only the complete lines added since the last one.

    (The waits poll a mission's log every few tens of milliseconds; parsing it whole each time cost the test
    process more CPU than the flight it watched.)  A file that shrank was replaced: it is read again."""

    def __init__(self) -> None:
        self.records: list[dict] = []
        self._offset = 0

    def read(self, path: Path) -> list[dict]:
        if not path.exists():
            return []
        with open(path, "rb") as fh:
            if fh.seek(0, os.SEEK_END) < self._offset:
                self.records, self._offset = [], 0
            fh.seek(self._offset)
            chunk = fh.read()
        complete = chunk.rfind(b"\n") + 1  # a line being written is not a record yet
        for line in chunk[:complete].splitlines():
            with contextlib.suppress(json.JSONDecodeError, UnicodeDecodeError):
                if line.strip():
                    self.records.append(json.loads(line))
        self._offset += complete
        return self.records


class TruthTail:
    """The emulator's truth log read as it grows (its ticks so far), for the waits that watch the world."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._log = RecordTail()
        self._ticks: list[dict] = []
        self._seen = 0

    def ticks(self) -> list[dict]:
        recs = self._log.read(self.path)
        self._ticks += [r for r in recs[self._seen :] if "tick" in r]
        self._seen = len(recs)
        return self._ticks

    def all_down(self) -> bool:
        """Every vehicle on the ground and disarmed in the latest tick."""
        ticks = self.ticks()
        return bool(ticks) and all(not v["armed"] and v["pos"][2] < 0.6 for v in ticks[-1]["vehicles"])


@dataclass
class Gcs:
    proc: subprocess.Popen
    port: int
    log_dir: Path
    stdout: str = ""
    stderr: str = ""
    _log: RecordTail = field(default_factory=lambda: RecordTail(), repr=False)

    def wait(self, timeout: float) -> int:
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
            raise AssertionError(f"gcs serve did not finish in {timeout} s; stderr:\n{err[-3000:]}") from None
        self.stdout += out
        self.stderr += err
        return self.proc.returncode

    def records(self, kind: str | None = None) -> list[dict]:
        """The mission log's records (of ``kind``) so far; a line being written is not one yet."""
        recs = self._log.read(self.log_dir / "mission.jsonl")
        return [r for r in recs if kind is None or r.get("kind") == kind]

    def wait_for_record(self, kind: str, count: int = 1, timeout: float = 180.0) -> list[dict]:
        def enough() -> list[dict] | None:
            recs = self.records(kind)
            if len(recs) >= count:
                return recs
            if self.proc.poll() is not None:
                raise AssertionError(f"gcs exited ({self.proc.returncode}) before {count} {kind!r} record(s)")
            return None

        return wait_until(enough, f"{count} {kind!r} record(s) in the GCS's log", timeout, poll=0.05)


@contextlib.contextmanager
def gcs_serve(log_dir: Path, *args: str, config: Path = DEMO) -> Iterator[Gcs]:
    cmd = [
        sys.executable,
        "-m",
        "gcs.cli",
        "serve",
        "--udp",
        "127.0.0.1:0",
        "--config",
        str(config),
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
        try:
            gcs.port = int(read_until(proc, LISTEN, "gcs serve to say where it listens", lines).group(2))
        except AssertionError:
            proc.kill()
            raise AssertionError(f"gcs serve did not start: {proc.stderr.read()[-2000:]}") from None
        finally:
            gcs.stdout += "".join(lines)
        yield gcs
    finally:
        stop_process(proc, 30, signal.SIGINT)


@dataclass
class FleetProc:
    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)

    def stop(self) -> int:
        stop_process(self.proc, 15, signal.SIGINT)
        return self.proc.returncode

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


@contextlib.contextmanager
def fleet(*args: str, config: Path = DEMO) -> Iterator[FleetProc]:
    cmd = [sys.executable, "-m", "sim_vehicles.cli", "spawn", "--config", str(config), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    f = FleetProc(proc)
    try:
        read_until(proc, "ready:", "sim_vehicles to say it is ready", f.lines)
        yield f
    finally:
        f.stop()


def read_truth(path: Path) -> tuple[dict, list[dict]]:
    lines = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return lines[0]["header"], [r for r in lines[1:] if "tick" in r]


def min_separation(ticks: list[dict]) -> float:
    """Smallest 3-D distance between two airborne vehicles over the whole truth log."""
    import numpy as np

    best = float("inf")
    for r in ticks:
        pts = np.array([v["pos"] for v in r["vehicles"] if v["pos"][2] > 0.5])
        if len(pts) > 1:
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
            d[np.diag_indices(len(pts))] = np.inf
            best = min(best, float(d.min()))
    return best


def run_json(*args: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
        check=True,
    )
    return json.loads(out.stdout)
