"""Wall time of ``gcs experiments``: each experiment alone, then ``all`` (the 60-second target).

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

The timings are printed as a Markdown table (wall time, the CPU time of the command and all its
worker processes, the load average before and after) under a line naming the machine, and written
as JSON (default results/bench_experiments.json).  The default executor is the local process pool,
one worker per CPU the process may run on (2 here).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from machine import load, machine

NAMES = ("fig5", "fig7", "fig8", "fig9", "fig10", "planners")
TARGET_SECONDS = 60.0


@dataclass(frozen=True)
class Timing:
    wall: float  # seconds
    cpu: float  # user + system seconds of the command and every process it waited for
    load_before: str
    load_after: str


def measure(
    name: str,
    runs: int,
    steps: int | None,
    workers: int | None,
    keep: str | None = None,
    scheduler: str | None = None,
) -> Timing:
    with tempfile.TemporaryDirectory(prefix=f"bench-{name}-") as scratch:
        out = keep or scratch
        cmd = [sys.executable, "-m", "gcs.cli", "experiments", name, "--runs", str(runs), "--out", out]
        if steps is not None:
            cmd += ["--steps", str(steps)]
        if scheduler is not None:
            cmd += ["--executor", "dask", "--scheduler", scheduler]
        elif workers is not None:
            cmd += ["--workers", str(workers)]
        before, load_before = resource.getrusage(resource.RUSAGE_CHILDREN), load()
        started = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        return Timing(wall, cpu, load_before, load())


def measure_dask(workers: int, runs: int, steps: int | None) -> Timing:
    """``all`` with ``--executor dask`` against a fresh LocalCluster of ``workers`` processes."""
    from distributed import Client, LocalCluster

    before = resource.getrusage(resource.RUSAGE_CHILDREN)  # the cluster's processes are ours: count them
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        client.wait_for_workers(workers, timeout=120)
        t = measure("all", runs, steps, None, scheduler=cluster.scheduler_address)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers are reaped once the cluster closes
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Timing(t.wall, cpu, t.load_before, t.load_after)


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
    p.add_argument(
        "--dask", metavar="N,M", help="also time 'all' on Dask LocalClusters of these worker counts"
    )
    args = p.parse_args()

    names = (NAMES if args.only in ("each", "both") else ()) + (
        ("all",) if args.only in ("all", "both") else ()
    )
    print(f"`gcs experiments NAME --runs {args.runs}`, each a fresh process ({machine()})\n", flush=True)
    print("| command | wall | CPU (all its processes) | load average before; after |")
    print("|---|---|---|---|")
    where = (
        f"{args.workers} local worker(s)" if args.workers else "local pool, one worker per CPU (the default)"
    )
    timings: dict[str, Timing] = {}

    def row(label: str, t: Timing, note: str = "") -> None:
        print(
            f"| {label} | {t.wall:.1f} s{note} | {t.cpu:.1f} s | {t.load_before}; {t.load_after} |",
            flush=True,
        )

    for name in names:
        timings[name] = measure(
            name, args.runs, args.steps, args.workers, args.keep if name == "all" else None
        )
        row(f"`{name}`, {where}", timings[name])
    dask: dict[str, Timing] = {}
    for n in [int(x) for x in args.dask.split(",")] if args.dask else []:
        dask[str(n)] = measure_dask(n, args.runs, args.steps)
        first = dask[next(iter(dask))].wall
        row(
            f"`all`, Dask LocalCluster of {n} worker(s)",
            dask[str(n)],
            f" (speed-up {first / dask[str(n)].wall:.2f}x)",
        )
    if "all" in timings:
        verdict = "within" if timings["all"].wall <= TARGET_SECONDS else "OVER"
        print(f"\n`all`: {timings['all'].wall:.1f} s wall, {verdict} the {TARGET_SECONDS:.0f} s target")
    timings.update({f"all-dask-{n}": t for n, t in dask.items()})
    record = {
        "runs": args.runs,
        "steps": args.steps or 1000,
        "workers": args.workers or len(os.sched_getaffinity(0)),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "timings": {name: asdict(t) for name, t in timings.items()},
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"\n(written to {path})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
