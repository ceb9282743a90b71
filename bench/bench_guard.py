"""Bench: the safety layer's per-tick work (``guard`` and the separation monitor), code trees side by side.

Every setpoint of ``gcs serve`` passes :func:`gcs.safety.layer.guard` at every safety tick, and the
monitor reads every tick's measured positions, so at a few hundred vehicles their cost is a share of
the GCS's CPU; at three vehicles it is most of the stateful safety test's.  For each fleet size the
vehicles stand on a spread grid (4 m apart, three altitude layers) and each is proposed a short move;
a few pairs are proposed into each other, so the layer holds some (more than one round).  The number
is the median wall time of one ``guard`` call and of one ``observe`` call, in microseconds.

Each tree runs in its own process with ``PYTHONPATH`` set to it, alternately, ``--rounds`` times:

    git worktree add /tmp/before <commit>
    .venv/bin/python bench/bench_guard.py --trees /tmp/before /work/main [--sizes 3 50 200 500]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from gcs.safety import Envelope, SeparationMonitor, guard

sizes, repeats = json.loads(sys.argv[1]), int(sys.argv[2])
env = Envelope.of(360.0, 360.0, 10.0, 5.0, 120.0)
out = {}
for n in sizes:
    rng = np.random.default_rng(n)
    side = int(np.ceil(np.sqrt(n)))
    k = np.arange(n)
    measured = np.stack([20.0 + 4.0 * (k % side), 20.0 + 4.0 * (k // side), 30.0 + 2.5 * (k % 3)], axis=1)
    proposed = measured + rng.normal(0.0, 1.0, size=(n, 3))
    for i in range(0, n - 1, 10):  # some proposed into their neighbour's spot: holds, another round
        proposed[i] = measured[i + 1]
    monitor = SeparationMonitor(1.2)
    guard(measured, proposed, 1.2, env)  # warm-up (a compiled tree compiles or loads here)
    monitor.observe(0.0, list(range(n)), measured)
    g, m = [], []
    for r in range(repeats):
        t = time.perf_counter()
        guard(measured, proposed, 1.2, env)
        g.append(time.perf_counter() - t)
        t = time.perf_counter()
        monitor.observe(r + 1.0, list(range(n)), measured)
        m.append(time.perf_counter() - t)
    out[n] = {"guard_us": 1e6 * float(np.median(g)), "monitor_us": 1e6 * float(np.median(m))}
print(json.dumps(out))
"""


def measure(tree: Path, sizes: list[int], repeats: int) -> dict[str, dict[str, float]]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(sizes), str(repeats)],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", type=Path, nargs="+", default=[Path(__file__).resolve().parent.parent])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 50, 200, 500])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    runs: dict[Path, list[dict]] = {t: [] for t in args.trees}
    for _ in range(args.rounds):
        for tree in args.trees:  # alternately: the machine's noise falls on both
            runs[tree].append(measure(tree, args.sizes, args.repeats))
    print("| vehicles | " + " | ".join(f"guard / monitor ({t.name})" for t in args.trees) + " |")
    print("|---|" + "---|" * len(args.trees))
    for n in args.sizes:
        cells = []
        for tree in args.trees:
            g = statistics.median(r[str(n)]["guard_us"] for r in runs[tree])
            m = statistics.median(r[str(n)]["monitor_us"] for r in runs[tree])
            cells.append(f"{g:.0f} / {m:.0f} us")
        print(f"| {n} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
