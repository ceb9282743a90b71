"""Per-step cost of the planner (literal Algorithm 1 vs fast) and of a whole simulation step.

    make bench            # or: .venv/bin/python bench/bench_step.py [--repeat N]

Everything is measured side by side in one run on this machine; quote the ratios, not the absolute
numbers (the machine is shared and noisy).  The literal planner is skipped where one step would
take longer than --literal-budget seconds (it is a test oracle, O(kappa * B) Python per MAV).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gcs.model.metrics import MetricsAccumulator
from gcs.model.planners import PlanningState, make_planner
from gcs.model.quadtree import QuadTree
from gcs.model.sensor import SensorDraws, SensorModel, coverage, detect, draw_sensor, occupancy
from gcs.model.tracker import BatchTracker, TrackerModel
from gcs.model.world import TargetModel, initial_states, step_states

CASES = [(3, 8, 5), (3, 8, 7), (16, 256, 7), (64, 1024, 8)]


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


def full_step_parts(a: int, b: int, eps: int, repeat: int) -> dict[str, float]:
    """Time each part of one offline step (R = 1) at the given size."""
    rng = np.random.default_rng(0)
    tree = QuadTree(eps=eps, length=4096.0, width=4096.0)
    tmodel = TargetModel(count=b, length=4096.0, width=4096.0)
    targets = initial_states(tmodel, rng)[None]
    nodes = rng.integers(tree.leaf_offset // 4, tree.kappa, size=(1, a))
    tracker = BatchTracker(TrackerModel(measurement_noise=1.0), 1, b, 4096.0, 4096.0)
    metrics = MetricsAccumulator(1, eps, 0.5, b)
    planner = make_planner("paper")
    model = SensorModel(noise=1.0)
    draws = SensorDraws.at({k: v[:, None] for k, v in draw_sensor(rng, model, 1, b, a).items()}, 0)
    guesses = rng.uniform(size=(1, b, 4, 2))
    noise = rng.standard_normal((1, b, 4))
    box: dict = {}

    def observe():
        box["occ"] = occupancy(tree, nodes)
        pos = targets[..., [0, 2]]
        box["cov"] = coverage(tree, box["occ"], pos[..., 0], pos[..., 1])
        box["meas"] = detect(tree, model, box["cov"], pos, nodes, draws)

    def score():
        metrics.add(box["cov"].best_depth, tree.node_depth[nodes])

    def track():
        tracker.predict()
        tracker.update_all(*box["meas"])
        box["beliefs"] = tracker.beliefs(tree, box["occ"], guesses)

    def plan():
        planner.plan(PlanningState(tree=tree, nodes=nodes, beliefs=box["beliefs"], alpha=0.5))

    def move():
        step_states(targets, noise, tmodel)

    observe(), score(), track()
    parts = {name: best_of(fn, repeat) for name, fn in
             [("sensor", observe), ("metrics", score), ("tracker", track), ("planner", plan), ("world", move)]}
    parts["total"] = sum(parts.values())
    return parts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--literal-budget", type=float, default=20.0)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    fast, literal = make_planner("paper"), make_planner("paper-literal")
    print("Per-step planning time, R = 1 run (median)\n")
    print(f"| (A, B, eps) | literal Algorithm 1 | fast | literal / fast |")
    print(f"|---|---|---|---|")
    for a, b, eps in CASES:
        state = planning_state(a, b, eps, rng)
        t_fast = best_of(lambda: fast.plan(state), args.repeat)
        kappa = state.tree.kappa
        estimate = kappa * (b + 3 * a) * 3e-6  # rough seconds per literal step on this machine
        if estimate > args.literal_budget:
            lit = f"skipped (~{estimate:.0f} s a step)"
            ratio = "-"
        else:
            t_lit = best_of(lambda: literal.plan(state), max(1, min(args.repeat, int(5 / max(estimate, 1e-3)))))
            lit, ratio = f"{t_lit * 1e3:.1f} ms", f"{t_lit / t_fast:,.0f}x"
        print(f"| ({a}, {b}, {eps}) | {lit} | {t_fast * 1e6:.0f} us | {ratio} |")
    print("\nWhole offline step at (A, B, eps) = (64, 1024, 8), R = 1 (median per part)\n")
    parts = full_step_parts(64, 1024, 8, args.repeat)
    print("| part | time |")
    print("|---|---|")
    for name, t in parts.items():
        print(f"| {name} | {t * 1e6:.0f} us |")


if __name__ == "__main__":
    main()
