"""Markdown tables of mean ± std over runs, one file per experiment (and the planners' findings).

Means and spreads are over runs (std with ddof = 1); paired differences are "x − y [95% CI]" over
the same runs, with win/tie/loss counts of the runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gcs.experiments.grids import FIG7_ALPHAS
from gcs.experiments.outcomes import FIRST_STEPS, ExperimentOutcome, SettingOutcome
from gcs.experiments.stats import Paired, paired, pm


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _setting(ex: ExperimentOutcome) -> str:
    s = ex.outcomes[0].spec
    return (
        f"{s.steps} steps (Γ), {ex.outcomes[0].result.g.size} runs per setting, seed {s.seed}, "
        f"region {s.tree.length:g} × {s.tree.width:g} m"
    )


def wtl(d: Paired) -> str:
    return f"{d.wins}/{d.ties}/{d.losses}"


def fig5(ex: ExperimentOutcome) -> str:
    eps = ex.max_depth
    header = ["α", "g", "Υ/(BΓ)", *[f"d = {d}" for d in range(1, eps + 1)]]
    rows = []
    for o in ex.outcomes:
        share = 100 * o.depth_share
        rows.append(
            [o.point.alpha, pm(o.result.g), pm(o.a_metric), *[pm(share[:, d], 1) + " %" for d in range(eps)]]
        )
    return (
        "Share of the observed target-steps made from each depth d (per run, then mean ± std).\n\n"
        + table(header, rows)
    )


def fig7(ex: ExperimentOutcome) -> str:
    parts = []
    bs = ex.values("targets")
    for al in [a for a in FIG7_ALPHAS if a in ex.values("alpha")]:
        rows = [
            [f"A = {a}", *[pm(ex.find(mavs=a, targets=b, alpha=al).result.g) for b in bs]]
            for a in ex.values("mavs")
        ]
        parts.append(f"**α = {al}**: g\n\n" + table(["", *[f"B = {b}" for b in bs]], rows))
    return "\n\n".join(parts)


def fig8(ex: ExperimentOutcome) -> str:
    alphas = ex.values("alpha")
    rows_a = [[e, *[pm(ex.find(alpha=al, depth=e).result.g) for al in alphas]] for e in ex.values("depth")]
    rows_b = [
        [e, *[pm(ex.find(alpha=al, depth=e).g_reference(ex.max_depth)) for al in alphas]]
        for e in ex.values("depth")
    ]
    header = ["ε", *[f"α = {al}" for al in alphas]]
    return (
        f"**(a) Eq. 13 reading**, r = 2^(d − ε) of each tree: g\n\n{table(header, rows_a)}\n\n"
        f"**(b) z0 fixed**, r = 2^(d − {ex.max_depth}): g\n\n{table(header, rows_b)}"
    )


def fig9(ex: ExperimentOutcome) -> str:
    root, leaves = ex.find(start="root"), ex.find(start="leaves")
    rows = [[o.point.start, pm(o.g_first), pm(o.g_second_half), pm(o.result.g)] for o in (root, leaves)]
    d1, d2 = paired(root.g_first, leaves.g_first), paired(root.g_second_half, leaves.g_second_half)
    diff = [["root − leaves", d1.text() + f" ({wtl(d1)})", d2.text() + f" ({wtl(d2)})", ""]]
    header = ["start", f"g_t, t < {FIRST_STEPS}", "g_t, second half", "g (whole mission)"]
    return (
        "Mean g_t (Eq. 15) per run over each window; paired difference with 95% CI and "
        "wins/ties/losses of the runs.\n\n" + table(header, rows + diff)
    )


def fig10(ex: ExperimentOutcome) -> str:
    base = ex.find(noise=0.0)
    rows = []
    for o in ex.outcomes:
        dg, de = paired(o.result.g, base.result.g), paired(o.result.cost, base.result.cost)
        rows.append([f"{o.point.noise:g}", pm(o.result.g), pm(o.result.cost, 1), dg.text(), de.text(1)])
    return table(["u", "g", "cost e", "g − g(u = 0) [95% CI]", "e − e(u = 0) [95% CI]"], rows)


def planner_rows(ex: ExperimentOutcome, mavs: int, targets: int) -> list[list[object]]:
    rows = []
    for al in ex.values("alpha"):
        ref = ex.find(planner="paper", mavs=mavs, targets=targets, alpha=al)
        for name in ex.values("planner"):
            try:
                o: SettingOutcome = ex.find(planner=name, mavs=mavs, targets=targets, alpha=al)
            except KeyError:
                continue
            d = paired(o.result.g, ref.result.g)
            rows.append(
                [
                    al,
                    f"`{name}`",
                    pm(o.result.g),
                    pm(o.a_metric),
                    pm(o.result.cost, 0),
                    "—" if name == "paper" else d.text(),
                    "—" if name == "paper" else wtl(d),
                ]
            )
    return rows


def planners(ex: ExperimentOutcome) -> str:
    teams = list(dict.fromkeys((o.point.mavs, o.point.targets) for o in ex.outcomes))
    header = ["α", "planner", "g", "Υ/(BΓ)", "cost e", "g − g(paper) [95% CI]", "runs won/tied/lost"]
    parts = [f"**A = {a}, B = {b}**\n\n" + table(header, planner_rows(ex, a, b)) for a, b in teams]
    return "\n\n".join(parts)


def planner_summary(ex: ExperimentOutcome) -> str:
    """Per planner: in how many settings it beats / matches / trails the paper's planner on g."""
    rows = []
    for name in [n for n in ex.values("planner") if n != "paper"]:
        better = worse = same = 0
        diffs = []
        for o in [o for o in ex.outcomes if o.point.planner == name]:
            ref = ex.find(planner="paper", mavs=o.point.mavs, targets=o.point.targets, alpha=o.point.alpha)
            d = paired(o.result.g, ref.result.g)
            diffs.append(d.mean)
            better += d.above_zero
            worse += d.below_zero
            same += not (d.above_zero or d.below_zero)
        rows.append(
            [
                f"`{name}`",
                len(diffs),
                better,
                same,
                worse,
                f"{np.mean(diffs):+.4f}",
                f"{min(diffs):+.4f} … {max(diffs):+.4f}",
            ]
        )
    return table(
        [
            "planner",
            "settings",
            "better than paper",
            "no significant difference",
            "worse than paper",
            "mean Δg",
            "range of Δg",
        ],
        rows,
    )


def relief(ex: ExperimentOutcome) -> str:
    """Per endurance and spares: g against the constant-A run (paired), the MAVs up, returns and joins."""
    ref = ex.find(endurance_s=None)
    rows = [
        [
            "—",
            "—",
            pm(ref.result.g),
            "—",
            f"{ref.spec.mavs}",
            f"{ref.spec.mavs}",
            ref.spec.mavs,
            "0",
            "0",
            "—",
        ]
    ]
    for o in [o for o in ex.outcomes if o.point.endurance_s is not None]:
        rel = o.result.relief
        landed = rel.lowest_landing[~np.isnan(rel.lowest_landing)]
        rows.append(
            [
                f"{o.point.endurance_s / 60:g}",
                o.point.spares,
                pm(o.result.g),
                paired(o.result.g, ref.result.g).text(),
                pm(rel.mean_airborne, 2),
                pm(rel.mean_airborne_time, 2),
                int(rel.min_airborne.min()),
                f"{rel.returns.mean():.1f}",
                f"{rel.joins.mean():.1f}",
                f"{100 * landed.min():.0f} %" if landed.size else "—",
            ]
        )
    header = [
        "battery (min)",
        "spares",
        "g",
        "g − g(A constant) [95% CI]",
        "MAVs up (mean over steps)",
        "MAVs up (over time)",
        "fewest up",
        "returns per run",
        "joins per run",
        "lowest battery landed",
    ]
    return (
        f"A = {ref.spec.mavs} slots, the first row without batteries.  Paired differences over the same runs "
        "(same seeds: the same tracks and noise).\n\n" + table(header, rows)
    )


BODY = {
    "fig5": fig5,
    "fig7": fig7,
    "fig8": fig8,
    "fig9": fig9,
    "fig10": fig10,
    "planners": planners,
    "relief": relief,
}


def write_markdown(ex: ExperimentOutcome, path: Path) -> None:
    lines = [f"# {ex.name}: {ex.experiment.title}", "", _setting(ex) + ".", ""]
    lines += [f"- {n}" for n in ex.experiment.notes] + ([""] if ex.experiment.notes else [])
    lines += [BODY[ex.name](ex), ""]
    if ex.name == "planners":
        lines += [
            "## Summary against the paper's planner",
            "",
            (
                "A setting counts as better (worse) when the 95% CI of the paired difference in g lies above "
                "(below) 0."
            ),
            "",
            planner_summary(ex),
            "",
        ]
    path.write_text("\n".join(lines))
