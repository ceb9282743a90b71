"""The figures, drawn like the paper's (matplotlib, headless: the Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gcs.experiments.grids import FIG7_ALPHAS, FIG8_ALPHAS
from gcs.experiments.outcomes import FIRST_STEPS, ExperimentOutcome

DPI = 80


def _save(fig: plt.Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _mean_sem(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, dtype=np.float64)
    return float(np.mean(x)), float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


def fig5(ex: ExperimentOutcome, path: Path) -> None:
    alphas = ex.values("alpha")
    fig, axes = plt.subplots(1, len(alphas), figsize=(4.2 * len(alphas), 3.2), sharey=True)
    for ax, al, tag in zip(np.atleast_1d(axes), alphas, "abcdef"):
        o = ex.find(alpha=al)
        per_run = o.result.depth_counts / o.spec.steps  # observations per step at each depth
        depths = np.arange(1, per_run.shape[1] + 1)
        ax.bar(depths, per_run.mean(axis=0), yerr=per_run.std(axis=0), color="tab:blue", capsize=3)
        ax.set_xticks(depths)
        ax.set_xlabel("depth d of the observing MAV")
        ax.set_title(
            f"({tag}) α = {al}: {100 * np.mean(o.a_metric):.1f}% of target-steps observed", fontsize=9
        )
    np.atleast_1d(axes)[0].set_ylabel(
        f"targets observed per step (of B = {ex.outcomes[0].spec.targets.count})"
    )
    _save(fig, path)


def fig7(ex: ExperimentOutcome, path: Path) -> None:
    alphas = [a for a in FIG7_ALPHAS if a in ex.values("alpha")]
    fig, axes = plt.subplots(1, len(alphas), figsize=(4.0 * len(alphas), 3.3), sharey=True)
    for ax, al, tag in zip(np.atleast_1d(axes), alphas, "abc"):
        for a in ex.values("mavs"):
            bs = ex.values("targets")
            stats = [_mean_sem(ex.find(mavs=a, targets=b, alpha=al).result.g) for b in bs]
            ax.errorbar(
                bs, [m for m, _ in stats], yerr=[s for _, s in stats], marker="o", ms=3, label=f"A = {a}"
            )
        ax.set_xscale("log", base=2)
        ax.set_xlabel("number of targets B")
        ax.set_title(f"({tag}) α = {al}", fontsize=10)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("g (Eq. 11)")
    np.atleast_1d(axes)[-1].legend(fontsize=8)
    _save(fig, path)


def fig8(ex: ExperimentOutcome, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.3), sharey=True)
    depths = ex.values("depth")
    for al in [a for a in FIG8_ALPHAS if a in ex.values("alpha")]:
        own = [_mean_sem(ex.find(alpha=al, depth=e).result.g) for e in depths]
        ref = [_mean_sem(ex.find(alpha=al, depth=e).g_reference(ex.max_depth)) for e in depths]
        axes[0].errorbar(
            depths, [m for m, _ in own], yerr=[s for _, s in own], marker="o", ms=3, label=f"α = {al}"
        )
        axes[1].errorbar(
            depths, [m for m, _ in ref], yerr=[s for _, s in ref], marker="o", ms=3, label=f"α = {al}"
        )
    axes[0].set_title("(a) r = 2^(d − ε) of each tree (Eq. 13)", fontsize=10)
    axes[1].set_title(f"(b) z0 fixed: r = 2^(d − {ex.max_depth})", fontsize=10)
    for ax in axes:
        ax.set_xlabel("levels of the quad-tree ε")
        ax.set_xticks(depths)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("g (Eq. 11)")
    axes[1].legend(fontsize=8)
    _save(fig, path)


def fig9(ex: ExperimentOutcome, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.2), sharey=True)
    traces = {}
    for ax, start, tag in zip(axes, ("root", "leaves"), "ab"):
        trace = ex.find(start=start).result.g_trace
        traces[start] = trace
        t = np.arange(trace.shape[1])
        ax.plot(t, trace.mean(axis=0), lw=0.8)
        ax.set_title(
            f"({tag}) MAVs start at the {'root node' if start == 'root' else 'random leaf nodes'}",
            fontsize=10,
        )
        ax.set_xlabel("time step t")
        ax.grid(alpha=0.3)
    t = np.arange(traces["root"].shape[1])
    axes[2].plot(t, traces["root"].mean(axis=0), lw=0.8, label="root")
    axes[2].plot(t, traces["leaves"].mean(axis=0), lw=0.8, label="leaves")
    axes[2].axvline(FIRST_STEPS, color="grey", ls=":", lw=0.8)
    axes[2].set_xlim(0, min(len(t), 4 * FIRST_STEPS))
    axes[2].set_title(f"(c) both, first {min(len(t), 4 * FIRST_STEPS)} steps", fontsize=10)
    axes[2].set_xlabel("time step t")
    axes[2].legend(fontsize=8)
    axes[2].grid(alpha=0.3)
    axes[0].set_ylabel(f"g_t (Eq. 15), mean of {traces['root'].shape[0]} runs")
    _save(fig, path)


def fig10(ex: ExperimentOutcome, path: Path) -> None:
    noise = ex.values("noise")
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.2))
    for ax, field, label, tag in (
        (axes[0], "g", "g (Eq. 11)", "a"),
        (axes[1], "cost", "cost e (Eq. 17)", "b"),
    ):
        stats = [_mean_sem(getattr(ex.find(noise=u).result, field)) for u in noise]
        ax.errorbar(noise, [m for m, _ in stats], yerr=[s for _, s in stats], marker="o", ms=3)
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel("observation noise u (R = u I)")
        ax.set_ylabel(label)
        ax.set_title(f"({tag})", fontsize=10)
        ax.grid(alpha=0.3)
    _save(fig, path)


def planners(ex: ExperimentOutcome, path: Path) -> None:
    teams = list(dict.fromkeys((o.point.mavs, o.point.targets) for o in ex.outcomes))
    names = ex.values("planner")
    alphas = ex.values("alpha")
    fig, axes = plt.subplots(1, len(teams), figsize=(4.4 * len(teams), 3.4), sharey=True)
    width = 0.8 / len(names)
    for ax, (a, b) in zip(np.atleast_1d(axes), teams):
        for k, name in enumerate(names):
            xs, ms, es = [], [], []
            for j, al in enumerate(alphas):
                try:
                    o = ex.find(planner=name, mavs=a, targets=b, alpha=al)
                except KeyError:
                    continue
                m, s = _mean_sem(o.result.g)
                xs.append(j + (k - (len(names) - 1) / 2) * width)
                ms.append(m)
                es.append(s)
            ax.bar(xs, ms, width=width, yerr=es, label=name, capsize=1)
        ax.set_xticks(range(len(alphas)))
        ax.set_xticklabels([f"α = {al}" for al in alphas])
        ax.set_title(f"A = {a}, B = {b}", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    np.atleast_1d(axes)[0].set_ylabel("g (Eq. 11)")
    np.atleast_1d(axes)[-1].legend(fontsize=7, ncol=2)
    _save(fig, path)


def relief(ex: ExperimentOutcome, path: Path) -> None:
    """(a) g and (b) the MAVs up against the spares, a curve per endurance; the constant-A run dashed."""
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.3))
    ref = ex.find(endurance_s=None)
    spares = [k for k in ex.values("spares") if k is not None]
    mavs = ref.spec.mavs
    for e in [e for e in ex.values("endurance_s") if e is not None]:
        outs = [ex.find(endurance_s=e, spares=k) for k in spares]
        for ax, values in (
            (axes[0], [o.result.g for o in outs]),
            (axes[1], [o.result.relief.mean_airborne for o in outs]),
        ):
            stats = [_mean_sem(v) for v in values]
            ax.errorbar(
                spares,
                [m for m, _ in stats],
                yerr=[s for _, s in stats],
                marker="o",
                ms=3,
                capsize=2,
                label=f"{e / 60:g} min",
            )
    m, sem = _mean_sem(ref.result.g)
    axes[0].axhline(m, color="grey", ls="--", lw=0.8, label=f"A = {mavs} constant")
    axes[0].axhspan(m - sem, m + sem, color="grey", alpha=0.15)
    axes[1].axhline(mavs, color="grey", ls="--", lw=0.8, label=f"A = {mavs}")
    axes[0].set_ylabel("g (Eq. 11)")
    axes[1].set_ylabel("MAVs observing, mean over steps")
    axes[0].set_title(f"(a) g, {ref.spec.steps} steps", fontsize=10)
    axes[1].set_title("(b) MAVs in the plan", fontsize=10)
    for ax in axes:
        ax.set_xlabel("spares on the ground")
        ax.set_xticks(spares)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, title="battery", title_fontsize=7)
    _save(fig, path)


DRAW = {
    "fig5": fig5,
    "fig7": fig7,
    "fig8": fig8,
    "fig9": fig9,
    "fig10": fig10,
    "planners": planners,
    "relief": relief,
}


def draw(ex: ExperimentOutcome, path: Path) -> None:
    DRAW[ex.name](ex, path)
