"""One CSV row per run: every parameter of the mission and every output, nothing averaged.

Numbers are written with ``repr`` (shortest round-trip form), so a CSV is a faithful copy of the
results and two runs of the same experiment with the same seeds give byte-identical files, whatever
the executor.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from gcs.experiments.outcomes import FIRST_STEPS, ExperimentOutcome, SettingOutcome

PARAMETERS = (
    "experiment",
    "planner",
    "mavs",
    "targets",
    "alpha",
    "depth",
    "steps",
    "noise",
    "miss_probability",
    "false_positive_rate",
    "start",
    "seed",
    "run",
    "length",
    "width",
    "z0",
    "target_speed",
    "target_process_noise",
    "tracker_process_noise",
    "step_seconds",
)
OUTPUTS = ("g", "upsilon", "psi", "cost", "a_metric", "psi_norm", "mean_depth")
RELIEF_COLUMNS = (
    "vehicle_model",
    "mean_step_s",
    "battery_endurance_s",
    "spares",
    "swap_s",
    "battery_reserve",
    "battery_returns",
    "joins",
    "mean_airborne",
    "mean_airborne_time",
    "min_airborne",
    "lowest_battery_landed",
)


def _fmt(value: object) -> str:
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return "" if math.isnan(v) else repr(v)
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)


def extra_columns(ex: ExperimentOutcome) -> tuple[str, ...]:
    if ex.name == "fig8":
        return ("g_fixed_z0", "psi_fixed_z0")
    if ex.name == "fig9":
        return (f"g_first{FIRST_STEPS}", "g_second_half")
    if ex.name == "relief":
        return RELIEF_COLUMNS
    return ()


def columns(ex: ExperimentOutcome) -> list[str]:
    depth_cols = [f"obs_d{d}" for d in range(1, ex.max_depth + 1)]
    return [*PARAMETERS, *OUTPUTS, *depth_cols, "unobserved", *extra_columns(ex)]


def outcome_rows(ex: ExperimentOutcome, o: SettingOutcome) -> list[dict[str, object]]:
    s, r = o.spec, o.result
    fixed = {
        "experiment": ex.name,
        "planner": s.planner,
        "mavs": s.mavs,
        "targets": s.targets.count,
        "alpha": s.alpha,
        "depth": s.tree.eps,
        "steps": s.steps,
        "noise": s.sensor.noise,
        "miss_probability": s.sensor.miss_probability,
        "false_positive_rate": s.sensor.false_positive_rate,
        "start": s.start,
        "seed": s.seed,
        "length": s.tree.length,
        "width": s.tree.width,
        "z0": s.tree.z0,
        "target_speed": s.targets.speed,
        "target_process_noise": s.targets.process_noise,
        "tracker_process_noise": s.tracker.process_noise,
        "step_seconds": s.dt,
    }
    per_run: dict[str, np.ndarray] = {
        "run": r.runs,
        "g": r.g,
        "upsilon": r.upsilon,
        "psi": r.psi,
        "cost": r.cost,
        "a_metric": o.a_metric,
        "psi_norm": o.psi_norm,
        "mean_depth": o.mean_depth,
        "unobserved": int(o.norm) - r.depth_counts.sum(axis=1),
    }
    for d in range(1, s.tree.eps + 1):
        per_run[f"obs_d{d}"] = r.depth_counts[:, d - 1]
    if ex.name == "fig8":
        per_run["g_fixed_z0"] = o.g_reference(ex.max_depth)
        per_run["psi_fixed_z0"] = o.psi_reference(ex.max_depth)
    if ex.name == "fig9":
        per_run[f"g_first{FIRST_STEPS}"] = o.g_first
        per_run["g_second_half"] = o.g_second_half
    if ex.name == "relief":
        fixed["vehicle_model"] = "instant" if s.transit is None else "transit"
        per_run["mean_step_s"] = r.mean_step_s
        if s.relief is not None and r.relief is not None:
            fixed.update(
                battery_endurance_s=s.relief.endurance_s,
                spares=s.relief.spares,
                swap_s=s.relief.swap_s,
                battery_reserve=s.relief.reserve,
            )
            per_run.update(
                battery_returns=r.relief.returns,
                joins=r.relief.joins,
                mean_airborne=r.relief.mean_airborne,
                mean_airborne_time=r.relief.mean_airborne_time,
                min_airborne=r.relief.min_airborne,
                lowest_battery_landed=r.relief.lowest_landing,
            )
    rows = []
    for i in range(r.runs.size):
        row = dict(fixed)
        row.update({k: v[i] for k, v in per_run.items()})
        rows.append(row)
    return rows


def write_csv(ex: ExperimentOutcome, path: Path) -> None:
    cols = columns(ex)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(cols)
        for o in ex.outcomes:
            for row in outcome_rows(ex, o):
                writer.writerow([_fmt(row.get(c, "")) for c in cols])


def write_trace_csv(ex: ExperimentOutcome, path: Path) -> None:
    """fig9's curves: mean and std of g_t over runs at every step, per start."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["start", "t", "g_t_mean", "g_t_std", "runs"])
        for o in ex.outcomes:
            trace = o.result.g_trace
            n = trace.shape[0]
            sd = trace.std(axis=0, ddof=1) if n > 1 else np.zeros(trace.shape[1])
            for t in range(trace.shape[1]):
                writer.writerow([o.spec.start, t, _fmt(trace[:, t].mean()), _fmt(sd[t]), n])
