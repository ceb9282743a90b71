"""Crash and resume, end to end: ``kill -9`` of ``gcs serve`` at a random step, then ``gcs serve --resume``.

Real processes on loopback (``gcs serve`` twice on one UDP port, ``sim_vehicles spawn --speedup 10``
with its ground truth).  The first GCS is killed with SIGKILL once a seeded random number of steps
is journalled; the test waits until the vehicles hold (offboard-loss failsafe after 3 s of wall
time, serve_harness's TEST_TIMERS), as a GCS that took seconds to come back finds them; they would
land after ~90 s of wall time without a GCS (this test's GCS-loss timeout).  ``gcs serve --resume LOGDIR``
then takes them back.  Required: exit 0; every vehicle on the ground and disarmed (ground truth);
no NAV_TAKEOFF sent by the second run (its part of the tlog, after the kill); the journal's steps go
on from the last journalled one, none repeated but the one in flight at the kill; the separation on
the ground truth never below ``separation_m``; the summary covers the whole mission.
"""

from __future__ import annotations

import json
import random
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from resume_harness import write_journal
from serve_harness import DEMO, ENV, fleet, gcs_serve, min_separation, read_truth
from waiting import wait_until

from gcs.config import load_config
from sim_vehicles.testing import MavClient

pytestmark = pytest.mark.e2e

STEPS = 6
NAV_TAKEOFF = 22
NAV_LAND = 21
PX4_HOLD = (3 << 24) | (4 << 16)  # custom_mode: AUTO (4) . LOITER (3)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _takeoffs(tlog, after: float | None = None, before: float | None = None) -> list[tuple[float, int, str]]:
    """(time, target sysid, type) of every NAV_TAKEOFF command in the tlog between the two wall times."""
    out = []
    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    while True:
        m = mlog.recv_match(type=["COMMAND_LONG", "COMMAND_INT"])
        if m is None:
            break
        ts = m._timestamp
        if m.command == NAV_TAKEOFF and (after is None or ts > after) and (before is None or ts < before):
            out.append((ts, m.target_system, m.get_type()))
    return out


def _resume_config(tmp_path) -> Path:
    """The tests' demo field with the vehicles' GCS-loss landing 900 vehicle s (~90 s of wall time at x10) away:
    the resumed GCS must be up before it, and a Python start-up on a loaded machine can take 10-20 s."""
    keys = {"gcs_loss_timeout_s": "900.0", "datalink_loss_timeout": "900"}
    pattern = re.compile(rf"^({'|'.join(keys)}) = .*$", re.MULTILINE)
    text, n = pattern.subn(lambda m: f"{m.group(1)} = {keys[m.group(1)]}", DEMO.read_text())
    assert n == len(keys), f"{n} of the keys {sorted(keys)} found in {DEMO}"
    path = tmp_path / "resume.toml"
    path.write_text(text)
    return path


def _kill_and_resume(tmp_path, while_away=None) -> dict:
    """Fly, kill -9 the GCS after a seeded random number of journalled steps, (do ``while_away``), resume."""
    seed = random.randrange(1 << 30)
    kill_after = random.Random(seed).randint(1, 3)  # journalled steps before the kill
    print(f"seed {seed}: kill -9 after {kill_after} journalled steps of {STEPS}")
    config = _resume_config(tmp_path)
    port = _free_udp_port()
    logs, truth = tmp_path / "logs", tmp_path / "truth.jsonl"
    pilot = MavClient(sysid=200)  # another station on the fleet's outputs: the one a pilot would use
    try:
        with fleet(
            "--count",
            "3",
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{port}",
            "--out",
            pilot.out,
            "--truth-log",
            str(truth),
            config=config,
        ):
            with gcs_serve(logs, "--steps", str(STEPS), "--udp", f"127.0.0.1:{port}", config=config) as first:
                first.wait_for_record("state", count=kill_after, timeout=180)
                first.proc.send_signal(signal.SIGKILL)
                first.proc.wait(10)
                killed = time.time()  # every frame of the first run is older, every frame of the second newer

            def holding() -> bool:  # what a crashed GCS leaves: vehicles in their offboard-loss failsafe
                pilot.pump(0.1)
                return all(
                    getattr(pilot.last("HEARTBEAT", s), "custom_mode", None) == PX4_HOLD for s in (1, 2, 3)
                )

            wait_until(holding, "all three in HOLD after the kill (offboard-loss failsafe)", timeout=60)
            if while_away is not None:
                while_away(pilot)
            journalled = [r["step"] for r in first.records("state")]
            with gcs_serve(
                logs,
                "--steps",
                str(STEPS),
                "--udp",
                f"127.0.0.1:{port}",
                "--resume",
                str(logs),
                config=config,
            ) as again:
                code = again.wait(timeout=180)
            out = again.stdout + again.stderr
            assert code == 0, f"seed {seed}: exit {code}\n{out[-3000:]}"
    finally:
        pilot.close()
    _, ticks = read_truth(truth)
    last = ticks[-1]["vehicles"]
    assert all(v["pos"][2] == 0.0 and not v["armed"] for v in last), f"seed {seed}: not all down: {last}"
    records = again.records()
    resumed = [r for r in records if r["kind"] == "resumed"]
    assert len(resumed) == 1, resumed
    second_start = resumed[0]["wall"]
    # the tlog: the first run took off (the reader finds NAV_TAKEOFF), the second run never did
    tlog = logs / "mission.tlog"
    assert {s for _, s, _ in _takeoffs(tlog, before=killed)} == {1, 2, 3}, (
        f"seed {seed}: first run's take-offs"
    )
    assert _takeoffs(tlog, after=killed) == [], f"seed {seed}: NAV_TAKEOFF after the kill"
    # the steps: on from the last journalled one; only a step in flight at the kill may appear twice
    steps = [r for r in records if r["kind"] == "step"]
    before = [r["step"] for r in steps if r["wall"] < second_start]
    after = [r["step"] for r in steps if r["wall"] > second_start]
    assert resumed[0]["step"] == journalled[-1] + 1, (journalled, resumed)
    assert after == list(range(journalled[-1] + 1, STEPS)), f"seed {seed}: resumed steps {after}"
    assert before == list(range(len(before))) and len(before) - 1 in (journalled[-1], journalled[-1] + 1), (
        before
    )
    assert not any(
        r["kind"] == "phase" and r["phase"] in ("arming", "taking off") and r["wall"] > second_start
        for r in records
    )
    sep = min_separation(ticks)
    separation = load_config(config).gcs.separation_m
    assert sep >= separation, f"seed {seed}: separation {sep:.2f} m < {separation} m"
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["code"] == 0 and summary["steps"] == STEPS, summary
    assert summary["resumed"]["from_step"] == journalled[-1] + 1 and summary["resumed"]["runs"] == 2, summary
    return {"summary": summary, "resumed": resumed[0], "steps": steps, "second_start": second_start}


def test_kill_9_then_resume_finishes_the_mission_without_a_second_takeoff(tmp_path):
    run = _kill_and_resume(tmp_path)
    assert run["resumed"]["taken_back"] == [1, 2, 3] and run["summary"]["resumed"]["stayed_out"] == []


def test_a_vehicle_its_pilot_landed_while_the_gcs_was_away_stays_out_and_the_rest_fly_on(tmp_path):
    def land_sysid_3(pilot: MavClient) -> None:
        pilot.wait_heartbeats({3}, timeout=30)
        assert pilot.command(3, NAV_LAND) == 0  # MAV_RESULT_ACCEPTED

    run = _kill_and_resume(tmp_path, land_sysid_3)
    assert run["resumed"]["taken_back"] == [1, 2], run["resumed"]
    assert "3" in run["resumed"]["stay_out"], run["resumed"]
    assert all(r["sysids"] == [1, 2] for r in run["steps"] if r["wall"] > run["second_start"]), run["steps"]


def _serve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", "serve", "--status", "off", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        check=False,
    )


def test_resume_refuses_a_log_dir_it_cannot_go_on_from_exit_2_saying_why(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _serve("--resume", str(empty), "--udp", "127.0.0.1:0")
    assert r.returncode == 2 and "no mission journal there" in r.stderr, r.stderr
    # a journal of another mission than the config given: the differing keys are named
    logs = tmp_path / "logs"
    write_journal(logs, load_config(DEMO), [1, 2, 3], 2)
    r = _serve("--resume", str(logs), "--config", str(DEMO), "--steps", "3", "--udp", "127.0.0.1:0")
    assert r.returncode == 2 and "mission.steps: 8 in the journal, 3 now" in r.stderr, r.stderr
    r = _serve("--resume", str(logs), "--log-dir", str(tmp_path / "other"), "--udp", "127.0.0.1:0")
    assert r.returncode == 2 and "appends to its own logs" in r.stderr, r.stderr
    with open(logs / "mission.jsonl", "a") as fh:
        fh.write(json.dumps({"kind": "end", "code": 0, "reason": "all vehicles down and disarmed"}) + "\n")
    r = _serve("--resume", str(logs), "--udp", "127.0.0.1:0")
    assert r.returncode == 2 and "the mission already ended" in r.stderr, r.stderr
    assert not (tmp_path / "other").exists()


def test_resume_refuses_a_fleet_missing_a_vehicle_or_on_the_ground_and_commands_nothing(tmp_path):
    """A vehicle of the journal not heard: exit 4, naming it; all on the ground: exit 5; nobody armed either time."""
    text = DEMO.read_text().replace("[gcs]\n", "[gcs]\nwait_timeout_s = 5.0\n", 1)
    config = tmp_path / "short-wait.toml"
    config.write_text(text)
    cfg = load_config(config)
    for count, code, says in (
        (2, 4, "sysid 3 (slot 2) not heard (heartbeat, position and home) after 5 s"),
        (3, 5, "sysid 1: on the ground and disarmed"),
    ):
        logs, truth, port = tmp_path / f"logs{count}", tmp_path / f"truth{count}.jsonl", _free_udp_port()
        write_journal(logs, cfg, [1, 2, 3], 2)
        with fleet(
            "--count",
            str(count),
            "--speedup",
            "10",
            "--out",
            f"127.0.0.1:{port}",
            "--truth-log",
            str(truth),
            config=config,
        ):
            with gcs_serve(logs, "--resume", str(logs), "--udp", f"127.0.0.1:{port}", config=config) as gcs:
                assert gcs.wait(timeout=120) == code, (gcs.stdout + gcs.stderr)[-3000:]
        out = gcs.stdout + gcs.stderr
        assert "resume refused" in out and says in out, out[-3000:]
        assert count == 3 or "no vehicle was taken back; they go on with the failsafe they carry" in out, out[
            -3000:
        ]
        _, ticks = read_truth(truth)
        assert not any(v["armed"] for r in ticks for v in r["vehicles"]), f"{count} vehicles: one was armed"
        assert any(r["kind"] == "end" and r["code"] == code for r in gcs.records()), "no end record"
