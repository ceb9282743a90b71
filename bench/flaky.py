"""Measure flakiness: run the suite (or one layer) N times with CPU hogs beside it, count failures per test.

    .venv/bin/python bench/flaky.py --runs 5 --layer e2e          # 5 runs of the e2e layer under load
    .venv/bin/python bench/flaky.py --runs 3 --layer all --hogs 0 # the whole suite 3 times, no load

Why: a test that fails one run in twenty under load turns CI red at random, and nobody can tell it
from a real regression.  So the load is made on purpose -- as many busy processes as the machine
has cores (``while True: pass``), the condition of a shared CI machine -- and every failure is
counted per test.  Nothing is retried: each run is one plain pytest run, and a test that failed
once is listed with its count.  The exit status is 1 when any run had a failure, 0 otherwise.

Prints one line per run (passed, failed, wall time, the 1-minute load average at its end), then a
Markdown table of the failures per test, ready to paste into docs/dev/testing.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("unit", "integration", "e2e", "browser", "sitl")
HOG = "while True: pass"


@dataclass
class RunResult:
    """One pytest run: what passed, what failed (node ids), how long it took, the load at its end."""

    index: int
    passed: int = 0
    skipped: int = 0
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    load: float = 0.0
    exit_code: int = 0


def parse_junit(path: Path) -> tuple[int, int, list[str]]:
    """(passed, skipped, failed node ids) from pytest's JUnit XML."""
    passed, skipped, failed = 0, 0, []
    root = ET.parse(path).getroot()
    for case in root.iter("testcase"):
        name = f"{case.get('classname', '')}::{case.get('name', '')}"
        if case.find("failure") is not None or case.find("error") is not None:
            failed.append(name)
        elif case.find("skipped") is not None:
            skipped += 1
        else:
            passed += 1
    return passed, skipped, failed


def start_hogs(count: int) -> list[subprocess.Popen[bytes]]:
    """``count`` busy processes, one per core by default: the load of a shared machine."""
    return [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(count)]


def stop_hogs(hogs: list[subprocess.Popen[bytes]]) -> None:
    for h in hogs:
        h.terminate()
    for h in hogs:
        try:
            h.wait(10)
        except subprocess.TimeoutExpired:
            h.kill()
            h.wait()


def pytest_command(layer: str, junit: Path, extra: list[str]) -> list[str]:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}"]
    if layer != "all":
        cmd += ["-m", layer]
    return cmd + extra


def one_run(index: int, layer: str, hogs: int, extra: list[str], workdir: Path) -> RunResult:
    junit = workdir / f"run-{index}.xml"
    log = workdir / f"run-{index}.log"
    result = RunResult(index)
    procs = start_hogs(hogs)
    started = time.monotonic()
    try:
        with open(log, "w", encoding="utf-8") as fh:
            result.exit_code = subprocess.call(
                pytest_command(layer, junit, extra), cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT
            )
    finally:
        result.wall_s = time.monotonic() - started
        result.load = os.getloadavg()[0]
        stop_hogs(procs)
    if junit.exists():
        result.passed, result.skipped, result.failed = parse_junit(junit)
    elif result.exit_code != 0:
        result.failed = [f"(pytest exited {result.exit_code} without a report; see {log})"]
    return result


def table(results: list[RunResult], layer: str, hogs: int) -> str:
    """The Markdown summary: one row per run, then the failures per test (or a line saying there were none)."""
    n = len(results)
    lines = [
        f"`bench/flaky.py --runs {n} --layer {layer} --hogs {hogs}`",
        "",
        "| run | passed | failed | skipped | wall time | load average (1 min) at the end |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r.index} | {r.passed} | {len(r.failed)} | {r.skipped} | {r.wall_s:.0f} s | {r.load:.1f} |"
        )
    counts = Counter(name for r in results for name in r.failed)
    lines.append("")
    if counts:
        lines += ["| test | failed in |", "|---|---|"]
        lines += [f"| `{name}` | {c} of {n} runs |" for name, c in counts.most_common()]
    else:
        lines.append(f"No test failed in {n} runs.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="how many runs (default 5)")
    parser.add_argument("--layer", choices=(*LAYERS, "all"), default="all", help="which layer (default all)")
    parser.add_argument(
        "--hogs",
        type=int,
        default=os.cpu_count() or 1,
        help="busy processes beside each run (default: one per core)",
    )
    parser.add_argument("--keep", type=Path, help="keep each run's log and JUnit XML in this directory")
    parser.add_argument("pytest_args", nargs="*", help="more pytest arguments (after --)")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error(f"--runs = {args.runs}: need at least one run")
    if args.hogs < 0:
        parser.error(f"--hogs = {args.hogs}: cannot be negative")
    with tempfile.TemporaryDirectory(prefix="flaky-") as tmp:
        workdir = args.keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        results = []
        for i in range(1, args.runs + 1):
            r = one_run(i, args.layer, args.hogs, args.pytest_args, workdir)
            results.append(r)
            print(
                f"run {i}/{args.runs}: {r.passed} passed, {len(r.failed)} failed, {r.skipped} skipped in "
                f"{r.wall_s:.0f} s (load {r.load:.1f})" + "".join(f"\n  FAILED {f}" for f in r.failed),
                flush=True,
            )
    print()
    print(table(results, args.layer, args.hogs))
    return 1 if any(r.failed for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
