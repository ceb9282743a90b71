"""CPU time of every setting of ``gcs experiments all``, in this process, grouped by planner and team.

Where the experiments' time goes, without the process pool, the files or the figures: each of the
154 settings is simulated here with 100 runs (``--runs``) for ``--steps`` steps after a small
warm-up, its CPU time (``time.process_time``) scaled to Gamma = 1000 (fewer steps overstate the
per-batch costs, such as creating the streams, by the scale factor), and the groups printed
largest first.  Run it with another checkout on ``PYTHONPATH`` to compare two versions of the core
the same way.

    PYTHONPATH=$PWD .venv/bin/python bench/bench_settings_cpu.py [--steps 1000] [--top 15]
"""

from __future__ import annotations

import argparse
import collections
import os
import time

from gcs.experiments import grids
from gcs.experiments.runner import Base, plan_tasks
from gcs.offline_mission import run_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000, help="steps simulated per setting (scaled to 1000)")
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()
    base = Base(runs=args.runs, steps=args.steps)
    requests = [(base.spec(p), e.keep_trace) for e in (grids.build(n) for n in grids.NAMES) for p in e.points]
    cost: collections.Counter = collections.Counter()
    count: collections.Counter = collections.Counter()
    scale = 1000 / args.steps
    for task in plan_tasks(requests, args.runs, 1):
        run_batch(task.spec, list(task.runs[:2]))  # warm-up (numba's cache, first-call costs)
        started = time.process_time()
        run_batch(task.spec, list(task.runs), keep_trace=task.keep_trace)
        key = (task.spec.planner, task.spec.mavs, task.spec.targets.count)
        cost[key] += (time.process_time() - started) * scale
        count[key] += 1
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"CPU of the simulations of `gcs experiments all --runs {args.runs}` (Gamma = 1000), "
        f"one process: {sum(cost.values()):.1f} s (load average {load})\n"
    )
    print("| planner, (A, B) | settings | CPU |")
    print("|---|---|---|")
    for (planner, a, b), seconds in cost.most_common(args.top):
        print(f"| {planner}, ({a}, {b}) | {count[planner, a, b]} | {seconds:.1f} s |")
    rest = sum(cost.values()) - sum(s for _, s in cost.most_common(args.top))
    print(
        f"| everything else | {sum(count.values()) - sum(count[k] for k, _ in cost.most_common(args.top))} "
        f"| {rest:.1f} s |"
    )


if __name__ == "__main__":
    main()
