"""``report.md``: every claim of Section V beside the measured numbers and a computed verdict.

Nothing in the report is typed in: the verdicts come from ``claims`` and the numbers from the runs
just made.  The report says how it was made (command, runs, steps, seed) so that it can be redone.
"""

from __future__ import annotations

from pathlib import Path

from gcs.experiments import claims as cl
from gcs.experiments.markdown import planner_summary, table
from gcs.experiments.outcomes import ExperimentOutcome

MAX_DETAIL = 12  # checks listed per claim before the rest are summarised


def _measured(c: cl.Claim) -> str:
    if not c.tested:
        return "—"
    if len(c.checks) == 1:
        return c.checks[0].measured
    return f"{c.passed}/{len(c.checks)} checks pass"


def claim_table(claims: list[cl.Claim]) -> str:
    rows = [[c.key, c.figure, f"“{c.quote}”", c.criterion, _measured(c), f"**{c.verdict}**"] for c in claims]
    return table(["#", "figure", "claim (Section V)", "criterion", "measured", "verdict"], rows)


def claim_details(claims: list[cl.Claim]) -> str:
    parts = []
    for c in claims:
        if not c.tested:
            continue
        failing = [k for k in c.checks if not k.passed]
        passing = [k for k in c.checks if k.passed]
        shown = (failing + passing)[:MAX_DETAIL]
        rows = [[k.label, k.measured, "pass" if k.passed else "**fail**"] for k in shown]
        more = len(c.checks) - len(shown)
        note = (
            f"\n\n… and {more} more checks, all passing."
            if more and not failing[MAX_DETAIL:]
            else (f"\n\n… and {more} more checks." if more else "")
        )
        parts.append(
            f"### {c.key} ({c.figure}): {c.verdict}\n\n{c.criterion}\n\n"
            + table(["check", "measured", "result"], rows)
            + note
        )
    return "\n\n".join(parts)


def write_report(
    data: dict[str, ExperimentOutcome], path: Path, command: str, elapsed: float
) -> list[cl.Claim]:
    claims = cl.all_claims(data)
    first = next(iter(data.values())).outcomes[0]
    counts = {
        v: sum(c.verdict == v for c in claims) for v in ("holds", "partly", "does not hold", "not tested")
    }
    lines = [
        "# Section V of Khan, Rinner, Cavallaro, checked against our runs",
        "",
        (
            f"Made by `{command}` in {elapsed:.0f} s: {first.result.g.size} runs per setting, "
            f"Γ = {first.spec.steps} "
            f"steps, seed {first.spec.seed}.  Every number below is computed from the runs in the CSV files "
            "beside "
            "this report; every verdict is computed from those numbers by the criteria stated here."
        ),
        "",
        "## How a claim is judged",
        "",
        (
            "- *x is larger than y*: the 95% confidence interval (Student's t) of the mean paired difference "
            "over "
            "the same runs (same seeds, hence the same target tracks and sensor noise) lies above 0."
        ),
        (
            "- *x does not differ from y*: equivalence, the 95% CI of the paired difference lies inside "
            f"±{cl.MARGIN} "
            "(1% of the range of g)."
        ),
        (
            "- *g increases / decreases with B*: the sign of the least-squares slope of the mean g against "
            "log2 B "
            "(a slope within ±1e-9, a constant curve up to rounding, is no trend)."
        ),
        (
            '- Comparisons along a plotted curve ("always increases") use the sign of the mean paired difference '
            "between neighbouring grid points, as one reads the paper's curves."
        ),
        (
            "- Verdict: **holds** when every check passes, **partly** when some do, **does not hold** when "
            "none does."
        ),
        (
            "- Eq. 15 is printed with products over MAVs; we use the maximum, its only reading consistent with "
            "Eq. 5 and 9 (see `gcs/model/metrics.py`)."
        ),
        "",
        f"Tally: {counts['holds']} hold, {counts['partly']} partly, {counts['does not hold']} do not hold"
        + (f", {counts['not tested']} not tested" if counts["not tested"] else "")
        + ".",
        "",
        "## Claims",
        "",
        claim_table(claims),
        "",
        "## Checks behind each verdict",
        "",
        claim_details(claims),
        "",
    ]
    if "planners" in data:
        lines += [
            "## Beyond the paper: planners on the paper's own score",
            "",
            (
                "Every planner on the same seeds and tracks (see `planners.md` for every setting).  "
                "A setting counts "
                "as better (worse) when the 95% CI of the paired difference in g lies above (below) 0."
            ),
            "",
            planner_summary(data["planners"]),
            "",
        ]
    path.write_text("\n".join(lines))
    return claims
