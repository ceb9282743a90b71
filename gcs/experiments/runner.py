"""Run the missions of one or more experiments: locally (process pool) or on a Dask cluster.

The unit of work is a *task*: one mission setting (a ``MissionSpec``) and a contiguous chunk of its
run indices, simulated in lockstep by ``gcs.offline_mission.run_batch``.  Because run i under seed s
draws only from its own streams, a setting's results do not depend on how its runs are chunked, on
the number of workers or on the executor: local and Dask runs give the same numbers, bit for bit.

Identical settings requested by several experiments are simulated once.  Tasks are submitted
longest first (by a rough cost model), which keeps every worker busy until the end.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from gcs.config import load_config
from gcs.experiments.grids import GridPoint
from gcs.model.spec import MissionSpec
from gcs.offline_mission import BatchResult, run_batch
from vehicles.core.config import ConfigError

# Relative cost of one run-step of a planner, against the paper's (for scheduling only).
PLANNER_COST = {"lookahead": 3.0, "acmommt": 2.5, "optimal": 1.5, "marginal": 1.2}
MAX_CHUNK = 100  # runs stepped together in one task


@dataclass(frozen=True)
class Base:
    """What every point shares: the base config file, and the overrides of the command line."""

    config: str | Path | None = None
    runs: int = 100
    steps: int | None = None  # Gamma; None = the config's (1000 in config/paper.toml)
    seed: int | None = None  # None = the config's

    def spec(self, point: GridPoint) -> MissionSpec:
        overrides: dict[str, object] = dict(point.overrides())
        if self.steps is not None:
            overrides["mission.steps"] = self.steps
        if self.seed is not None:
            overrides["simulation.seed"] = self.seed
        config = self.config if self.config is not None else point.base
        cfg = load_config(config, overrides, {"mission.steps": "--steps", "simulation.seed": "--seed"})
        return MissionSpec.from_config(cfg)


@dataclass(frozen=True)
class Task:
    spec: MissionSpec
    runs: tuple[int, ...]
    keep_trace: bool

    @property
    def cost(self) -> float:
        """Rough wall time, arbitrary units: run-steps weighted by problem size and planner."""
        s = self.spec
        b, a = s.targets.count, s.mavs
        per_step = 1.0 + b / 8.0 + a * b / 64.0 + s.tree.kappa / 400.0
        return len(self.runs) * s.steps * per_step * PLANNER_COST.get(s.planner, 1.0)


def simulate_task(task: Task) -> BatchResult:
    """The function every worker runs (module level, so that it pickles by reference)."""
    return run_batch(task.spec, list(task.runs), keep_trace=task.keep_trace)


def plan_tasks(requests: Sequence[tuple[MissionSpec, bool]], runs: int, workers: int) -> list[Task]:
    """Deduplicated settings cut into chunks of runs, longest first."""
    trace: dict[MissionSpec, bool] = {}
    for spec, keep in requests:
        trace[spec] = trace.get(spec, False) or keep
    # Enough chunks to keep every worker busy even when there are few settings.
    pieces = max(1, math.ceil(4 * workers / max(1, len(trace)))) if workers > 1 else 1
    size = max(1, min(MAX_CHUNK, math.ceil(runs / pieces)))
    tasks = [
        Task(spec, tuple(range(i, min(i + size, runs))), keep)
        for spec, keep in trace.items()
        for i in range(0, runs, size)
    ]
    return sorted(tasks, key=lambda t: -t.cost)


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def local_executor(workers: int) -> Iterator[Executor | None]:
    """A process pool of ``workers``; None for one worker (tasks then run here, one after another)."""
    if workers <= 1:
        yield None
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        yield pool


@contextmanager
def dask_executor(address: str, timeout: float = 10.0) -> Iterator[Executor]:
    """A concurrent.futures view of the Dask cluster whose scheduler listens at ``address``."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
        raise ConfigError(f"--executor dask: dask.distributed is not installed ({exc})") from None
    try:
        client = Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach a Dask scheduler there ({exc})") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def execute(
    tasks: Sequence[Task],
    executor: Executor | None,
    progress: Callable[[int], None] | None = None,
) -> dict[MissionSpec, BatchResult]:
    """Run every task (here when ``executor`` is None); results per setting, runs in ascending order."""
    parts: dict[MissionSpec, list[tuple[int, BatchResult]]] = {}

    def done(task: Task, result: BatchResult) -> None:
        parts.setdefault(task.spec, []).append((task.runs[0], result))
        if progress is not None:
            progress(len(task.runs) * task.spec.steps)

    if executor is None:
        for task in tasks:
            done(task, simulate_task(task))
    else:
        futures = {executor.submit(simulate_task, t): t for t in tasks}
        for fut in as_completed(futures):
            done(futures[fut], fut.result())
    return {
        spec: BatchResult.concat([r for _, r in sorted(p, key=lambda x: x[0])]) for spec, p in parts.items()
    }


def total_run_steps(tasks: Sequence[Task]) -> int:
    return sum(len(t.runs) * t.spec.steps for t in tasks)
