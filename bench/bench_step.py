"""Per-step cost of the planner (literal Algorithm 1 vs fast) and of a whole offline step, ours vs plain numpy.

    make bench            # or: .venv/bin/python bench/bench_step.py [--repeat N] [--pairs N]

Everything is measured side by side in one run on this machine; quote the ratios, not the absolute
numbers (the machine is shared and noisy).  The literal planner is skipped where one step would
take longer than --literal-budget seconds (it is a test oracle, O(kappa * B) Python per MAV).

The whole step is measured the way a user gets it: ``gcs simulate --json --mavs 64 --targets 1024
--depth 8 --runs 1`` as a fresh process, its per-step cost the difference of a long and a short
run divided by the difference of their steps (start-up, imports and numba's cache loading cancel);
the plain-numpy step (``bench/numpy_step.py``, the same missions on the same draws) is timed the
same way, in turn with ours, pair after pair; the minimum over pairs is quoted.  Then a profile of
our step's top entries, in-process.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from machine import machine

from gcs.config import load_config
from gcs.model.planners import PlanningState, make_planner
from gcs.model.spec import MissionSpec
from gcs.offline_mission import run_batch
from vehicles.core.quadtree import QuadTree

CASES = [(3, 8, 5), (3, 8, 7), (16, 256, 7), (64, 1024, 8)]
STEP_SIZE = (64, 1024, 8)
HERE = Path(__file__).resolve().parent


def best_of(fn, repeat: int) -> float:
    """Median of per-call wall times (seconds), after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def planning_state(a: int, b: int, eps: int, rng: np.random.Generator) -> PlanningState:
    tree = QuadTree(eps=eps, length=4096.0, width=4096.0)
    nodes = rng.integers(0, tree.kappa, size=(1, a))
    beliefs = rng.uniform(0, 4096.0, size=(1, b, 2))
    return PlanningState(tree=tree, nodes=nodes, beliefs=beliefs, alpha=0.5)


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one fresh process, its output discarded."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    elapsed = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return elapsed, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def step_commands(steps: int) -> dict[str, list[str]]:
    a, b, eps = STEP_SIZE
    size = ["--mavs", str(a), "--targets", str(b), "--depth", str(eps)]
    return {
        "ours": [
            sys.executable,
            "-m",
            "gcs.cli",
            "simulate",
            "--json",
            *size,
            "--runs",
            "1",
            "--steps",
            str(steps),
        ],
        "numpy": [sys.executable, str(HERE / "numpy_step.py"), *size, "--steps", str(steps)],
    }


def per_step_side_by_side(short: int, long: dict[str, int], pairs: int) -> dict[str, dict[str, list[float]]]:
    """Per-step wall and CPU seconds of ours and of plain numpy: (long - short run) / (long - short
    steps), pair after pair, the two implementations in turn."""
    for cmd in step_commands(short).values():  # warm-up: numba compiles or loads its cache
        timed(cmd)
    out: dict[str, dict[str, list[float]]] = {name: {"wall": [], "cpu": []} for name in long}
    for _ in range(pairs):
        for name, steps in long.items():
            w0, c0 = timed(step_commands(short)[name])
            w1, c1 = timed(step_commands(steps)[name])
            out[name]["wall"].append((w1 - w0) / (steps - short))
            out[name]["cpu"].append((c1 - c0) / (steps - short))
    return out


def profile_top(steps: int, top: int) -> str:
    """cProfile of our step at STEP_SIZE (one run, in-process, after a warm-up), top entries by own time."""
    a, b, eps = STEP_SIZE
    spec = MissionSpec.from_config(
        load_config(None, {"mission.mavs": a, "targets.count": b, "tree.depth": eps, "mission.steps": steps})
    )
    run_batch(spec, [0])
    prof = cProfile.Profile()
    prof.runcall(run_batch, spec, [0])
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(top)
    lines = [ln for ln in text.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    return "\n".join(lines[start : start + top + 1]).replace(str(HERE.parent) + "/", "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--literal-budget", type=float, default=20.0)
    ap.add_argument("--skip-planner", action="store_true", help="only the whole-step table")
    ap.add_argument("--pairs", type=int, default=3, help="long/short pairs per implementation")
    ap.add_argument("--short", type=int, default=50, help="steps of the short run")
    ap.add_argument(
        "--long", type=int, default=10050, help="steps of our long run (start-up varies by 0.3 s)"
    )
    ap.add_argument("--long-numpy", type=int, default=2050, help="steps of plain numpy's long run")
    ap.add_argument("--top", type=int, default=8, help="profile entries shown")
    args = ap.parse_args()
    if not args.skip_planner:
        planner_table(args)
    whole_step_table(args)


def planner_table(args: argparse.Namespace) -> None:
    rng = np.random.default_rng(1)
    fast, literal = make_planner("paper"), make_planner("paper-literal")
    print(f"Per-step planning time, R = 1 run (median; {machine()})\n")
    print("| (A, B, eps) | literal Algorithm 1 | fast | literal / fast |")
    print("|---|---|---|---|")
    for a, b, eps in CASES:
        state = planning_state(a, b, eps, rng)
        t_fast = best_of(lambda: fast.plan(state), args.repeat)  # noqa: B023 - called in this iteration
        kappa = state.tree.kappa
        estimate = kappa * (b + 3 * a) * 3e-6  # rough seconds per literal step on this machine
        if estimate > args.literal_budget:
            lit = f"skipped (~{estimate:.0f} s a step)"
            ratio = "-"
        else:
            t_lit = best_of(
                lambda: literal.plan(state),  # noqa: B023 - called in this iteration
                max(1, min(args.repeat, int(5 / max(estimate, 1e-3)))),
            )
            lit, ratio = f"{t_lit * 1e3:.1f} ms", f"{t_lit / t_fast:,.0f}x"
        print(f"| ({a}, {b}, {eps}) | {lit} | {t_fast * 1e6:.0f} us | {ratio} |")


def whole_step_table(args: argparse.Namespace) -> None:
    a, b, eps = STEP_SIZE
    long = {"ours": args.long, "numpy": args.long_numpy}
    print(f"\nWhole offline step at (A, B, eps) = ({a}, {b}, {eps}), one run, as `gcs simulate` gives it")
    print(
        f"(run of {args.long} (ours) or {args.long_numpy} (numpy) steps minus a run of {args.short}, "
        f"{args.pairs} pairs, in turn; {machine()})\n"
    )
    per = per_step_side_by_side(args.short, long, args.pairs)
    ours, ref = min(per["ours"]["wall"]), min(per["numpy"]["wall"])
    ours_cpu, ref_cpu = min(per["ours"]["cpu"]), min(per["numpy"]["cpu"])
    print(
        "| step | wall per step (min of pairs) | wall (median) | CPU per step (min) | ours / plain numpy (wall, CPU) |"
    )
    print("|---|---|---|---|---|")
    print(
        f"| ours (`gcs simulate`) | {ours * 1e3:.3f} ms | {np.median(per['ours']['wall']) * 1e3:.3f} ms | "
        f"{ours_cpu * 1e3:.3f} ms | {ours / ref:.2f}x, {ours_cpu / ref_cpu:.2f}x |"
    )
    print(
        f"| plain numpy (`bench/numpy_step.py`) | {ref * 1e3:.3f} ms | {np.median(per['numpy']['wall']) * 1e3:.3f} ms"
        f" | {ref_cpu * 1e3:.3f} ms | 1 |"
    )
    verdict = "within" if ours <= 0.25e-3 and ours / ref <= 0.2 else "OVER"
    print(f"\ntarget <= 0.25 ms and <= 0.2x plain numpy: {verdict}")
    print("\nProfile of our step (2050 steps, in-process), top entries by own time:\n")
    print("```")
    print(profile_top(2050, args.top))
    print("```")


if __name__ == "__main__":
    main()
