"""Missions flown through the impairment proxy: ``gcs serve`` <- ``sim_vehicles proxy`` <- ``sim_vehicles spawn``.

Three real processes on loopback, started as a user would.  The proxy is pointed at the port the
GCS bound and announces its own; the fleet sends there.  Used by the fault tests and by
``bench/bench_faults.py`` (which puts ``tests/`` on its path), so the table and the tests fly the
very same thing.
"""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from procs import read_until
from serve_harness import DEMO, ENV, fleet, gcs_serve, min_separation, read_truth, run_json

READY = re.compile(r"listening on udp ([\d.]+):(\d+) ->")


@dataclass
class ProxyProc:
    proc: subprocess.Popen
    port: int = 0
    lines: list[str] = field(default_factory=list)

    def outage(self) -> None:
        """Start the outage of ``--outage-on-signal`` seconds now (SIGUSR1)."""
        self.proc.send_signal(signal.SIGUSR1)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self.lines += out.splitlines(keepends=True)
        return self.proc.returncode


@contextlib.contextmanager
def proxy(to_port: int, *args: str) -> Iterator[ProxyProc]:
    cmd = [
        sys.executable,
        "-m",
        "sim_vehicles.cli",
        "proxy",
        "--listen",
        "127.0.0.1:0",
        "--to",
        f"127.0.0.1:{to_port}",
        *args,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
    p = ProxyProc(proc)
    try:
        p.port = int(read_until(proc, READY, "sim_vehicles proxy to announce its port", p.lines, 30).group(2))
        yield p
    finally:
        p.stop()


def impairment_args(
    loss: float, reorder: float = 0.1, delay_ms: float = 50.0, jitter_ms: float = 25.0
) -> list[str]:
    """The issue's link: ``loss`` random loss, 10 % reordering, 50 ms +- 25 ms, both directions."""
    if loss == 0 and reorder == 0 and delay_ms == 0:
        return []
    return [
        "--loss",
        str(loss),
        "--reorder",
        str(reorder),
        "--delay-ms",
        str(delay_ms),
        "--jitter-ms",
        str(jitter_ms),
    ]


@dataclass
class Flown:
    code: int
    log_dir: Path
    stdout: str
    stderr: str
    records: list[dict]
    proxy_stats: dict | None
    wall_s: float

    def kind(self, kind: str) -> list[dict]:
        return [r for r in self.records if r.get("kind") == kind]

    def evaluate(self) -> dict:
        return run_json(
            "evaluate",
            "--truth",
            str(self.log_dir / "truth.jsonl"),
            "--mission",
            str(self.log_dir / "mission.jsonl"),
            "--json",
        )

    def truth(self):
        return read_truth(self.log_dir / "truth.jsonl")

    def min_separation(self) -> float:
        return min_separation(self.truth()[1])


def fly(
    log_dir: Path,
    seed: int,
    steps: int,
    link: list[str] | None,
    speedup: float = 10.0,
    config: Path = DEMO,
    timeout: float = 240.0,
    during=None,
) -> Flown:
    """One mission; ``link`` None = straight to the GCS, else the proxy's flags.  ``during(gcs, proxy)``
    runs once the fleet is up (e.g. to start an outage at a step)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    stats = log_dir / "proxy.json"
    with gcs_serve(log_dir, "--steps", str(steps), "--seed", str(seed), config=config) as gcs:
        with contextlib.ExitStack() as stack:
            port = gcs.port
            px = None
            if link is not None:
                px = stack.enter_context(proxy(gcs.port, "--seed", str(seed), "--stats", str(stats), *link))
                port = px.port
            stack.enter_context(
                fleet(
                    "--count",
                    "3",
                    "--speedup",
                    str(speedup),
                    "--seed",
                    str(seed),
                    "--out",
                    f"127.0.0.1:{port}",
                    "--truth-log",
                    str(log_dir / "truth.jsonl"),
                    config=config,
                )
            )
            if during is not None:
                during(gcs, px)
            code = gcs.wait(timeout=timeout)
    return Flown(
        code,
        log_dir,
        gcs.stdout,
        gcs.stderr,
        gcs.records(),
        json.loads(stats.read_text()) if link is not None and stats.exists() else None,
        time.monotonic() - t0,
    )
