"""Wall time of ``gcs experiments``: each experiment alone, then ``all`` (the 60-second target of issue 15).

Every measurement is a fresh ``gcs experiments`` process, exactly as a user runs it (interpreter
start, numba's cached kernels, the process pool, writing the files), into a scratch directory.
``all`` simulates the settings that experiments share once, so it takes less than the sum of the
experiments alone.

    .venv/bin/python bench/bench_experiments.py              # --runs 100, every experiment and all
    .venv/bin/python bench/bench_experiments.py --only all   # just the target
    .venv/bin/python bench/bench_experiments.py --only all --keep results   # ... and keep its outputs
    .venv/bin/python bench/bench_experiments.py --only all --dask 1,2        # ... and on Dask LocalClusters

``--dask 1,2`` also times ``all`` with ``--executor dask`` against a ``dask.distributed.LocalCluster``
of 1 and then 2 worker processes (one thread each, on 127.0.0.1), started here for the measurement,
and prints the speed-up of each against the first.

The timings are printed and written as JSON (default results/bench_experiments.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NAMES = ("fig5", "fig7", "fig8", "fig9", "fig10", "planners")
TARGET_SECONDS = 60.0


def measure(
    name: str,
    runs: int,
    steps: int | None,
    workers: int | None,
    keep: str | None = None,
    scheduler: str | None = None,
) -> float:
    with tempfile.TemporaryDirectory(prefix=f"bench-{name}-") as scratch:
        out = keep or scratch
        cmd = [sys.executable, "-m", "gcs.cli", "experiments", name, "--runs", str(runs), "--out", out]
        if steps is not None:
            cmd += ["--steps", str(steps)]
        if scheduler is not None:
            cmd += ["--executor", "dask", "--scheduler", scheduler]
        elif workers is not None:
            cmd += ["--workers", str(workers)]
        started = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - started


def measure_dask(workers: int, runs: int, steps: int | None) -> float:
    """``all`` with ``--executor dask`` against a fresh LocalCluster of ``workers`` processes."""
    from distributed import Client, LocalCluster

    with LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster, Client(cluster) as client:
        client.wait_for_workers(workers, timeout=120)
        return measure("all", runs, steps, None, scheduler=cluster.scheduler_address)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--steps", type=int, help="Gamma (default: the config's, 1000)")
    p.add_argument("--workers", type=int, help="default: one per CPU")
    p.add_argument("--only", choices=["each", "all", "both"], default="both")
    p.add_argument("--json", default="results/bench_experiments.json", help="where to write the timings")
    p.add_argument(
        "--keep", metavar="DIR", help="write the outputs of 'all' to DIR instead of a scratch directory"
    )
    p.add_argument("--dask", metavar="N,M", help="also time 'all' on Dask LocalClusters of these worker counts")
    args = p.parse_args()

    names = (NAMES if args.only in ("each", "both") else ()) + (
        ("all",) if args.only in ("all", "both") else ()
    )
    timings: dict[str, float] = {}
    for name in names:
        timings[name] = measure(
            name, args.runs, args.steps, args.workers, args.keep if name == "all" else None
        )
        print(f"{name:9s} {timings[name]:7.1f} s", flush=True)
    if "all" in timings:
        verdict = "within" if timings["all"] <= TARGET_SECONDS else "OVER"
        print(f"all: {timings['all']:.1f} s, {verdict} the {TARGET_SECONDS:.0f} s target")
    dask: dict[str, float] = {}
    for n in [int(x) for x in args.dask.split(",")] if args.dask else []:
        dask[str(n)] = measure_dask(n, args.runs, args.steps)
        first = dask[next(iter(dask))]
        print(f"all on Dask, {n} worker(s): {dask[str(n)]:7.1f} s  (speed-up {first / dask[str(n)]:.2f}x)", flush=True)
    if dask:
        timings.update({f"all-dask-{n}": t for n, t in dask.items()})
    record = {
        "runs": args.runs,
        "steps": args.steps or 1000,
        "workers": args.workers or len(os.sched_getaffinity(0)),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "seconds": timings,
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
