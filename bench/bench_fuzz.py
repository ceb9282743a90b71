"""Bench: 10^6 structure-aware hostile datagrams at a ``gcs serve`` flying a mission (real processes, loopback).

The long run of ``tests/e2e/test_fuzz_e2e.py``: the demo mission with its three vehicles named in
``[gcs] vehicles``, the emulator at --speedup 10, and ``tests/support/mav_fuzz.py`` sending ``--count``
datagrams (valid frames of every message with extreme fields, unknown ids, lies, truncation,
garbage, the committed corpus; 5 % under the flown vehicles' sysids from other ports) at
``--rate`` per second.  While it runs, the GCS's RSS is sampled every second; when the fuzzer is
done an operator ends the mission (SIGUSR1) and the GCS must land everyone and exit 0.

Reports: exit status, fuzz rate achieved, datagrams the GCS received, RSS at the start of the fuzz,
its maximum and the growth, gcs.log and mission.tlog sizes, and the link's counters.

    .venv/bin/python bench/bench_fuzz.py [--count 1000000] [--rate 5000] [--out results/bench_fuzz.json]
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

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "config" / "demo.toml"
LISTEN = re.compile(r"listening on udp ([\d.]+):(\d+)")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(cond, what: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise SystemExit(f"bench_fuzz: timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=1_000_000)
    p.add_argument("--rate", type=float, default=5000.0)
    p.add_argument("--out", type=Path)
    p.add_argument(
        "--keep", type=Path, help="keep the GCS's logs in this directory (default: a temporary one)"
    )
    a = p.parse_args(argv)
    env = dict(
        os.environ,
        PYTHONUNBUFFERED="1",
        PYTHONPATH=os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
    )
    with tempfile.TemporaryDirectory(prefix="bench_fuzz-") as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        config = d / "named.toml"
        # under [gcs] itself: appended at the end it would land in the last table ([gcs.failsafe])
        config.write_text(
            DEMO.read_text().replace(
                "[gcs]\n", "[gcs]\nvehicles = [{ sysid = 1 }, { sysid = 2 }, { sysid = 3 }]\n", 1
            )
        )
        logs = d / "gcs"
        stderr = open(d / "gcs.stderr", "w")  # noqa: SIM115 - a file, not a pipe nobody drains during the run
        gcs = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs.cli",
                "serve",
                "--udp",
                "127.0.0.1:0",
                "--config",
                str(config),
                "--log-dir",
                str(logs),
                "--status",
                "off",
                "--steps",
                "100000",
            ],
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env=env,
            cwd=ROOT,
        )
        port = 0
        while not port:
            line = gcs.stdout.readline()
            if not line:
                raise SystemExit(f"gcs serve did not start: {(d / 'gcs.stderr').read_text()[-2000:]}")
            if m := LISTEN.search(line):
                port = int(m.group(2))
        fleet = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim_vehicles.cli",
                "spawn",
                "--config",
                str(config),
                "--count",
                "3",
                "--speedup",
                "10",
                "--out",
                f"127.0.0.1:{port}",
                "--log-level",
                "WARNING",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            cwd=ROOT,
        )
        try:
            jsonl = logs / "mission.jsonl"
            wait_for(lambda: jsonl.exists() and '"kind": "step"' in jsonl.read_text(), "the first step", 180)
            rss0 = rss_mb(gcs.pid)
            cpu0 = cpu_s(gcs.pid)
            fuzz_start = time.monotonic()
            report = d / "fuzz.json"
            fuzzer = subprocess.Popen(
                [
                    sys.executable,
                    str(ROOT / "tests" / "support" / "mav_fuzz.py"),
                    "--to",
                    f"127.0.0.1:{port}",
                    "--count",
                    str(a.count),
                    "--rate",
                    str(a.rate),
                    "--seed",
                    "7",
                    "--report",
                    str(report),
                ],
                stdout=subprocess.DEVNULL,
                env=env,
                cwd=ROOT,
            )
            samples = []
            while fuzzer.poll() is None:
                if gcs.poll() is not None:
                    raise SystemExit(
                        f"bench_fuzz: gcs serve exited {gcs.returncode} under fuzz: "
                        f"{(d / 'gcs.stderr').read_text()[-2000:]}"
                    )
                samples.append(rss_mb(gcs.pid))
                time.sleep(1.0)
            steps_during = jsonl.read_text().count('"kind": "step"') - 1
            cpu_fuzz = cpu_s(gcs.pid) - cpu0
            fuzz_wall = time.monotonic() - fuzz_start
            os.kill(gcs.pid, signal.SIGUSR1)
            gcs.communicate(timeout=300)
        finally:
            for proc in (fleet, gcs):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(30)
                    except subprocess.TimeoutExpired:
                        proc.kill()
        stderr.close()
        summary = json.loads((logs / "summary.json").read_text())
        fuzz = json.loads(report.read_text())
        link = summary["link"]
        result = {
            "exit": gcs.returncode,
            "reason": summary.get("reason"),
            "vehicles": summary.get("vehicles"),
            "steps_flown_under_fuzz": steps_during,
            "fuzz_seconds": round(fuzz_wall, 1),
            "gcs_cpu_share_during_fuzz": round(cpu_fuzz / fuzz_wall, 3),
            "gcs_cpu_us_per_datagram": round(1e6 * cpu_fuzz / max(1, fuzz["sent"]), 1),
            "setpoints_expired": summary.get("setpoints_expired"),
            "failsafe_lines": (logs / "gcs.log").read_text(errors="replace").count("Failsafe"),
            "fuzz": fuzz,
            "gcs_rx_datagrams": link["rx_datagrams"],
            "rss_mb_at_start": round(rss0, 1),
            "rss_mb_max": round(max(samples, default=rss0), 1),
            "rss_mb_growth": round(max(samples, default=rss0) - rss0, 1),
            "gcs_log_bytes": (logs / "gcs.log").stat().st_size,
            "gcs_stderr_bytes": (d / "gcs.stderr").stat().st_size,
            "tlog_bytes": (logs / "mission.tlog").stat().st_size,
            "log_lines_suppressed": summary.get("log_lines_suppressed"),
            "roster_blocked": len(summary["roster"]["blocked"]),
            "roster_watched": len(summary["roster"]["watched"]),
            "link": {k: v for k, v in link.items() if isinstance(v, int) and v},
        }
    text = json.dumps(result, indent=1)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    return 0 if result["exit"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
