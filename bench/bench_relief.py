"""g over a mission longer than a battery: 0, 1, 2 spares against the constant-A run, side by side.

    .venv/bin/python bench/bench_relief.py [--runs 32] [--steps 1000] [--battery-minutes 15] [--swap-seconds 120]

The demo field (the live default config, A = 3, B = 8) under the transit step model: every step lasts the
lockstep move at ArduCopter's speeds, so 1000 steps are hours of simulated flight and each vehicle needs many
batteries.  Each battery drains over simulated time, a vehicle goes home by the live GCS's rule, a spare takes
its slot, a landed vehicle is a spare again after the swap (``gcs.model.endurance``).  Every setting flies the
same seeds, so the differences to the constant-A run are paired (same tracks, same noise).

The table: g (mean ± sem over runs), g − g(constant A) with its 95% CI, the MAVs observing (mean over steps,
and over simulated time: a step with fewer MAVs is often shorter; the fewest in any step), returns and joins
per run, the lowest battery any returner landed with, the mean
step, and the wall time of each setting -- under a line naming the machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import machine

from gcs.config import load_live_config
from gcs.experiments.stats import paired
from gcs.model.spec import MissionSpec
from gcs.montecarlo import run_many
from gcs.offline_mission import BatchResult


def mean_sem(x: np.ndarray, digits: int = 4) -> str:
    x = np.asarray(x, dtype=float)
    sem = float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0
    return f"{np.mean(x):.{digits}f} ± {sem:.{digits}f}"


def spec_for(steps: int, spares: int | None, minutes: float, swap_s: float) -> MissionSpec:
    """The demo field under the transit model; ``spares`` None = no batteries (A constant)."""
    overrides: dict[str, object] = {"mission.steps": steps, "vehicle_model.kind": "transit"}
    if spares is not None:
        overrides.update(
            {
                "vehicle_model.endurance_s": minutes * 60.0,
                "vehicle_model.spares": spares,
                "vehicle_model.swap_s": swap_s,
            }
        )
    return MissionSpec.from_config(load_live_config(None, overrides))


def row(label: str, r: BatchResult, ref: BatchResult, wall: float, mavs: int) -> list[str]:
    """One line of the table (the constant-A run has no relief: its A is up at every step)."""
    rel = r.relief
    if rel is None:
        return [
            label,
            mean_sem(r.g),
            "—",
            str(mavs),
            str(mavs),
            str(mavs),
            "0",
            "0",
            "—",
            f"{np.mean(r.mean_step_s):.1f}",
            f"{wall:.1f}",
        ]
    landed = rel.lowest_landing[~np.isnan(rel.lowest_landing)]
    return [
        label,
        mean_sem(r.g),
        paired(r.g, ref.g).text(),
        mean_sem(rel.mean_airborne, 2),
        mean_sem(rel.mean_airborne_time, 2),
        str(int(rel.min_airborne.min())),
        f"{rel.returns.mean():.1f}",
        f"{rel.joins.mean():.1f}",
        f"{100 * landed.min():.0f} %" if landed.size else "—",
        f"{np.mean(r.mean_step_s):.1f}",
        f"{wall:.1f}",
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=32)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument(
        "--battery-minutes", type=float, default=15.0, help="hover endurance (default 15, [gcs]'s 900 s)"
    )
    p.add_argument("--swap-seconds", type=float, default=120.0)
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args()
    settings: list[tuple[str, int | None]] = [
        ("A constant (no batteries)", None),
        ("0 spares", 0),
        ("1 spare", 1),
        ("2 spares", 2),
    ]
    results: list[tuple[str, BatchResult, float]] = []
    mavs = 0
    for label, spares in settings:
        spec = spec_for(args.steps, spares, args.battery_minutes, args.swap_seconds)
        mavs = spec.mavs
        started = time.perf_counter()
        result = run_many(spec, args.runs, workers=args.workers)
        results.append((label, result, time.perf_counter() - started))
    ref = results[0][1]
    header = [
        "setting",
        "g (mean ± sem)",
        "g − g(A constant) [95% CI]",
        "MAVs up per step",
        "MAVs up over time",
        "fewest up",
        "returns/run",
        "joins/run",
        "lowest battery landed",
        "mean step (s)",
        "wall (s)",
    ]
    print(
        f"g over {args.steps} transit steps of the demo field (A = {mavs}), {args.runs} runs per setting on "
        f"the same seeds, battery {args.battery_minutes:g} min, swap {args.swap_seconds:g} s "
        f"({machine()})\n"
    )
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for label, result, wall in results:
        print("| " + " | ".join(row(label, result, ref, wall, mavs)) + " |")


if __name__ == "__main__":
    main()
