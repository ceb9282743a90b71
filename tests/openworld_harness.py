"""Helpers of the open-world end-to-end tests: fly one demo mission, then read what happened from every side.

Built on :mod:`serve_harness` (real ``gcs serve`` and ``sim_vehicles spawn`` processes on loopback),
which it only uses.  :class:`Flight` gathers the GCS's exit status, its summary and mission log, its
own log (reboot warnings), and the emulator's ground truth, so each test asserts the issue's
done-when list on one flight.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from serve_harness import Gcs, fleet, gcs_serve, read_truth


@dataclass
class Flight:
    gcs: Gcs
    code: int
    log_dir: Path
    ticks: list[dict]

    @property
    def summary(self) -> dict:
        return json.loads((self.log_dir / "summary.json").read_text())

    @property
    def gcs_log(self) -> str:
        return (self.log_dir / "gcs.log").read_text()

    def explain(self) -> str:
        return f"exit {self.code}\n{self.gcs.stdout[-1500:]}\n{self.gcs.stderr[-3000:]}"

    def top_altitude(self) -> float:
        return max(v["pos"][2] for r in self.ticks for v in r["vehicles"])

    def top_before_offboard(self) -> dict[int, float]:
        """Each vehicle's highest altitude before it first followed the GCS's setpoints: its take-off."""
        top: dict[int, float] = {}
        done: set[int] = set()
        for r in self.ticks:
            for v in r["vehicles"]:
                if v["mode"] == "OFFBOARD":
                    done.add(v["sysid"])
                if v["sysid"] not in done:
                    top[v["sysid"]] = max(top.get(v["sysid"], 0.0), v["pos"][2])
        return top

    def all_down_and_disarmed(self) -> bool:
        return all(v["pos"][2] == 0.0 and not v["armed"] for v in self.ticks[-1]["vehicles"])


def fly_emulated(log_dir: Path, autopilot: str, speedup: float, steps: int, *gcs_args: str,
                 timeout: float = 300.0) -> Flight:
    """The demo mission against ``sim_vehicles spawn --autopilot A --speedup K`` (3 vehicles)."""
    truth = log_dir / "truth.jsonl"
    with gcs_serve(log_dir, "--steps", str(steps), *gcs_args) as gcs:
        with fleet("--count", "3", "--speedup", str(speedup), "--autopilot", autopilot,
                   "--out", f"127.0.0.1:{gcs.port}", "--truth-log", str(truth)):
            code = gcs.wait(timeout=timeout)
    _, ticks = read_truth(truth)
    return Flight(gcs, code, log_dir, ticks)


def assert_clean_flight(f: Flight, true_speed: float) -> None:
    """The issue's done-when for one flight: exit 0, no spurious reboot, clock within 10 %, all down."""
    assert f.code == 0, f.explain()
    s = f.summary
    assert s["reboots"] == {}, s["reboots"]
    assert "rebooted" not in f.gcs_log
    assert [r for r in f.gcs.records("link") if r["event"] == "rebooted"] == []
    start_scale = f.gcs.records("vehicles")[0]["clock_scale"]
    for scale in (start_scale, s["vehicle_clock"]["scale"]):
        assert abs(scale - true_speed) <= 0.1 * true_speed, (scale, true_speed, s["vehicle_clock"])
    assert f.all_down_and_disarmed(), f.ticks[-1]["vehicles"]
