"""``gcs experiments NAME``: reproduce a figure of Section V (or all of them, with ``report.md``).

Per experiment NAME, DIR receives NAME.csv (one row per run), NAME.png (the figure) and NAME.md
(mean ± std tables); fig9 also writes fig9_trace.csv (g_t per step).  ``all`` runs every experiment,
simulating settings they share once, and writes report.md with the computed verdicts.  ``relief`` (beyond
the paper, not part of ``all``): g against spares and battery endurance on the demo field.

Bad arguments are refused before anything runs (exit 2, one line).
"""

from __future__ import annotations

import argparse
import sys
import time

from gcs.experiments.grids import EXTRA_NAMES, NAMES
from gcs.model.planners import PLANNERS
from vehicles.core.config import ConfigError


def add_experiments(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiments",
        help="reproduce the paper's Section V figures (CSV, PNG, Markdown) and check its claims",
        description="Reproduce Fig. 5, 7, 8, 9, 10 of the paper and compare planners; 'all' adds report.md.",
    )
    p.add_argument(
        "name",
        choices=[*NAMES, *EXTRA_NAMES, "all"],
        help="experiment to run (relief: g against spares and battery endurance, not part of all)",
    )
    p.add_argument(
        "--runs", type=int, default=100, help="Monte Carlo runs per setting (default 100, as the paper)"
    )
    p.add_argument("--workers", type=int, help="local worker processes (default: one per CPU)")
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--seed", type=int, help="base seed (default: the config's simulation.seed)")
    p.add_argument(
        "--steps", type=int, help="Gamma, steps per mission (default: the config's, 1000; relief: 300)"
    )
    p.add_argument("--config", help="base TOML config (default config/paper.toml)")
    p.add_argument(
        "--planner",
        action="append",
        choices=sorted(PLANNERS),
        help="planner of the figure experiments (default paper); for 'planners', repeat to choose "
        "the planners "
        "compared with the paper's (default: all)",
    )
    p.add_argument(
        "--executor", choices=["local", "dask"], default="local", help="where the runs go (default local)"
    )
    p.add_argument(
        "--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (with --executor dask)"
    )
    p.set_defaults(handler=cmd_experiments)


def _validate(args: argparse.Namespace) -> None:
    for flag in ("runs", "workers", "steps"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise ConfigError(f"--{flag} = {value}: must be at least 1")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed = {args.seed}: must be non-negative")
    if args.executor == "dask" and not args.scheduler:
        raise ConfigError("--executor dask needs --scheduler ADDR (the Dask scheduler's address)")
    if args.scheduler and args.executor != "dask":
        raise ConfigError("--scheduler is only used with --executor dask")
    figures = [n for n in (NAMES if args.name == "all" else (args.name,)) if n != "planners"]
    if figures and args.planner and len(args.planner) > 1 and args.name != "planners":
        raise ConfigError(
            f"--planner given {len(args.planner)} times: the figure experiments take one planner"
        )


def command_line(args: argparse.Namespace) -> str:
    """The canonical command that reproduces this run (for report.md)."""
    parts = ["gcs experiments", args.name, f"--runs {args.runs}", f"--out {args.out}"]
    for flag in ("seed", "steps", "config"):
        if getattr(args, flag) is not None:
            parts.append(f"--{flag} {getattr(args, flag)}")
    parts += [f"--planner {p}" for p in args.planner or []]
    if args.executor == "dask":
        parts.append(f"--executor dask --scheduler {args.scheduler}")
    return " ".join(parts)


def cmd_experiments(args: argparse.Namespace) -> int:
    _validate(args)
    from gcs.experiments.session import Session

    session = Session.from_args(args)
    started = time.perf_counter()
    written = session.run()
    elapsed = time.perf_counter() - started
    if args.name == "all":
        written.append(session.write_report(command_line(args), elapsed))
    for path in written:
        print(path)
    print(
        f"{session.settings} setting(s) x {args.runs} run(s) x {session.steps} steps in {elapsed:.1f} s "
        f"({session.executor_label})",
        file=sys.stderr,
    )
    return 0
