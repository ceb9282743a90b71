"""A GCS flying a mission while a third process fuzzes its port (real processes, loopback UDP).

Before the vehicles exist, stray systems (sysids 4..254) already speak -- valid frames with
extreme fields, unknown ids, lies and garbage; the mission names its vehicles (``[gcs] vehicles``)
and must fly exactly those.  In flight the fuzz goes on, now also under the flown vehicles' sysids
from other ports.  Then an operator ends the mission (SIGUSR1): exit 0, every named vehicle down,
no handler error, the GCS's memory grew by less than :data:`RSS_GROWTH_LIMIT_MB`, and every kind
of hostile input is counted in summary.json.  ``bench/bench_fuzz.py`` is the 10^6-datagram version.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from serve_harness import DEMO, ENV, fleet, gcs_serve

pytestmark = pytest.mark.e2e

HERE = Path(__file__).resolve().parents[1] / "support"
BEFORE, DURING = 3_000, 20_000
RATE = 2_000.0
RSS_GROWTH_LIMIT_MB = 40.0


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError(f"no VmRSS for pid {pid}")


def fuzz(port: int, count: int, seed: int, report: Path, hijack_share: float) -> dict:
    """Run the fuzzer process; with no hijack share, without the corpus too (its frames are sysid 1's)."""
    extra = [] if hijack_share > 0 else ["--no-corpus"]
    out = subprocess.run(
        [
            sys.executable,
            str(HERE / "mav_fuzz.py"),
            "--to",
            f"127.0.0.1:{port}",
            "--count",
            str(count),
            "--seed",
            str(seed),
            "--rate",
            str(RATE),
            "--hijack-share",
            str(hijack_share),
            "--report",
            str(report),
            *extra,
        ],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60 + 4 * count / RATE,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(report.read_text())


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzzed")
    config = root / "named.toml"
    # The fuzz costs the GCS CPU on a shared 2-core machine; at --speedup 10 the demo's 1 s setpoint expiry is
    # 0.1 s of wall time, less than the scheduling jitter under that load.  What is tested here is the content
    # of the datagrams, so the timeouts get the >= 10x margin the house rules ask for (bench_fuzz keeps the demo's).
    text = DEMO.read_text()
    # serve_harness.DEMO already has them (TEST_TIMERS: offboard loss 30 s, setpoint expiry 10 s, the failsafe
    # policy alike); check rather than assume.
    for needed in (
        "offboard_loss_timeout = 30.0",
        "setpoint_expiry_s = 10.0",
        "offboard_loss_timeout_s = 30.0",
    ):
        assert needed in text, needed
    config.write_text(
        text.replace("[gcs]\n", "[gcs]\nvehicles = [{ sysid = 1 }, { sysid = 2 }, { sysid = 3 }]\n", 1)
    )
    logs = root / "gcs"
    with gcs_serve(logs, "--steps", "500", config=config) as gcs:
        before = fuzz(gcs.port, BEFORE, 1, root / "before.json", hijack_share=0.0)
        with fleet("--count", "3", "--speedup", "10", "--out", f"127.0.0.1:{gcs.port}"):
            gcs.wait_for_record("step", timeout=120)
            steps_before = len(gcs.records("step"))
            rss0 = rss_mb(gcs.proc.pid)
            during = fuzz(gcs.port, DURING, 2, root / "during.json", hijack_share=0.05)
            rss1 = rss_mb(gcs.proc.pid)
            steps_during = len(gcs.records("step")) - steps_before
            os.kill(gcs.proc.pid, signal.SIGUSR1)  # the operator ends it: land everyone
            code = gcs.wait(timeout=180)
    return {
        "code": code,
        "gcs": gcs,
        "summary": json.loads((logs / "summary.json").read_text()),
        "before": before,
        "during": during,
        "rss": (rss0, rss1),
        "steps": steps_during,
        "logs": logs,
    }


def test_the_fuzzed_mission_flies_its_named_vehicles_and_exits_0(fuzzed):
    s, gcs = fuzzed["summary"], fuzzed["gcs"]
    assert fuzzed["code"] == 0, gcs.stdout + gcs.stderr[-3000:]
    assert sorted(s["vehicles"]) == [1, 2, 3] and s["lost"] == []
    assert fuzzed["steps"] >= 2, "the plan did not go on while the port was fuzzed"
    log = (fuzzed["logs"] / "gcs.log").read_text()
    assert "Failsafe" not in log, "a vehicle fell into a failsafe under fuzz"
    # the stray systems were seen and reported (watched, or blocked when they used several addresses),
    # never flown; the flown ones may be blocked by the in-flight hijack attempts, and keep flying
    strays = set(s["roster"]["watched"]) | {int(k) for k in s["roster"]["blocked"]}
    assert len(strays - {1, 2, 3}) > 10
    assert not set(s["roster"]["watched"]) & {1, 2, 3}


def test_every_kind_of_hostile_input_was_counted_and_no_handler_failed(fuzzed):
    link = fuzzed["summary"]["link"]
    assert fuzzed["before"]["sent"] == BEFORE and fuzzed["during"]["sent"] == DURING
    assert link["handler_errors"] == 0
    assert link["dropped_bad"] > 0 and link["unknown_messages"] > 0 and link["dropped_hijack"] > 0
    assert link["unknown_ids_unlogged"] > 0 and link["tlog_unknown_skipped"] > 0
    assert link["rx_datagrams"] >= 0.8 * (BEFORE + DURING)  # most of the fuzz really arrived


def test_memory_and_log_stay_bounded(fuzzed):
    rss0, rss1 = fuzzed["rss"]
    assert rss1 - rss0 < RSS_GROWTH_LIMIT_MB, (
        f"GCS RSS grew {rss1 - rss0:.1f} MB under {DURING} fuzzed datagrams"
    )
    log_bytes = (fuzzed["logs"] / "gcs.log").stat().st_size
    assert log_bytes < 2_000_000, f"gcs.log is {log_bytes} bytes"
    assert fuzzed["summary"]["log_lines_suppressed"] > 0
