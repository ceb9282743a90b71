"""One ``gcs experiments`` invocation: resolve the grids, run them, write every output file.

Kept apart from the argument parsing so that tests and the benchmark drive it directly.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path

from gcs.experiments import runner
from gcs.experiments.grids import NAMES, Experiment, GridPoint, build, compared_planners
from gcs.experiments.outcomes import ExperimentOutcome, collect
from gcs.model.planners.optimal import MAX_MAVS as OPTIMAL_MAX_MAVS
from gcs.model.spec import MissionSpec
from gcs.progress import progress_bar
from vehicles.core.config import ConfigError


def _out_dir(out: str) -> Path:
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    return path


def write_outputs(outcome: ExperimentOutcome, out: Path) -> list[Path]:
    """One experiment's NAME.csv, NAME.png and NAME.md (and fig9_trace.csv), in that order.

    Module level so that a local pool worker can run it: the figures are most of the time spent
    after the simulations, and the experiments' files are independent of each other.
    """
    from gcs.experiments.csvout import write_csv, write_trace_csv
    from gcs.experiments.figures import draw
    from gcs.experiments.markdown import write_markdown

    written: list[Path] = []
    for suffix, writer in ((".csv", write_csv), (".png", draw), (".md", write_markdown)):
        path = out / f"{outcome.name}{suffix}"
        writer(outcome, path)
        written.append(path)
    if outcome.name == "fig9":
        path = out / "fig9_trace.csv"
        write_trace_csv(outcome, path)
        written.append(path)
    return written


@dataclass
class Session:
    names: tuple[str, ...]
    out: Path
    base: runner.Base
    workers: int
    planner: str = "paper"
    compared: tuple[str, ...] = ()
    scheduler: str | None = None  # Dask scheduler address; None = local
    outcomes: dict[str, ExperimentOutcome] = field(default_factory=dict)
    settings: int = 0
    steps: int = 0

    @staticmethod
    def from_args(args: argparse.Namespace) -> Session:
        names = NAMES if args.name == "all" else (args.name,)
        chosen = args.planner or []
        figure_planner = chosen[0] if chosen and args.name != "planners" else "paper"
        try:
            compared = compared_planners(chosen if args.name in ("planners", "all") else None)
        except ValueError as exc:
            raise ConfigError(f"--planner: {exc}") from None
        return Session(
            names=names,
            out=_out_dir(args.out),
            base=runner.Base(config=args.config, runs=args.runs, steps=args.steps, seed=args.seed),
            workers=args.workers or runner.default_workers(),
            planner=figure_planner,
            compared=compared,
            scheduler=args.scheduler if args.executor == "dask" else None,
        )

    @property
    def executor_label(self) -> str:
        return f"dask at {self.scheduler}" if self.scheduler else f"{self.workers} local worker(s)"

    def experiments(self) -> list[Experiment]:
        exps = [build(n, self.planner, self.compared or compared_planners(None)) for n in self.names]
        for ex in exps:
            too_many = sorted(
                {p.mavs for p in ex.points if p.planner == "optimal" and (p.mavs or 0) > OPTIMAL_MAX_MAVS}
            )
            if too_many:
                raise ConfigError(
                    f"--planner optimal: {ex.name} has A = {', '.join(map(str, too_many))}, "
                    "but the exhaustive "
                    f"search supports A <= {OPTIMAL_MAX_MAVS}"
                )
        return exps

    def _executor(self) -> AbstractContextManager:
        if self.scheduler:
            return runner.dask_executor(self.scheduler)
        return runner.local_executor(self.workers)

    def run(self) -> list[Path]:
        """Simulate every setting of the chosen experiments and write their CSV, PNG and Markdown.

        With a local process pool the experiments' files are written by the pool's workers, side by
        side; otherwise (one worker, or Dask, whose workers may be other machines) here.
        """
        exps = self.experiments()
        specs: dict[GridPoint, MissionSpec] = {}
        requests: list[tuple[MissionSpec, bool]] = []
        for ex in exps:
            for p in ex.points:
                if p not in specs:
                    specs[p] = self.base.spec(p)
                requests.append((specs[p], ex.keep_trace))
        tasks = runner.plan_tasks(requests, self.base.runs, self.workers)
        self.settings = len({t.spec for t in tasks})
        self.steps = next(iter(specs.values())).steps
        label = f"{self.names[0] if len(self.names) == 1 else 'all'} ({self.settings} settings)"
        with self._executor() as executor, progress_bar(label, runner.total_run_steps(tasks)) as advance:
            results = runner.execute(tasks, executor, advance)
            for ex in exps:
                self.outcomes[ex.name] = collect(ex, specs, results)
            if isinstance(executor, ProcessPoolExecutor):
                futures = [executor.submit(write_outputs, o, self.out) for o in self.outcomes.values()]
                return [path for fut in futures for path in fut.result()]
        return [path for o in self.outcomes.values() for path in write_outputs(o, self.out)]

    def write_report(self, command: str, elapsed: float) -> Path:
        from gcs.experiments.report import write_report

        path = self.out / "report.md"
        write_report(self.outcomes, path, command, elapsed)
        return path
