"""``kill -9`` of a running ``gcs serve``: the records lose at most the last second and stay readable.

Real processes (``gcs serve`` + ``sim_vehicles spawn --speedup 10``).  While the mission flies, the
test reads ``mission.jsonl`` as it grows and notes when each record first appears on disk; at a
random step it sends SIGKILL (no handler, no flush, no close).  Then: the tlog's last frame is less
than a second older than the kill, every record reached the disk within a second of being written,
and ``gcs replay`` and ``gcs evaluate`` read what is left.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil
from serve_harness import ENV, fleet, gcs_serve
from waiting import wait_until

from gcs.records import tlog_complete_prefix

pytestmark = pytest.mark.e2e

LOSS_BOUND_S = 1.0  # the promise: at most the last second is lost


def test_kill_9_mid_mission_loses_at_most_the_last_second_and_leaves_readable_records(tmp_path):
    seed = random.randrange(1 << 30)
    kill_at_step = random.Random(seed).randint(2, 4)
    seen_at: dict[str, float] = {}  # raw line -> when the test first saw it on disk
    mission = tmp_path / "mission.jsonl"

    polls: list[float] = []

    def poll() -> None:
        now = time.time()
        polls.append(now)
        if mission.exists():
            for line in mission.read_text().splitlines(keepends=True):
                if line.endswith("\n"):
                    seen_at.setdefault(line, now)

    with gcs_serve(tmp_path, "--steps", "100") as gcs:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{gcs.port}",
            "--truth-log",
            str(tmp_path / "truth.jsonl"),
        ):

            def step_on_disk() -> bool:
                if sum('"kind": "step"' in x for x in seen_at) >= kill_at_step:
                    return True
                assert gcs.proc.poll() is None, gcs.proc.stderr.read()[-2000:]
                poll()
                return False

            wait_until(step_on_disk, f"step {kill_at_step} on disk (seed {seed})", 120)
            killed = time.time()
            gcs.proc.send_signal(signal.SIGKILL)
            gcs.proc.wait(10)
            poll()
    assert gcs.proc.returncode == -signal.SIGKILL

    # tlog: readable to its end by pymavlink, a torn frame at most, the last frame < 1 s before the kill
    data = (tmp_path / "mission.tlog").read_bytes()
    assert len(data) - tlog_complete_prefix(data) < 8 + 280
    conn = mavutil.mavlink_connection(str(tmp_path / "mission.tlog"))
    last = None
    frames = 0
    while (m := conn.recv_match()) is not None:
        last, frames = m._timestamp, frames + 1
    assert frames > 1000 and killed - last < LOSS_BOUND_S, (killed - last, seed)

    # mission log: every whole line is a record, each reached the disk within a second of being written
    lines = mission.read_text().splitlines(keepends=True)
    whole = [x for x in lines if x.endswith("\n")]
    assert len(lines) - len(whole) <= 1  # at most a torn last line
    records = [json.loads(x) for x in whole]
    watched = [
        (x, r) for x, r in zip(whole, records) if r["wall"] >= polls[0]
    ]  # written once the test watched
    late = [seen_at[x] - r["wall"] for x, r in watched if x in seen_at]
    assert len(watched) > 5 and len(late) == len(watched)
    assert max(late) < LOSS_BOUND_S, (max(late), seed)
    print(
        f"kill -9 at step {kill_at_step} (seed {seed}): last tlog frame {killed - last:.3f} s before the kill, "
        f"mission records on disk within {max(late):.3f} s of being written ({len(late)} watched)"
    )
    steps = [r for r in records if r["kind"] == "step"]
    assert len(steps) >= kill_at_step and not [r for r in records if r["kind"] == "end"]

    # and the tools read what is left
    out = tmp_path / "figures"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "replay",
            str(mission),
            "--truth",
            str(tmp_path / "truth.jsonl"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env=ENV,
        check=False,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["g_t.png", "mavs.png", "targets.png"]
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "evaluate",
            "--truth",
            str(tmp_path / "truth.jsonl"),
            "--mission",
            str(mission),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        check=False,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout)["steps"]["count"] == len(steps)
