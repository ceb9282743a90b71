"""``gcs evaluate``: Upsilon, Psi, g and e of a live mission, from the emulator's ground truth.

The GCS only *believes* where the targets are; the emulator's ``--truth-log`` knows.  Per world
tick it holds the true target states and every vehicle's position and camera footprint, so the
paper's scores are recomputed here without trusting anything the GCS says:

* a target is observed at an instant when it lies inside the footprint of at least one flying
  vehicle (Eq. 4-5);
* its resolution is that of the deepest viewer (Eq. 9, 13), a vehicle's depth being its altitude
  mapped to the nearest tree level on the log scale (``d = eps - round(log2(z / z0))``, clipped):
  the slot spacing of the deconfliction puts vehicles a few metres above their node, which must
  not count as a coarser level;
* the movement cost is Eq. 16-17, ``eps - d`` summed over vehicles and instants.

Two sets of instants are reported.  ``steps``: the instants at which the mission observed (the
``vehicle_time`` of each step record of ``--mission``), i.e. the paper's discrete-step definition,
comparable with ``gcs simulate``.  ``time_average``: every tick from the first observation instant
to the last (without ``--mission``: every tick in which a vehicle flew OFFBOARD), which also counts
the transits between nodes -- the live price of moving.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.config import Config, load_config
from gcs.records import read_jsonl
from vehicles.core.config import ConfigError, validate_sections


@dataclass(frozen=True)
class Truth:
    header: dict
    t: np.ndarray  # (T,) simulated seconds
    targets: np.ndarray  # (T, B, 4)
    pos: np.ndarray  # (T, A, 3)
    footprint: np.ndarray  # (T, A, 4)
    flying: np.ndarray  # (T, A) bool: armed and off the ground
    offboard: np.ndarray  # (T, A) bool
    sysids: list[int]


def read_truth(path: Path) -> Truth:
    try:
        records = read_jsonl(path)
    except OSError as exc:
        raise ConfigError(f"--truth {path}: cannot read: {exc.strerror}") from None
    if not records or "header" not in records[0]:
        raise ConfigError(f"--truth {path}: not a sim_vehicles truth log (no header line)")
    header = records[0]["header"]
    ticks = [r for r in records[1:] if "tick" in r]
    if not ticks:
        raise ConfigError(f"--truth {path}: no world ticks")
    sysids = [v["sysid"] for v in ticks[0]["vehicles"]]
    t = np.array([r["t"] for r in ticks], dtype=float)
    targets = np.array([r["targets"] for r in ticks], dtype=float)
    pos = np.array([[v["pos"] for v in r["vehicles"]] for r in ticks], dtype=float)
    fp = np.array([[v["footprint"] for v in r["vehicles"]] for r in ticks], dtype=float)
    armed = np.array([[bool(v.get("armed")) for v in r["vehicles"]] for r in ticks])
    offboard = np.array([[v.get("mode") == "OFFBOARD" for v in r["vehicles"]] for r in ticks])
    return Truth(header, t, targets, pos, fp, armed & (pos[..., 2] > 0.05), offboard, sysids)


def vehicle_depth(z: np.ndarray, eps: int, z0: float) -> np.ndarray:
    """Tree level of vehicles at altitude z (nearest level on the log scale, 1..eps)."""
    with np.errstate(divide="ignore"):
        level = np.rint(np.log2(np.maximum(z, 1e-9) / z0))
    return np.clip(eps - level, 1, eps).astype(np.int64)


def instant_scores(
    truth: Truth, depth_all: np.ndarray, idx: np.ndarray, eps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per instant: observed targets, summed resolution, and movement cost (for tick indices ``idx``)."""
    x = truth.targets[idx][..., 0]  # (N, B)
    y = truth.targets[idx][..., 2]
    fp = truth.footprint[idx]  # (N, A, 4)
    flying = truth.flying[idx]  # (N, A)
    depth = depth_all[idx]  # (N, A)
    inside = (
        (x[:, None, :] >= fp[..., 0:1])
        & (x[:, None, :] <= fp[..., 2:3])
        & (y[:, None, :] >= fp[..., 1:2])
        & (y[:, None, :] <= fp[..., 3:4])
        & flying[..., None]
    )  # (N, A, B)
    best = np.where(inside, depth[..., None], 0).max(axis=1)  # (N, B)
    observed = (best > 0).sum(axis=1)
    resolution = np.where(best > 0, 1.0 / 2.0 ** (eps - np.maximum(best, 1)), 0.0).sum(axis=1)
    cost = np.where(flying, eps - depth, 0).sum(axis=1)
    return observed.astype(float), resolution, cost.astype(float)


def evaluate(truth: Truth, cfg: Config, step_times: list[float] | None = None) -> dict:
    eps, alpha, b = cfg.tree.depth, cfg.planner.alpha, truth.targets.shape[1]
    depth = vehicle_depth(truth.pos[..., 2], eps, cfg.z0)
    out: dict = {"targets": b, "alpha": alpha, "depth": eps, "z0": cfg.z0, "vehicles": truth.sysids}

    if step_times:  # from the first observation instant to the last: the planning proper
        lo, hi = np.searchsorted(truth.t, [min(step_times), max(step_times)])
        plan = np.arange(lo, min(hi, truth.t.size - 1) + 1)
    else:  # every tick in which some vehicle flew offboard
        plan = np.flatnonzero(truth.offboard.any(axis=1))
    if plan.size:
        idx = np.arange(plan[0], plan[-1] + 1)
        obs, res, cost = instant_scores(truth, depth, idx, eps)
        n = idx.size
        out["time_average"] = {
            "window_s": [float(truth.t[idx[0]]), float(truth.t[idx[-1]])],
            "ticks": int(n),
            "g": float((alpha * obs.sum() + (1 - alpha) * res.sum()) / (b * n)),
            "a_metric": float(obs.sum() / (b * n)),
            "mean_cost_per_tick": float(cost.mean()),
        }
    if step_times:
        idx = np.clip(np.searchsorted(truth.t, np.asarray(step_times, dtype=float)), 0, truth.t.size - 1)
        obs, res, cost = instant_scores(truth, depth, idx, eps)
        gamma = idx.size
        upsilon, psi = float(obs.sum()), float(res.sum())
        out["steps"] = {
            "count": int(gamma),
            "upsilon": upsilon,
            "psi": psi,
            "g": float((alpha * upsilon + (1 - alpha) * psi) / (b * gamma)),
            "a_metric": float(upsilon / (b * gamma)),
            "cost": float(cost.sum()),
        }
    return out


def mission_inputs(path: Path) -> tuple[Config | None, list[float]]:
    """The config and the observation instants (vehicle time) recorded by ``gcs serve``."""
    try:
        records = read_jsonl(path)
    except OSError as exc:
        raise ConfigError(f"--mission {path}: cannot read: {exc.strerror}") from None
    cfg = None
    for r in records:
        if r.get("kind") == "start" and "config" in r:
            cfg = validate_sections(Config, r["config"])
            break
    times = [
        r["vehicle_time"] for r in records if r.get("kind") == "step" and r.get("vehicle_time") is not None
    ]
    return cfg, times


def add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="Upsilon, Psi, g and e of a live mission from the emulator's ground truth"
    )
    p.add_argument("--truth", required=True, help="the emulator's --truth-log (JSON lines)")
    p.add_argument("--mission", help="the mission log of gcs serve (mission.jsonl): config and step instants")
    p.add_argument("--config", help="config (when no --mission is given; default config/paper.toml)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.set_defaults(handler=cmd_evaluate)


def cmd_evaluate(args: argparse.Namespace) -> int:
    cfg, times = (None, [])
    if args.mission:
        cfg, times = mission_inputs(Path(args.mission))
    if cfg is None:
        cfg = load_config(args.config)
    result = evaluate(read_truth(Path(args.truth)), cfg, times or None)
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_result(result))
    return 0


def format_result(r: dict) -> str:
    lines = [
        f"ground truth: B={r['targets']} targets, eps={r['depth']}, alpha={r['alpha']}, vehicles {r['vehicles']}"
    ]
    s = r.get("steps")
    if s:
        lines.append(
            f"  at the {s['count']} observation instants: g = {s['g']:.4f}   Upsilon = {s['upsilon']:.0f}   "
            f"Psi = {s['psi']:.2f}   e = {s['cost']:.0f}   (A-metric {s['a_metric']:.4f})"
        )
    ta = r.get("time_average")
    if ta:
        lines.append(
            f"  time average over {ta['window_s'][1] - ta['window_s'][0]:.0f} s of plan flight "
            f"(transits included): g = {ta['g']:.4f}   (A-metric {ta['a_metric']:.4f})"
        )
    if not s and not ta:
        lines.append("  no vehicle ever flew the plan (no OFFBOARD tick)")
    return "\n".join(lines)
