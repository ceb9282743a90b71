"""Every claim of the paper's Section V as an explicit, testable criterion, judged on the data.

A claim is a quotation, a criterion written before looking at any number, and one or more checks
computed from the runs.  The verdict follows from the checks alone:

* **holds** -- every check passes;
* **partly** -- some but not all pass;
* **does not hold** -- none passes;
* **not tested** -- the experiment it needs was not run.

Conventions used by the criteria (all stated again in ``report.md``):

* *x is larger than y*: the mean paired difference over runs (same seeds, so the same target tracks)
  has its whole 95% confidence interval above 0.
* *x does not differ from y*: equivalence -- the 95% confidence interval of the paired difference
  lies inside +-MARGIN (0.01 on the scale of g, i.e. 1% of g's range [0, 1]).
* *trend of g in B*: the sign of the least-squares slope of the mean g against log2 B (|slope| <= 1e-9,
  a constant curve up to rounding, is no trend).
* Comparisons along a curve of means (fig7's "always increases", "decreases") use the mean paired
  difference between neighbouring points, as the paper's plotted curves do.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs.experiments.grids import FIG7_ALPHAS, FIG7_MAVS, FIG7_TARGETS, FIG8_ALPHAS, FIG10_NOISE
from gcs.experiments.outcomes import FIRST_STEPS, ExperimentOutcome
from gcs.experiments.stats import paired, slope

MARGIN = 0.01
FLAT = 1e-9  # a slope this small is rounding noise of a constant curve, not a trend
SMALL_ALPHA, LARGE_ALPHA = min(FIG7_ALPHAS), max(FIG7_ALPHAS)
SMALL_A, LARGE_A = min(FIG7_MAVS), max(FIG7_MAVS)
ALL_OBSERVED = 0.95  # fig5b "all the targets are observed": at least 95% of target-steps
HIGH_RESOLUTION = 0.5  # fig5b "at high resolution": at least half of the observations at d = eps


@dataclass(frozen=True)
class ClaimCheck:
    label: str
    measured: str
    passed: bool


@dataclass(frozen=True)
class Claim:
    key: str
    figure: str
    quote: str
    criterion: str
    checks: tuple[ClaimCheck, ...]
    tested: bool = True

    @property
    def passed(self) -> int:
        return sum(c.passed for c in self.checks)

    @property
    def verdict(self) -> str:
        if not self.tested or not self.checks:
            return "not tested"
        if self.passed == len(self.checks):
            return "holds"
        return "partly" if self.passed else "does not hold"


Data = dict[str, ExperimentOutcome]


def _claim(
    key: str,
    figure: str,
    quote: str,
    criterion: str,
    needs: str,
    data: Data,
    checks: Callable[[ExperimentOutcome], list[ClaimCheck]],
) -> Claim:
    if needs not in data:
        return Claim(key, figure, quote, criterion, (), tested=False)
    return Claim(key, figure, quote, criterion, tuple(checks(data[needs])))


def _f(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}f}"


# ------------------------------------------------------------------------------------------- fig5
def fig5_claims(data: Data) -> list[Claim]:
    def more_observed(ex: ExperimentOutcome) -> list[ClaimCheck]:
        d = paired(ex.find(alpha=0.9).a_metric, ex.find(alpha=0.1).a_metric)
        return [ClaimCheck("Υ/(BΓ) at α = 0.9 minus at α = 0.1", d.text(), d.above_zero)]

    def coarser(ex: ExperimentOutcome) -> list[ClaimCheck]:
        d = paired(ex.find(alpha=0.1).mean_depth, ex.find(alpha=0.9).mean_depth)
        return [ClaimCheck("mean observation depth at α = 0.1 minus at α = 0.9", d.text(3), d.above_zero)]

    def leaves(ex: ExperimentOutcome) -> list[ClaimCheck]:
        lo, hi = ex.find(alpha=0.1), ex.find(alpha=0.9)
        eps = lo.spec.tree.eps
        share_lo = lo.result.depth_counts.sum(axis=0) / max(1, lo.result.depth_counts.sum())
        share_hi = hi.result.depth_counts.sum(axis=0) / max(1, hi.result.depth_counts.sum())
        modal = int(np.argmax(share_lo)) + 1
        return [
            ClaimCheck(
                f"most observations at α = 0.1 are made from the leaves (d = {eps})",
                f"modal depth {modal}, share at d = {eps}: {100 * share_lo[-1]:.1f}%",
                modal == eps,
            ),
            ClaimCheck(
                f"share at d = {eps} is larger at α = 0.1 than at α = 0.9",
                f"{100 * share_lo[-1]:.1f}% vs {100 * share_hi[-1]:.1f}%",
                share_lo[-1] > share_hi[-1],
            ),
        ]

    def all_high(ex: ExperimentOutcome) -> list[ClaimCheck]:
        o = ex.find(alpha=0.1)
        observed = float(np.mean(o.a_metric))
        counts = o.result.depth_counts.sum(axis=0)
        leaf_share = counts[-1] / max(1, counts.sum())
        return [
            ClaimCheck(f"at α = 0.1, Υ/(BΓ) ≥ {ALL_OBSERVED}", _f(observed), observed >= ALL_OBSERVED),
            ClaimCheck(
                f"at α = 0.1, ≥ {100 * HIGH_RESOLUTION:.0f}% of observations at d = eps",
                f"{100 * leaf_share:.1f}%",
                leaf_share >= HIGH_RESOLUTION,
            ),
        ]

    return [
        _claim(
            "5a",
            "Fig. 5",
            "Higher values of α affect the movement of MAVs to increase the number of targets "
            "under observation",
            "More target-steps are observed at α = 0.9 than at α = 0.1.",
            "fig5",
            data,
            more_observed,
        ),
        _claim(
            "5b",
            "Fig. 5",
            "... but do not care for quality of observation",
            "Observations are made from shallower depths (lower resolution) at α = 0.9 than at α = 0.1.",
            "fig5",
            data,
            coarser,
        ),
        _claim(
            "5c",
            "Fig. 5",
            "Reducing the value of α affects the movement of MAVs by forcing them towards leaf nodes d = 5",
            "At α = 0.1 the leaves are the most frequent observation depth, and more "
            "frequent than at α = 0.9.",
            "fig5",
            data,
            leaves,
        ),
        _claim(
            "5d",
            "Fig. 5b",
            "on average, all the targets are observed at high resolution",
            f"At α = 0.1 at least {100 * ALL_OBSERVED:.0f}% of target-steps are observed and at least "
            f"{100 * HIGH_RESOLUTION:.0f}% of the observations come from the leaves.",
            "fig5",
            data,
            all_high,
        ),
    ]


# ------------------------------------------------------------------------------------------- fig7
def _g_curve(ex: ExperimentOutcome, mavs: int, alpha: float) -> np.ndarray:
    return np.array([np.mean(ex.find(mavs=mavs, targets=b, alpha=alpha).result.g) for b in FIG7_TARGETS])


def _trend(ex: ExperimentOutcome, mavs: int, alpha: float) -> float:
    return slope(np.log2(FIG7_TARGETS), _g_curve(ex, mavs, alpha))


def _spread(ex: ExperimentOutcome, targets: int, alpha: float) -> float:
    g = [np.mean(ex.find(mavs=a, targets=targets, alpha=alpha).result.g) for a in FIG7_MAVS]
    return float(max(g) - min(g))


_SYMBOL = {"mavs": "A", "alpha": "α"}


def _rises(
    ex: ExperimentOutcome, fixed: str, fixed_values: tuple, varied: str, values: tuple
) -> list[ClaimCheck]:
    """Fig. 7 grid: for every ``fixed`` value and every B, g rises from each ``varied`` value to the
    next (paired over runs)."""
    f_sym, v_sym = _SYMBOL[fixed], _SYMBOL[varied]
    out = []
    for f in fixed_values:
        for b in FIG7_TARGETS:
            for v0, v1 in itertools.pairwise(values):
                d = paired(
                    ex.find(**{fixed: f, "targets": b, varied: v1}).result.g,
                    ex.find(**{fixed: f, "targets": b, varied: v0}).result.g,
                )
                label = f"{f_sym} = {f}, B = {b}: g({v_sym} = {v1}) − g({v_sym} = {v0})"
                out.append(ClaimCheck(label, d.text(), d.mean > 0))
    return out


def fig7_claims(data: Data) -> list[Claim]:
    b_lo, b_hi = min(FIG7_TARGETS), max(FIG7_TARGETS)

    def more_mavs(ex: ExperimentOutcome) -> list[ClaimCheck]:
        return _rises(ex, "alpha", FIG7_ALPHAS, "mavs", FIG7_MAVS)

    def trend(mavs: int, alpha: float, sign: int, slower_than: tuple[int, float] | None = None):
        def checks(ex: ExperimentOutcome) -> list[ClaimCheck]:
            s = _trend(ex, mavs, alpha)
            word = "increases" if sign > 0 else "decreases"
            out = [
                ClaimCheck(
                    f"α = {alpha}, A = {mavs}: g {word} with B (slope per doubling of B)",
                    f"{s:+.5f}",
                    s * sign > FLAT,
                )
            ]
            if slower_than is not None:
                s2 = _trend(ex, *slower_than)
                out.append(
                    ClaimCheck(
                        f"... more slowly than for α = {slower_than[1]}, A = {slower_than[0]}",
                        f"{s:+.5f} vs {s2:+.5f}",
                        s < s2 - FLAT,
                    )
                )
            return out

        return checks

    def converge(ex: ExperimentOutcome) -> list[ClaimCheck]:
        return [
            ClaimCheck(
                f"α = {al}: spread of g over A at B = {b_hi} below that at B = {b_lo}",
                f"{_spread(ex, b_hi, al):.4f} vs {_spread(ex, b_lo, al):.4f}",
                _spread(ex, b_hi, al) < _spread(ex, b_lo, al),
            )
            for al in FIG7_ALPHAS
        ]

    def faster(ex: ExperimentOutcome) -> list[ClaimCheck]:
        ratio = {al: _spread(ex, b_hi, al) / max(_spread(ex, b_lo, al), 1e-12) for al in FIG7_ALPHAS}
        return [
            ClaimCheck(
                f"spread ratio B = {b_hi} / B = {b_lo}: α = {a1} below α = {a0}",
                f"{ratio[a1]:.5f} vs {ratio[a0]:.5f}",
                ratio[a1] < ratio[a0],
            )
            for a0, a1 in itertools.pairwise(FIG7_ALPHAS)
        ]

    def alpha_order(ex: ExperimentOutcome) -> list[ClaimCheck]:
        return _rises(ex, "mavs", FIG7_MAVS, "alpha", FIG7_ALPHAS)

    return [
        _claim(
            "7a",
            "Fig. 7",
            "The increase in the number of MAVs (A) for a given value of B and a given value "
            "of α always increases the resolution observation of targets (g)",
            "For every α and B, the mean g rises from each A to the next larger A of the grid.",
            "fig7",
            data,
            more_mavs,
        ),
        _claim(
            "7b",
            "Fig. 7 (i)",
            "smaller values of both α and A result in slower increase of g",
            f"At α = {SMALL_ALPHA}, A = {SMALL_A}, g increases with B, "
            f"more slowly than at α = {LARGE_ALPHA}, "
            f"A = {SMALL_A}.",
            "fig7",
            data,
            trend(SMALL_A, SMALL_ALPHA, +1, slower_than=(SMALL_A, LARGE_ALPHA)),
        ),
        _claim(
            "7c",
            "Fig. 7 (ii)",
            "the combination of smaller value of α and larger value of A decreases g",
            f"At α = {SMALL_ALPHA}, A = {LARGE_A}, g decreases with B.",
            "fig7",
            data,
            trend(LARGE_A, SMALL_ALPHA, -1),
        ),
        _claim(
            "7d",
            "Fig. 7 (iii)",
            "the combination of larger value of α and smaller value of A increases g",
            f"At α = {LARGE_ALPHA}, A = {SMALL_A}, g increases with B.",
            "fig7",
            data,
            trend(SMALL_A, LARGE_ALPHA, +1),
        ),
        _claim(
            "7e",
            "Fig. 7 (iv)",
            "larger values of both α and A decrease g",
            f"At α = {LARGE_ALPHA}, A = {LARGE_A}, g decreases with B.",
            "fig7",
            data,
            trend(LARGE_A, LARGE_ALPHA, -1),
        ),
        _claim(
            "7f",
            "Fig. 7",
            "the value of g for different values of A converges as we decrease the value of the ratio A/B",
            f"For every α, the spread (max − min over A) of the mean g is smaller at "
            f"B = {b_hi} than at B = {b_lo}.",
            "fig7",
            data,
            converge,
        ),
        _claim(
            "7g",
            "Fig. 7",
            "This convergence is faster for higher values of α",
            f"The ratio spread(B = {b_hi}) / spread(B = {b_lo}) falls as α grows.",
            "fig7",
            data,
            faster,
        ),
        _claim(
            "7h",
            "Fig. 7",
            "a decrease in α for given values of A and B decreases the value of g",
            "For every A and B, the mean g rises from each α to the next larger α of the grid.",
            "fig7",
            data,
            alpha_order,
        ),
    ]


# ------------------------------------------------------------------------------------------- fig8
def fig8_claims(data: Data) -> list[Claim]:
    def flat(ex: ExperimentOutcome) -> list[ClaimCheck]:
        ref = 5 if 5 in ex.values("depth") else ex.values("depth")[len(ex.values("depth")) // 2]
        base = ex.find(alpha=1.0, depth=ref).result.g
        out = []
        for e in ex.values("depth"):
            if e == ref:
                continue
            d = paired(ex.find(alpha=1.0, depth=e).result.g, base)
            out.append(ClaimCheck(f"α = 1: g(ε = {e}) − g(ε = {ref})", d.text(), d.within(MARGIN)))
        return out

    def grows(reading: str):
        def checks(ex: ExperimentOutcome) -> list[ClaimCheck]:
            e_lo, e_hi = min(ex.values("depth")), max(ex.values("depth"))
            out = []
            for al in [a for a in FIG8_ALPHAS if a < 1.0]:
                lo, hi = ex.find(alpha=al, depth=e_lo), ex.find(alpha=al, depth=e_hi)
                if reading == "fixed":
                    d = paired(hi.g_reference(ex.max_depth), lo.g_reference(ex.max_depth))
                else:
                    d = paired(hi.result.g, lo.result.g)
                out.append(ClaimCheck(f"α = {al}: g(ε = {e_hi}) − g(ε = {e_lo})", d.text(), d.above_zero))
            return out

        return checks

    def both(ex: ExperimentOutcome) -> list[ClaimCheck]:
        e_lo, e_hi = min(ex.values("depth")), max(ex.values("depth"))
        out = []
        for al in [a for a in FIG8_ALPHAS if a < 1.0]:
            lo, hi = ex.find(alpha=al, depth=e_lo), ex.find(alpha=al, depth=e_hi)
            du = paired(hi.a_metric, lo.a_metric)
            dp = paired(hi.psi_reference(ex.max_depth) / hi.norm, lo.psi_reference(ex.max_depth) / lo.norm)
            out.append(
                ClaimCheck(f"α = {al}: Υ/(BΓ) at ε = {e_hi} − at ε = {e_lo}", du.text(), du.above_zero)
            )
            out.append(
                ClaimCheck(
                    f"α = {al}: Ψ/(BΓ) (fixed z0) at ε = {e_hi} − at ε = {e_lo}", dp.text(), dp.above_zero
                )
            )
        return out

    quote_grow = (
        "for smaller values of α, increase in size of the quad-tree abruptly increases the performance"
    )
    return [
        _claim(
            "8a",
            "Fig. 8",
            "the size of the quad-tree does not affect the performance for α = 1",
            f"At α = 1, g at every ε does not differ from g at ε = 5 (equivalence margin ±{MARGIN}). "
            "Both readings of r agree at α = 1.",
            "fig8",
            data,
            flat,
        ),
        _claim(
            "8b",
            "Fig. 8",
            quote_grow + " [Eq. 13 reading: r = 2**(d − ε) of each tree]",
            "For every α < 1, g of the largest tree is larger than g of the one-node tree.",
            "fig8",
            data,
            grows("eq13"),
        ),
        _claim(
            "8c",
            "Fig. 8",
            quote_grow + " [fixed-z0 reading: r = 2**(d − ε_max)]",
            "For every α < 1, g of the largest tree is larger than g of the one-node tree, resolutions "
            "measured against the deepest tree.",
            "fig8",
            data,
            grows("fixed"),
        ),
        _claim(
            "8d",
            "Fig. 8",
            "allowing more locations for the MAV movement can maximize both the collective "
            "time and collective resolution of observation",
            "For every α < 1, both Υ and Ψ (fixed-z0 reading) are larger for the largest tree than for the "
            "one-node tree.",
            "fig8",
            data,
            both,
        ),
    ]


# ------------------------------------------------------------------------------------------- fig9
def fig9_claims(data: Data) -> list[Claim]:
    def early(ex: ExperimentOutcome) -> list[ClaimCheck]:
        d = paired(ex.find(start="root").g_first, ex.find(start="leaves").g_first)
        return [ClaimCheck(f"mean g_t over t < {FIRST_STEPS}: root − leaves", d.text(), d.above_zero)]

    def late(ex: ExperimentOutcome) -> list[ClaimCheck]:
        d = paired(ex.find(start="root").g_second_half, ex.find(start="leaves").g_second_half)
        return [ClaimCheck("mean g_t over the second half: root − leaves", d.text(), d.within(MARGIN))]

    return [
        _claim(
            "9a",
            "Fig. 9",
            "initialization at root node is better for immediate performance (notice first 50 time steps)",
            f"Over the first {FIRST_STEPS} steps the mean g_t is larger when the MAVs start "
            "at the root than at random leaves.",
            "fig9",
            data,
            early,
        ),
        _claim(
            "9b",
            "Fig. 9",
            "As time passes, performance due to both types of initializations converges to the same value",
            f"Over the second half of the mission the mean g_t does not differ between "
            f"the two starts (equivalence margin ±{MARGIN}).",
            "fig9",
            data,
            late,
        ),
    ]


# ------------------------------------------------------------------------------------------ fig10
def fig10_claims(data: Data) -> list[Claim]:
    def same_g(ex: ExperimentOutcome) -> list[ClaimCheck]:
        base = ex.find(noise=0.0).result.g
        out = []
        for u in [u for u in FIG10_NOISE if u > 0]:
            d = paired(ex.find(noise=u).result.g, base)
            out.append(ClaimCheck(f"g(u = {u:g}) − g(u = 0)", d.text(), d.within(MARGIN)))
        return out

    def cost_up(ex: ExperimentOutcome) -> list[ClaimCheck]:
        base = ex.find(noise=0.0).result.cost
        out = []
        for u in [u for u in FIG10_NOISE if u > 0]:
            d = paired(ex.find(noise=u).result.cost, base)
            out.append(ClaimCheck(f"e(u = {u:g}) − e(u = 0)", d.text(1), d.above_zero))
        return out

    return [
        _claim(
            "10a",
            "Fig. 10a",
            "an increased sensor noise does not affect g",
            f"For every u > 0, g does not differ from g at u = 0 (equivalence margin ±{MARGIN}).",
            "fig10",
            data,
            same_g,
        ),
        _claim(
            "10b",
            "Fig. 10b",
            "it increases the movement cost by moving the MAVs upwards",
            "For every u > 0, the cost e (Eq. 17, which grows with altitude) is larger than at u = 0.",
            "fig10",
            data,
            cost_up,
        ),
    ]


def all_claims(data: Data) -> list[Claim]:
    return fig5_claims(data) + fig7_claims(data) + fig8_claims(data) + fig9_claims(data) + fig10_claims(data)
