"""A plain-numpy offline step of the paper (no numba): the yardstick ``bench_step.py`` compares against.

What "plain numpy" means here: the paper's loop written the obvious vectorised way, the way one
would write it first -- an (A, B) footprint test per step, a textbook Kalman filter with 4x4
covariances batched over targets (``einsum``, ``np.linalg.inv``), n_k for every node with
``np.add.at``, and Algorithm 1's sequential assignment as a Python loop over the MAVs with numpy
over each MAV's options.  Same random streams and draws as ``gcs.offline_mission`` (so the two
simulate the same missions), same scores.  It is not our implementation and is not tested for
equality with it (floating-point order differs); ``--check`` prints both g side by side.

    PYTHONPATH=$PWD .venv/bin/python bench/numpy_step.py --steps 2050     # one run, like gcs simulate
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from gcs.config import load_config
from gcs.model.spec import GUESSES, MissionSpec, start_nodes
from vehicles.core.quadtree import QuadTree
from vehicles.core.randomness import run_streams
from vehicles.core.targets import initial_states, step_states


def contains(bounds: np.ndarray, length: float, width: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(A, B): whether cell a holds point b (half-open cells, the region's east/north edges closed)."""
    x0, y0, x1, y1 = (bounds[:, i, None] for i in range(4))
    in_x = (x >= x0) & ((x < x1) | ((x1 >= length) & (x <= x1)))
    in_y = (y >= y0) & ((y < y1) | ((y1 >= width) & (y <= y1)))
    return in_x & in_y


def plan(tree: QuadTree, nodes: np.ndarray, beliefs: np.ndarray, alpha: float) -> np.ndarray:
    """Algorithm 1: n_k for every node, then each MAV in turn takes its best option (Eq. 14)."""
    counts = np.zeros(tree.kappa)
    for d in range(1, tree.eps + 1):
        np.add.at(counts, tree.node_at(beliefs[:, 0], beliefs[:, 1], d), 1.0)
    occupied = np.bincount(nodes, minlength=tree.kappa).astype(np.float64)
    out = nodes.copy()
    for i, here in enumerate(nodes):
        occupied[here] -= 1
        opts = tree.option_table[here]
        opts = opts[opts >= 0]
        n = counts[opts]
        v = (alpha * n + (1.0 - alpha) * n * tree.resolution[opts]) / (1.0 + occupied[opts])
        out[i] = opts[np.argmax(v)]
        occupied[out[i]] += 1
    return out


def simulate(spec: MissionSpec, run: int = 0) -> float:
    """One mission of ``spec`` (run index ``run``), returning g (Eq. 11)."""
    tree, b, a = spec.tree, spec.targets.count, spec.mavs
    s = run_streams(spec.seed, run)
    targets = initial_states(spec.targets, s.world)
    nodes = start_nodes(spec, s.start)
    tm = spec.tracker
    f = np.eye(4)
    f[0, 1] = f[2, 3] = tm.dt
    h = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    q_bar, r_meas = tm.process_noise * np.eye(4), tm.measurement_noise * np.eye(2)
    x = np.zeros((b, 4))
    p = np.zeros((b, 4, 4))
    seen = np.zeros(b, dtype=bool)
    upsilon = psi = 0.0
    for t in range(spec.steps):
        if t % 50 == 0:  # the same block draws as gcs.offline_mission
            steps = min(50, spec.steps - t)
            world = s.world.standard_normal((steps, b, 4))
            guesses = s.tracker.uniform(size=(steps, b, GUESSES, 2)) if not seen.all() else None
            s.planner.uniform(size=(steps, a))
        # observe and score
        inside = contains(tree.bounds[nodes], tree.length, tree.width, targets[:, 0], targets[:, 2])
        depth = np.where(inside, tree.node_depth[nodes][:, None], 0).max(axis=0)
        observed = depth > 0
        upsilon += observed.sum()
        psi += np.where(observed, 1.0 / 2.0 ** (tree.eps - np.maximum(depth, 1)), 0.0).sum()
        # track: predict every filter, then update the detected ones
        if t > 0:
            x = x @ f.T
            p = np.einsum("ij,bjk,lk->bil", f, p, f) + q_bar
            for axis, size in ((0, tree.length), (2, tree.width)):
                pos, vel = x[:, axis], x[:, axis + 1]
                folded = np.mod(pos, 2 * size)
                bounced = ((pos < 0) | (pos > size)) & (np.floor(pos / size).astype(np.int64) % 2 == 1)
                x[:, axis] = np.where(folded > size, 2 * size - folded, folded)
                x[:, axis + 1] = np.where(bounced, -vel, vel)
        det = np.nonzero(observed)[0]
        new = det[~seen[det]]
        x[new] = np.stack([targets[new, 0], np.zeros(new.size), targets[new, 2], np.zeros(new.size)], 1)
        p[new] = np.diag([tm.initial_position_var, tm.initial_velocity_var] * 2)
        seen[new] = True
        z = targets[det][:, [0, 2]]
        pd = p[det]
        s_inv = np.linalg.inv(h @ pd @ h.T + r_meas)
        k = pd @ h.T @ s_inv
        x[det] += np.einsum("bij,bj->bi", k, z - x[det] @ h.T)
        p[det] = (np.eye(4) - k @ h) @ pd
        # believe: means, or a guess in the unobserved part of the region
        beliefs = x[:, [0, 2]].copy()
        if not seen.all() and guesses is not None:
            cand = guesses[t % 50] * np.array([tree.length, tree.width])
            for j in np.nonzero(~seen)[0]:
                free = ~contains(
                    tree.bounds[nodes], tree.length, tree.width, cand[j, :, 0], cand[j, :, 1]
                ).any(0)
                beliefs[j] = cand[j, int(np.argmax(free)) if free.any() else -1]
        nodes = plan(tree, nodes, beliefs, spec.alpha)
        targets = step_states(targets, world[t % 50], spec.targets, spec.dt)
    return float((spec.alpha * upsilon + (1 - spec.alpha) * psi) / (b * spec.steps))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mavs", type=int, default=64)
    ap.add_argument("--targets", type=int, default=1024)
    ap.add_argument("--depth", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2050)
    ap.add_argument("--check", action="store_true", help="also run gcs.offline_mission and print both g")
    args = ap.parse_args()
    cfg = load_config(
        None,
        {
            "mission.mavs": args.mavs,
            "targets.count": args.targets,
            "tree.depth": args.depth,
            "mission.steps": args.steps,
        },
    )
    spec = MissionSpec.from_config(cfg)
    started = time.perf_counter()
    g = simulate(spec)
    out = {"g": g, "seconds": time.perf_counter() - started}
    if args.check:
        from gcs.offline_mission import run_batch

        out["g_ours"] = float(run_batch(spec, [0]).g[0])
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
