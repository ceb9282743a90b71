"""Monte Carlo batches: split runs into lockstep chunks, optionally over worker processes.

Chunks never change results (see ``simulation``): ``--workers`` only changes the wall time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from gcs.model.spec import MissionSpec
from gcs.offline_mission import BatchResult, run_batch

MAX_LOCKSTEP = 64  # runs stepped together in one process (per-step overhead is shared by them)


def chunk_runs(runs: int, workers: int) -> list[list[int]]:
    """Contiguous chunks: as large as possible (lockstep amortises the per-step overhead), but at
    least two per worker so a slow worker on a shared machine does not hold everyone up."""
    per_chunk = runs if workers <= 1 else math.ceil(runs / (2 * workers))
    size = max(1, min(MAX_LOCKSTEP, per_chunk))
    return [list(range(i, min(i + size, runs))) for i in range(0, runs, size)]


def _run_chunk(spec: MissionSpec, runs: list[int], keep_trace: bool) -> BatchResult:
    return run_batch(spec, runs, keep_trace=keep_trace)


def run_many(
    spec: MissionSpec,
    runs: int,
    workers: int = 1,
    keep_trace: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BatchResult:
    """Runs 0..runs-1 of ``spec``; ``progress`` receives run-steps completed."""
    chunks = chunk_runs(runs, workers)
    if workers <= 1 or len(chunks) == 1:
        parts = [run_batch(spec, c, keep_trace=keep_trace, progress=progress) for c in chunks]
        return BatchResult.concat(parts)
    parts: dict[int, BatchResult] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_run_chunk, spec, c, keep_trace): i for i, c in enumerate(chunks)}
        for fut in as_completed(futures):
            i = futures[fut]
            parts[i] = fut.result()
            if progress is not None:
                progress(len(chunks[i]) * spec.steps)
    return BatchResult.concat([parts[i] for i in range(len(chunks))])


@dataclass(frozen=True)
class Summary:
    """Means and spreads over runs of one batch, as reported by ``gcs simulate``."""

    spec: MissionSpec
    result: BatchResult

    def as_dict(self) -> dict:
        r, s = self.result, self.spec
        b, steps = s.targets.count, s.steps
        counts = r.depth_counts.sum(axis=0)
        share = counts / counts.sum() if counts.sum() else np.zeros_like(counts, dtype=float)

        def std(x: np.ndarray) -> float:
            return float(np.std(x, ddof=1)) if x.size > 1 else 0.0

        summary = {
            "planner": s.planner,
            "runs": int(r.g.size),
            "g": float(np.mean(r.g)),
            "g_std": std(r.g),
            "upsilon": float(np.mean(r.upsilon)),
            "upsilon_std": std(r.upsilon),
            "psi": float(np.mean(r.psi)),
            "psi_std": std(r.psi),
            "a_metric": float(np.mean(r.upsilon) / (b * steps)),
            "cost": float(np.mean(r.cost)),
            "cost_std": std(r.cost),
            "depth_share": [float(x) for x in share],
            "mean_step_s": float(np.mean(r.mean_step_s)),
            "parameters": {
                "mavs": s.mavs,
                "targets": b,
                "alpha": s.alpha,
                "depth": s.tree.eps,
                "steps": steps,
                "noise": s.sensor.noise,
                "miss_probability": s.sensor.miss_probability,
                "false_positive_rate": s.sensor.false_positive_rate,
                "start": s.start,
                "seed": s.seed,
                "region": [s.tree.length, s.tree.width],
                "z0": s.tree.z0,
                "target_speed": s.targets.speed,
                "target_process_noise": s.targets.process_noise,
                "tracker_process_noise": s.tracker.process_noise,
                "step_seconds": s.dt,
                "vehicle_model": "instant" if s.transit is None else "transit",
            },
        }
        if s.relief is not None and r.relief is not None:
            summary.update(relief_summary(s, r))
        return summary


def relief_summary(s: MissionSpec, r: BatchResult) -> dict:
    """The relief's keys of the summary (only with batteries): per-run means, the fewest MAVs ever up."""
    rel, spec = r.relief, s.relief
    assert rel is not None and spec is not None
    landed = rel.lowest_landing[~np.isnan(rel.lowest_landing)]
    return {
        "battery_returns": float(np.mean(rel.returns)),
        "joins": float(np.mean(rel.joins)),
        "mean_airborne": float(np.mean(rel.mean_airborne)),
        "mean_airborne_time": float(np.mean(rel.mean_airborne_time)),
        "min_airborne": int(np.min(rel.min_airborne)),
        "lowest_battery_landed": float(landed.min()) if landed.size else None,
        "relief": {
            "battery_endurance_s": spec.endurance_s,
            "spares": spec.spares,
            "swap_s": spec.swap_s if math.isfinite(spec.swap_s) else None,
            "battery_reserve": spec.reserve,
        },
    }
