"""``gcs``: the command line.  Parses, loads and validates config, then hands over.

A configuration problem is reported as one line per problem on stderr with exit status 2 and no
traceback, before any work starts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence

from gcs.config import load_config
from gcs.experiments.cli import add_experiments
from gcs.model.planners import PLANNERS, planner_problem
from vehicles.core.config import ConfigError
from vehicles.exit_status import run_command


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run offline missions (no MAVLink) and Monte Carlo batches")
    p.add_argument("--config", help="TOML config file (default: config/paper.toml)")
    p.add_argument("--planner", choices=sorted(PLANNERS), help="planner (planner.name)")
    p.add_argument("--mavs", type=int, help="A, number of MAVs (mission.mavs)")
    p.add_argument("--targets", type=int, help="B, number of targets (targets.count)")
    p.add_argument("--alpha", type=float, help="weight of observation vs resolution (planner.alpha)")
    p.add_argument("--depth", type=int, help="eps, levels of the quad-tree (tree.depth)")
    p.add_argument("--steps", type=int, help="Gamma, time steps per mission (mission.steps)")
    p.add_argument("--noise", type=float, help="u of R = u I2 (sensor.noise)")
    p.add_argument("--start", choices=["root", "leaves"], help="MAV start nodes (mission.start)")
    p.add_argument("--runs", type=int, help="Monte Carlo runs (simulation.runs)")
    p.add_argument("--seed", type=int, help="base seed (simulation.seed)")
    p.add_argument("--workers", type=int, help="worker processes (simulation.workers)")
    p.add_argument(
        "--step-seconds",
        type=float,
        help="length of one step, the targets' motion per step (mission.step_seconds)",
    )
    p.add_argument(
        "--vehicle-model",
        choices=["instant", "transit"],
        help="instant: every step step_seconds "
        "(the paper); transit: as long as the move takes at [vehicle_model]'s speeds (vehicle_model.kind)",
    )
    p.add_argument(
        "--battery-minutes",
        type=float,
        help="hover endurance on a full battery, minutes: vehicles go "
        "home by the live GCS's rule and spares relieve them (vehicle_model.endurance_s, in seconds)",
    )
    p.add_argument(
        "--spares",
        type=int,
        help="vehicles ready on the ground besides the A of the plan (vehicle_model.spares)",
    )
    p.add_argument(
        "--swap-seconds",
        type=float,
        help="on the ground from a landing to a full battery, then a spare "
        "again; inf = never (vehicle_model.swap_s)",
    )
    p.add_argument(
        "--battery-reserve",
        type=float,
        help="fraction kept beyond 1.5 x the way home (vehicle_model.reserve; default [gcs] battery_reserve)",
    )
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.set_defaults(handler=cmd_simulate)


SIMULATE_OVERRIDES = {
    "planner": "planner.name",
    "mavs": "mission.mavs",
    "targets": "targets.count",
    "alpha": "planner.alpha",
    "depth": "tree.depth",
    "steps": "mission.steps",
    "noise": "sensor.noise",
    "start": "mission.start",
    "runs": "simulation.runs",
    "seed": "simulation.seed",
    "workers": "simulation.workers",
    "step_seconds": "mission.step_seconds",
    "vehicle_model": "vehicle_model.kind",
    "spares": "vehicle_model.spares",
    "swap_seconds": "vehicle_model.swap_s",
    "battery_reserve": "vehicle_model.reserve",
}


def cmd_simulate(args: argparse.Namespace) -> int:
    from gcs.model.spec import MissionSpec
    from gcs.montecarlo import Summary, run_many
    from gcs.progress import progress_bar

    overrides = {dotted: getattr(args, name) for name, dotted in SIMULATE_OVERRIDES.items()}
    flags = {dotted: f"--{name.replace('_', '-')}" for name, dotted in SIMULATE_OVERRIDES.items()}
    minutes = getattr(args, "battery_minutes", None)
    if minutes is not None:
        if not (math.isfinite(minutes) and minutes > 0):
            raise ConfigError(
                f"--battery-minutes = {minutes:g}: the hover endurance on a full battery must be a "
                "positive number of minutes"
            )
        overrides["vehicle_model.endurance_s"] = minutes * 60.0
        flags["vehicle_model.endurance_s"] = "--battery-minutes"
    cfg = load_config(args.config, overrides, flags)
    problem = planner_problem(cfg.planner.name, cfg.mission.mavs)
    if problem is not None:
        raise ConfigError(f"{problem} (--planner, --mavs)")
    spec = MissionSpec.from_config(cfg)
    runs, workers = cfg.simulation.runs, cfg.simulation.workers
    started = time.perf_counter()
    with progress_bar("simulating", total=runs * spec.steps) as advance:
        result = run_many(spec, runs, workers=workers, progress=advance)
    elapsed = time.perf_counter() - started
    summary = Summary(spec, result).as_dict()
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_summary(summary))
        print(
            f"{runs} run(s) x {spec.steps} steps in {elapsed:.2f} s with {workers} worker(s)", file=sys.stderr
        )
    return 0


def format_summary(s: dict) -> str:
    p = s["parameters"]
    lines = [
        (
            f"planner {s['planner']}: A={p['mavs']} MAVs, B={p['targets']} targets, alpha={p['alpha']}, "
            f"eps={p['depth']}, Gamma={p['steps']}, u={p['noise']}, start={p['start']}, seed={p['seed']}"
        ),
        f"  g        = {s['g']:.4f} +- {s['g_std']:.4f}   (Eq. 11, mean +- std over {s['runs']} run(s))",
        f"  Upsilon  = {s['upsilon']:.1f} +- {s['upsilon_std']:.1f}   (A-metric {s['a_metric']:.4f})",
        f"  Psi      = {s['psi']:.1f} +- {s['psi_std']:.1f}",
        f"  cost e   = {s['cost']:.1f} +- {s['cost_std']:.1f}",
        f"  a step lasts {s['mean_step_s']:.1f} s on average ({p['vehicle_model']})",
        "  observed target-steps by depth: "
        + ", ".join(f"d={d + 1}: {100 * x:.1f}%" for d, x in enumerate(s["depth_share"])),
    ]
    if "relief" in s:
        rel = s["relief"]
        swap = "never swapped" if rel["swap_s"] is None else f"swap {rel['swap_s']:g} s"
        low = s["lowest_battery_landed"]
        lines.append(
            f"  relief: battery {rel['battery_endurance_s'] / 60:g} min, {rel['spares']} spare(s), {swap}, reserve "
            f"{rel['battery_reserve']:.0%}: {s['battery_returns']:.1f} returns and {s['joins']:.1f} joins per run, "
            f"{s['mean_airborne']:.2f} of {p['mavs']} MAVs up per step, {s['mean_airborne_time']:.2f} over time "
            f"(fewest {s['min_airborne']})"
            + ("" if low is None else f", lowest battery at a landing {low:.0%}")
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcs", description="Multiscale multi-MAV ground control station")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_simulate(sub)
    add_experiments(sub)
    from gcs.demo import add_demo
    from gcs.evaluate import add_evaluate
    from gcs.replay import add_replay
    from gcs.serve import add_serve

    add_serve(sub)
    add_demo(sub)
    add_evaluate(sub)
    add_replay(sub)
    from gcs.keys import add_keygen, add_provision

    add_keygen(sub)
    add_provision(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_command("gcs", lambda: args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
