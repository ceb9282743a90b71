"""The figures of flown missions, from their log directories: pre-flight, step times, clearance, clock, g.

``python bench/flight_report.py LOGDIR [LOGDIR ...]`` reads each ``gcs serve`` log directory
(``mission.jsonl``, ``summary.json``) and prints one Markdown table row per mission -- what
docs/open-world.md quotes for the real autopilots.  Times are vehicle seconds: the wall time between
two records times the clock estimate the mission flew by.  Keep the SITL tests' logs with
``pytest --basetemp DIR -m sitl`` and point this at ``DIR/*/logs``.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def records(log_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (log_dir / "mission.jsonl").read_text().splitlines() if line.strip()]


def row(log_dir: Path) -> str:
    recs = records(log_dir)
    summary = json.loads((log_dir / "summary.json").read_text())
    scale = summary.get("vehicle_clock", {}).get("scale") or 1.0
    phases = {r["phase"]: r["t"] for r in recs if r.get("kind") == "phase"}
    steps = [r for r in recs if r.get("kind") == "step"]
    dts = [r["dt"] for r in steps[1:]]
    preflight = (phases.get("taking off", float("nan")) - phases.get("waiting for vehicles", 0.0)) * scale
    start = [r for r in recs if r.get("kind") == "start"]
    links = ", ".join(start[0].get("links", [])) if start else ""
    onboard = summary.get("onboard", {})
    fences = sorted({v.get("fence_protocol", "?").split(" ")[0] for v in onboard.values()})
    step_s = f"{statistics.mean(dts):.0f} ({min(dts):.0f}-{max(dts):.0f})" if dts else "-"
    return (
        f"| {log_dir.parent.name} | {summary.get('code')} | {len(summary.get('vehicles', []))} | "
        f"{summary.get('steps')} | {preflight:.0f} | {step_s} | {summary.get('min_clearance_m')} | "
        f"{scale:.3f} | {summary.get('believed_g', 0):.3f} | {', '.join(fences)} | {links} |"
    )


def main(argv: list[str]) -> int:
    print(
        "| flight | exit | vehicles | steps | pre-flight (vehicle s) | step (vehicle s, mean (min-max)) | "
        "min clearance (m) | clock | believed g | fence | links |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for arg in argv:
        print(row(Path(arg)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
