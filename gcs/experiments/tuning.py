"""How ``lookahead``'s horizon H and discount were chosen: a small grid on seeds the reports never use.

    .venv/bin/python -m gcs.experiments.tuning [--runs 30] [--seed 1000]

Each (H, discount) is scored by its mean g over a few settings of the planners experiment, on seed
1000 (the experiments report seed 0 unless told otherwise), so the defaults are not fitted to the
numbers they are later judged by.  The variants are registered under temporary names in this
process only.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import sys

import numpy as np

from gcs.experiments.grids import GridPoint
from gcs.experiments.runner import Base
from gcs.model.planners import PLANNERS
from gcs.model.planners.lookahead import LookaheadPlanner
from gcs.offline_mission import run_batch

HORIZONS = (1, 2, 3, 4)
DISCOUNTS = (0.5, 0.8, 1.0)
SETTINGS = ((3, 8, 0.1), (3, 8, 0.5), (5, 32, 0.5))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args()
    base = Base(runs=args.runs, steps=args.steps, seed=args.seed)
    print("H  discount  " + "  ".join(f"A={a},B={b},α={al}" for a, b, al in SETTINGS) + "   mean")
    for h, disc in itertools.product(HORIZONS, DISCOUNTS):
        if h == 1 and disc != DISCOUNTS[0]:
            continue  # the discount does not matter with one step
        name = f"lookahead-h{h}-d{disc}"
        PLANNERS[name] = functools.partial(LookaheadPlanner, horizon=h, discount=disc)
        scores = []
        for a, b, al in SETTINGS:
            spec = base.spec(GridPoint("paper", mavs=a, targets=b, alpha=al))
            spec = type(spec)(**{**spec.__dict__, "planner": name})
            scores.append(float(np.mean(run_batch(spec, range(args.runs)).g)))
        print(
            f"{h}  {disc:8.1f}  " + "  ".join(f"{s:13.4f}" for s in scores) + f"   {np.mean(scores):.4f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
