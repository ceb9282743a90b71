"""``gcs experiments``: well-formed outputs at tiny sizes, computed verdicts, reproducibility."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib import image as mpimg
from offline_cli import PNG_MAGIC, RUNS, STEPS, run_cli, tiny

from gcs.experiments import claims as cl
from gcs.experiments.csvout import OUTPUTS, PARAMETERS
from gcs.experiments.grids import NAMES, GridPoint, build
from gcs.experiments.outcomes import ExperimentOutcome, SettingOutcome
from gcs.experiments.runner import Base
from gcs.experiments.stats import paired, slope
from gcs.offline_mission import BatchResult, run_batch

pytestmark = pytest.mark.unit


def check_csv(path: Path, settings: int, runs: int) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == settings * runs
    header = list(rows[0])
    # the columns a reader relies on, spelled here independently of gcs/experiments/csvout.py on purpose
    required = [
        "experiment",
        "planner",
        "mavs",
        "targets",
        "alpha",
        "depth",
        "steps",
        "noise",
        "start",
        "seed",
        "run",
        "g",
        "upsilon",
        "psi",
        "cost",
        "a_metric",
        "obs_d1",
        "unobserved",
    ]
    # and every parameter and outcome column the module declares
    for col in (*required, *PARAMETERS, *OUTPUTS):
        assert col in header, col
    for row in rows:
        assert row.keys() == set(header) and None not in row
        g = float(row["g"])
        assert 0.0 <= g <= 1.0
        assert 0.0 <= float(row["a_metric"]) <= 1.0
        depth = int(row["depth"])
        observed = sum(int(row[f"obs_d{d}"]) for d in range(1, depth + 1))
        assert observed + int(row["unobserved"]) == int(row["targets"]) * int(row["steps"])
        assert float(row["upsilon"]) == observed
    # every setting has runs 0..R-1
    by_setting: dict[tuple, list[int]] = {}
    for row in rows:
        key = tuple(row[c] for c in ("planner", "mavs", "targets", "alpha", "depth", "noise", "start"))
        by_setting.setdefault(key, []).append(int(row["run"]))
    assert len(by_setting) == settings
    assert all(sorted(v) == list(range(runs)) for v in by_setting.values())
    return rows


def check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_MAGIC
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert 150 <= h <= 600 and 300 <= w <= 1400, (h, w)
    assert img[..., :3].std() > 0.01  # something is drawn


def check_markdown(path: Path, name: str, settings: int) -> None:
    text = path.read_text()
    assert text.startswith(f"# {name}:")
    table_rows = [ln for ln in text.splitlines() if ln.startswith("|") and not ln.startswith("|---")]
    separators = [ln for ln in text.splitlines() if ln.startswith("|---")]
    assert separators, "no table"
    assert "±" in text
    # every table row has as many cells as its header
    for block in re.split(r"\n\s*\n", text):
        lines = [ln for ln in block.splitlines() if ln.startswith("|")]
        if lines:
            assert len({ln.count("|") for ln in lines}) == 1, block
    assert len(table_rows) - len(separators) >= min(settings, 6)


@pytest.mark.parametrize("name", NAMES)
def test_each_experiment_writes_well_formed_csv_png_and_markdown(name: str, tmp_path: Path) -> None:
    written = tiny(name, tmp_path)
    settings = len(build(name).points)
    expected = {f"{name}.csv", f"{name}.png", f"{name}.md"} | (
        {"fig9_trace.csv"} if name == "fig9" else set()
    )
    assert {p.name for p in written} == expected
    rows = check_csv(tmp_path / f"{name}.csv", settings, RUNS)
    assert {r["experiment"] for r in rows} == {name}
    check_png(tmp_path / f"{name}.png")
    check_markdown(tmp_path / f"{name}.md", name, settings)
    if name == "fig8":
        for r in rows:  # the fixed-z0 reading can only lower resolutions (eps <= eps_max)
            assert float(r["g_fixed_z0"]) <= float(r["g"]) + 1e-12
    if name == "fig9":
        with open(tmp_path / "fig9_trace.csv", newline="") as fh:
            trace = list(csv.DictReader(fh))
        assert len(trace) == 2 * STEPS and {t["start"] for t in trace} == {"root", "leaves"}
    if name == "planners":
        planners = {r["planner"] for r in rows}
        assert planners == {"paper", "marginal", "optimal", "lookahead", "acmommt", "random", "static-root"}
        assert {r["mavs"] for r in rows if r["planner"] == "optimal"} == {"3"}


def test_all_writes_every_file_and_a_computed_report(tmp_path: Path) -> None:
    code, stdout, _ = run_cli("experiments", "all", "--runs", "2", "--steps", "8", "--out", str(tmp_path))
    assert code == 0
    names = {Path(p).name for p in stdout.splitlines()}
    assert names == {f"{n}{s}" for n in NAMES for s in (".csv", ".png", ".md")} | {
        "fig9_trace.csv",
        "report.md",
    }
    report = (tmp_path / "report.md").read_text()
    claims = re.findall(
        r"^\| (\d+[a-z]) \| Fig\. .*\*\*(holds|partly|does not hold|not tested)\*\* \|$", report, re.MULTILINE
    )
    keys = [k for k, _ in claims]
    assert keys == [c.key for c in cl.all_claims({})]  # every claim, in order, with a verdict
    assert "not tested" not in {v for _, v in claims}
    assert "gcs experiments all --runs 2" in report
    assert "Beyond the paper" in report


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fig5", "--runs", "0"], "--runs = 0"),
        (["fig5", "--steps", "-3"], "--steps = -3"),
        (["fig5", "--executor", "dask"], "--scheduler"),
        (["fig5", "--scheduler", "tcp://127.0.0.1:1"], "--executor dask"),
        (["fig7", "--planner", "optimal"], "A = 5, 8"),
        (["fig5", "--planner", "paper", "--planner", "marginal"], "one planner"),
        (["fig5", "--seed", "-1"], "--seed"),
    ],
)
def test_bad_arguments_are_refused_in_one_line(argv: list[str], message: str, tmp_path: Path) -> None:
    code, _stdout, stderr = run_cli("experiments", *argv, "--out", str(tmp_path / "x"))
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert not (tmp_path / "x" / "fig5.csv").exists()


def test_planners_experiment_takes_a_subset(tmp_path: Path) -> None:
    tiny("planners", tmp_path, "--planner", "marginal")
    with open(tmp_path / "planners.csv", newline="") as fh:
        assert {r["planner"] for r in csv.DictReader(fh)} == {"paper", "marginal"}


# ------------------------------------------------------------------ statistics and readings
def test_paired_difference_and_its_interval() -> None:
    d = paired(np.array([3.0, 4.0, 5.0, 6.0]), np.array([1.0, 2.0, 3.0, 4.0]))
    assert d.mean == 2.0 and d.std == 0.0 and d.low == d.high == 2.0 and d.above_zero and d.wins == 4
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    d = paired(x, np.zeros(5))
    half = 2.7764451051977987 * np.std(x, ddof=1) / math.sqrt(5)  # t(0.975, 4)
    assert d.low == pytest.approx(3.0 - half) and d.high == pytest.approx(3.0 + half)
    assert paired(np.zeros(3), np.zeros(3)).within(0.01)
    assert not paired(np.array([0.0, 0.05]), np.zeros(2)).within(0.01)
    assert slope(np.array([1.0, 2.0, 3.0]), np.array([2.0, 4.0, 6.0])) == pytest.approx(2.0)


def test_fixed_z0_reading_rescales_psi_from_the_depth_counts() -> None:
    base = Base(runs=3, steps=30)
    for depth in (1, 3, 5):
        spec = base.spec(GridPoint(mavs=3, targets=8, alpha=0.1, depth=depth))
        o = SettingOutcome(GridPoint(depth=depth), spec, run_batch(spec, [0, 1, 2]))
        np.testing.assert_allclose(o.psi_reference(depth), o.result.psi)  # own depth: the core's Psi
        np.testing.assert_allclose(o.g_reference(depth), o.result.g)
        np.testing.assert_allclose(o.psi_reference(7), o.result.psi / 2 ** (7 - depth))  # all r scale alike


# ------------------------------------------------------------------ verdicts follow the data
def fake(
    point: GridPoint,
    g: list[float],
    cost: list[float] | None = None,
    trace: np.ndarray | None = None,
    depth_counts: np.ndarray | None = None,
) -> SettingOutcome:
    spec = Base(runs=len(g), steps=100).spec(point)
    n = len(g)
    counts = depth_counts if depth_counts is not None else np.tile([0, 0, 0, 0, 800], (n, 1))
    result = BatchResult(
        runs=np.arange(n),
        g=np.asarray(g, float),
        upsilon=counts.sum(axis=1).astype(float),
        psi=np.zeros(n),
        cost=np.asarray(cost if cost is not None else [0.0] * n, float),
        depth_counts=counts,
        g_trace=trace if trace is not None else np.zeros((n, 0)),
        mean_step_s=np.ones(n),
    )
    return SettingOutcome(point, spec, result)


def test_fig10_verdicts_are_computed_from_the_numbers() -> None:
    ex = build("fig10")
    rng = np.random.default_rng(0)
    g0 = 0.5 + 0.01 * rng.standard_normal(30)

    def data(shift_g: float, shift_e: float) -> dict[str, ExperimentOutcome]:
        outs = tuple(
            fake(
                p,
                list(g0 + (shift_g if p.noise else 0.0) + 1e-4 * rng.standard_normal(30)),
                cost=list(100 + (shift_e if p.noise else 0.0) + rng.standard_normal(30)),
            )
            for p in ex.points
        )
        return {"fig10": ExperimentOutcome(ex, outs)}

    same_g, more_cost = cl.fig10_claims(data(0.0, 50.0))
    assert same_g.verdict == "holds" and more_cost.verdict == "holds"
    worse_g, same_cost = cl.fig10_claims(data(-0.05, 0.0))
    assert worse_g.verdict == "does not hold" and same_cost.verdict == "does not hold"


def test_fig9_verdicts_are_computed_from_the_numbers() -> None:
    ex = build("fig9")
    t = np.arange(200)

    def data(gap_early: float, gap_late: float) -> dict[str, ExperimentOutcome]:
        base = 0.5 + 0.001 * np.random.default_rng(1).standard_normal((20, 200))
        leaves = base - np.where(t < 100, gap_early, gap_late)
        return {
            "fig9": ExperimentOutcome(
                ex, (fake(ex.points[0], [0.5] * 20, trace=base), fake(ex.points[1], [0.5] * 20, trace=leaves))
            )
        }

    early, late = cl.fig9_claims(data(0.2, 0.0))
    assert (early.verdict, late.verdict) == ("holds", "holds")
    early, late = cl.fig9_claims(data(-0.2, 0.1))
    assert (early.verdict, late.verdict) == ("does not hold", "does not hold")


def test_claims_without_their_experiment_are_not_tested() -> None:
    verdicts = {c.verdict for c in cl.all_claims({})}
    assert verdicts == {"not tested"}
    partly = cl.Claim(
        "x", "Fig. 0", "q", "c", (cl.ClaimCheck("a", "1", True), cl.ClaimCheck("b", "0", False))
    )
    assert partly.verdict == "partly" and partly.passed == 1
