"""``gcs replay MISSION.jsonl --out DIR [--truth TRUTH.jsonl]``: a recorded mission as figures.

Three PNGs, drawn like the paper's (matplotlib, headless Agg backend):

* ``targets.png`` (Fig. 4): the region and the targets' paths -- the *believed* tracks from the
  mission log (from each target's first detection on; before it the tracker only guesses), and,
  with ``--truth``, the true paths from the emulator's ground truth; black circles mark the starts;
* ``mavs.png`` (Fig. 6): each MAV's path over the region and its altitude over time (from the
  mission log at the observation instants; from the truth log at every world tick when given),
  with the tree's levels as horizontal guides;
* ``g_t.png``: the instantaneous score g_t per step as the GCS believed it and, with ``--truth``,
  as the ground truth says (the same computation as ``gcs evaluate``), with running means.

Everything comes from the records ``gcs serve`` writes (see ``gcs.records``): the ``start`` record
holds the whole config (region, tree, alpha), each ``step`` record the vehicles' nodes and
positions, the tracks and the believed g_t.  A file that is missing or is not such a log is refused
with one line and exit status 2.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from gcs.config import Config
from gcs.records import read_jsonl
from vehicles.core.config import ConfigError, validate_sections

FIGURES = ("targets.png", "mavs.png", "g_t.png")


@dataclass(frozen=True)
class RecordedMission:
    cfg: Config
    steps: list[dict]
    sysids: list[int]
    time: np.ndarray  # (S,) vehicle seconds of each step's observation
    alpha: np.ndarray  # (S,) alpha in force at each step (operators may change it)
    tracks: np.ndarray  # (S, B, 2) believed positions
    seen: np.ndarray  # (S, B) bool
    positions: np.ndarray  # (S, A, 3) vehicles at the observation (NaN when not in the step)
    believed_g: np.ndarray  # (S,)
    end: dict | None


def load_mission(path: Path) -> RecordedMission:
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    try:
        records = read_jsonl(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    records = [r for r in records if isinstance(r, dict)]
    start = next((r for r in records if r.get("kind") == "start" and isinstance(r.get("config"), dict)), None)
    if start is None:
        raise ConfigError(f"{path}: not a gcs serve mission log (no 'start' record with the config)")
    try:
        cfg = validate_sections(Config, start["config"])
    except ValidationError as exc:
        raise ConfigError(
            f"{path}: the config in its 'start' record is not valid: {exc.errors()[0]['msg']}"
        ) from None
    steps = [r for r in records if r.get("kind") == "step"]
    if not steps:
        raise ConfigError(f"{path}: the mission has no planning steps to plot")
    try:
        sysids = sorted({int(s) for r in steps for s in r["sysids"]})
        col = {s: i for i, s in enumerate(sysids)}
        positions = np.full((len(steps), len(sysids), 3), np.nan)
        for i, r in enumerate(steps):
            for s, p in r["positions"].items():
                if p is not None:
                    positions[i, col[int(s)]] = p
        t = np.array([r.get("vehicle_time") or np.nan for r in steps], dtype=float)
        if np.isnan(t).any():  # an old log: the wall-clock offset of each step stands in
            t = np.array([r["t"] for r in steps], dtype=float)
        mission = RecordedMission(
            cfg=cfg,
            steps=steps,
            sysids=sysids,
            time=t,
            alpha=np.array([r.get("alpha", cfg.planner.alpha) for r in steps], dtype=float),
            tracks=np.array([r["tracks"] for r in steps], dtype=float).reshape(len(steps), -1, 2),
            seen=np.array([r["seen"] for r in steps], dtype=bool).reshape(len(steps), -1),
            positions=positions,
            believed_g=np.array([r["believed_g"] for r in steps], dtype=float),
            end=next((r for r in reversed(records) if r.get("kind") == "end"), None),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: a 'step' record is malformed ({type(exc).__name__}: {exc})") from None
    return mission


def true_g_t(m: RecordedMission, truth) -> np.ndarray:
    """g_t per step from the ground truth, at each step's observation instant (as ``gcs evaluate``)."""
    from gcs.evaluate import instant_scores, vehicle_depth

    eps = m.cfg.tree.depth
    depth = vehicle_depth(truth.pos[..., 2], eps, m.cfg.z0)
    idx = np.clip(np.searchsorted(truth.t, m.time), 0, truth.t.size - 1)
    obs, res, _ = instant_scores(truth, depth, idx, eps)
    b = truth.targets.shape[1]
    return (m.alpha * obs + (1 - m.alpha) * res) / b


def draw(m: RecordedMission, out: Path, truth=None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    tree = m.cfg.tree_geometry()
    length, width = tree.length, tree.width
    colours = plt.get_cmap("tab10")
    paths = []

    def region(ax) -> None:
        ax.add_patch(plt.Rectangle((0, 0), length, width, fill=False, lw=1.2, color="0.3"))
        ax.set_xlim(-0.03 * length, 1.03 * length)
        ax.set_ylim(-0.03 * width, 1.03 * width)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, east)")
        ax.set_ylabel("y (m, north)")

    def save(fig, name: str) -> None:
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # ---- Fig. 4: target paths
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    region(ax)
    b = m.tracks.shape[1]
    if truth is not None:  # the true paths over the planning steps, as the believed ones
        lo, hi = np.searchsorted(truth.t, [np.nanmin(m.time), np.nanmax(m.time)])
        window = truth.targets[lo : max(hi, lo + 1)]
    for k in range(b):
        c = colours(k % 10)
        if truth is not None:
            xy = window[:, k][:, [0, 2]]
            ax.plot(xy[:, 0], xy[:, 1], "-", color=c, lw=1.4, label="true path" if k == 0 else None)
            ax.plot(*xy[0], "o", mfc="none", mec="k", ms=8)
        seen = np.flatnonzero(m.seen[:, k])
        if seen.size:
            xy = m.tracks[seen[0] :, k]
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                "--" if truth is not None else "-",
                color=c,
                lw=1.1,
                marker=".",
                ms=3,
                label="believed track" if k == 0 else None,
            )
            if truth is None:
                ax.plot(*xy[0], "o", mfc="none", mec="k", ms=8)
    ax.set_title(
        f"Paths of B = {b} targets over {len(m.steps)} steps"
        + (" (true and believed)" if truth else " (believed)")
    )
    if b:
        ax.legend(loc="upper right", fontsize=8)
    save(fig, "targets.png")

    # ---- Fig. 6: MAV paths and altitudes
    fig, (ax_xy, ax_z) = plt.subplots(1, 2, figsize=(11.5, 5.0), gridspec_kw={"width_ratios": [1, 1.35]})
    region(ax_xy)
    t0 = float(np.nanmin(m.time))
    for d in range(1, tree.eps + 1):
        z = 2.0 ** (tree.eps - d) * tree.z0  # Eq. 12: the hover altitude of level d
        ax_z.axhline(z, color="0.85", lw=0.8, zorder=0)
        ax_z.text(
            0.0,
            z,
            f" d={d}",
            va="bottom",
            ha="left",
            fontsize=7,
            color="0.5",
            transform=ax_z.get_yaxis_transform(),
        )
    for i, s in enumerate(m.sysids):
        c = colours(i % 10)
        if truth is not None and s in truth.sysids:
            j = truth.sysids.index(s)
            fly = truth.flying[:, j]
            p = np.where(fly[:, None], truth.pos[:, j], np.nan)
            ax_xy.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.0, alpha=0.8)
            ax_z.plot(truth.t - t0, truth.pos[:, j, 2], "-", color=c, lw=1.0, label=f"U{i + 1} (sysid {s})")
            ax_z.plot(m.time - t0, m.positions[:, i, 2], "o", color=c, ms=3)
        else:
            ax_xy.plot(m.positions[:, i, 0], m.positions[:, i, 1], "-", color=c, lw=1.0, marker="o", ms=3)
            ax_z.plot(
                m.time - t0, m.positions[:, i, 2], "-o", color=c, lw=1.2, ms=3, label=f"U{i + 1} (sysid {s})"
            )
        first = np.flatnonzero(~np.isnan(m.positions[:, i, 0]))
        if first.size:
            ax_xy.plot(*m.positions[first[0], i, :2], "o", mfc="none", mec="k", ms=8)
    ax_xy.set_title(f"Paths of A = {len(m.sysids)} MAVs")
    ax_z.set_xlabel("vehicle time since the first step (s)")
    ax_z.set_ylabel("altitude (m)")
    ax_z.set_title("Altitudes over time (dots: observation instants)")
    ax_z.legend(loc="upper right", fontsize=8)
    save(fig, "mavs.png")

    # ---- g_t over time
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    steps = np.arange(1, len(m.steps) + 1)
    running = np.cumsum(m.believed_g) / steps
    ax.plot(steps, m.believed_g, "-o", ms=3, lw=1.2, color="C0", label="g_t believed (GCS)")
    ax.plot(steps, running, "--", lw=1.0, color="C0", label=f"g believed = {running[-1]:.3f}")
    if truth is not None:
        g = true_g_t(m, truth)
        run_true = np.cumsum(g) / steps
        ax.plot(steps, g, "-s", ms=3, lw=1.2, color="C3", label="g_t from ground truth")
        ax.plot(steps, run_true, "--", lw=1.0, color="C3", label=f"g from ground truth = {run_true[-1]:.3f}")
    if np.ptp(m.alpha) > 0:
        ax2 = ax.twinx()
        ax2.step(steps, m.alpha, where="post", color="0.5", lw=1.0)
        ax2.set_ylabel("alpha", color="0.5")
        ax2.set_ylim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)  # the same scale as alpha's axis
    ax.set_xlabel("step t")
    ax.set_ylabel("g_t (Eq. 15)")
    ax.set_title("Instantaneous score g_t")
    ax.legend(loc="lower right", fontsize=8)
    save(fig, "g_t.png")
    return paths


def add_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help="figures of a recorded mission (target paths, MAV paths and altitudes, g_t)"
    )
    p.add_argument("mission", help="the mission log of gcs serve (mission.jsonl)")
    p.add_argument("--out", required=True, help="directory for targets.png, mavs.png and g_t.png")
    p.add_argument("--truth", help="the emulator's --truth-log, for true paths and the true g_t")
    p.set_defaults(handler=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    mission = load_mission(Path(args.mission))
    truth = None
    if args.truth:
        from gcs.evaluate import read_truth

        if not Path(args.truth).exists():
            raise ConfigError(f"--truth {args.truth}: no such file")
        truth = read_truth(Path(args.truth))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: not a directory")
    try:
        paths = draw(mission, out, truth)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    for p in paths:
        print(p)
    return 0
