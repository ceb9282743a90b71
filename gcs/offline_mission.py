"""The offline mission: the paper's Fig. 3 loop, for many runs in lockstep.

Per time step t (the paper's order: observe, receive the new location, move):

1. the MAVs at nodes Y^t see the true targets X^t -> coverage, scored by the metrics;
2. detections (Eq. 6) -> the tracker predicts to t and fuses them -> believed positions;
3. the planner maps (Y^t, beliefs) to Y^{t+1};
4. the targets move (Eq. 2).

All R runs of a batch advance together as arrays, but each run draws only from its own seeded
streams (``randomness.run_streams``), in blocks of :data:`BLOCK` steps of which every draw is made
whether used or not; so a run's result depends on (seed, run index, parameters) only -- never on
which runs share its batch, on the number of workers, or (for the tracks and the sensor noise) on
the planner.

Steps 1, 2 and 4 of every run are one compiled pass (``gcs.model.fused``; the targets' move does not
depend on the plan, so it is done in that pass, before the planner), bit for bit what the numpy
modules ``sensor``, ``metrics``, ``tracker`` and ``world`` compute -- they stay the reference, and
the live mission's path.

With ``spec.relief`` (batteries, returns, spares: :mod:`gcs.model.endurance`) the slots whose vehicle is away
neither observe nor plan; the relief draws nothing, so every run's random numbers are those of the constant-A
run and the comparisons are paired.  Without it the loop is the one above, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gcs.model.endurance import Relief, ReliefResult
from gcs.model.fused import StepConstants, move_runs, step_runs
from gcs.model.metrics import MetricsAccumulator
from gcs.model.planners import Planner, make_planner
from gcs.model.spec import GUESSES, MissionSpec, plan_masked, plan_step, start_nodes
from gcs.model.tracker import BatchTracker
from vehicles.core.randomness import fill_standard_normal, fill_uniform, run_streams
from vehicles.core.sensor import draw_sensor
from vehicles.core.targets import initial_states

BLOCK = 50  # steps of randomness drawn at once per run


@dataclass(frozen=True)
class BatchResult:
    """Per-run outcomes, in the order of the ``runs`` requested."""

    runs: np.ndarray  # run indices
    g: np.ndarray
    upsilon: np.ndarray
    psi: np.ndarray
    cost: np.ndarray
    depth_counts: np.ndarray  # (R, eps)
    g_trace: np.ndarray  # (R, steps) or (R, 0)
    mean_step_s: np.ndarray  # (R,) the mean length of a step (mission.step_seconds, or the transit model's)
    relief: ReliefResult | None = None  # returns, joins, MAVs airborne (only with spec.relief)

    @staticmethod
    def concat(parts: Sequence[BatchResult]) -> BatchResult:
        fields = [f for f in BatchResult.__dataclass_fields__ if f != "relief"]
        relief = None if parts[0].relief is None else ReliefResult.concat([p.relief for p in parts])
        return BatchResult(
            **{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields}, relief=relief
        )


WORLD_AHEAD_BYTES = 16 * 2**20
"""Budget for the targets' normals drawn ahead (see :class:`WorldNoise`)."""


@dataclass
class WorldNoise:
    """The targets' standard normals (R, S, B, 4), drawn ahead for S steps, a whole number of blocks.

    Once the initial states are drawn the world stream serves nothing but these normals, and a
    stream's draws are sequential, so drawing k blocks' worth at once gives exactly the numbers k
    block-sized draws give -- in one call per run instead of k, which is what small missions spend
    their time on.
    """

    normals: np.ndarray
    first: int = 0  # mission step of normals[:, 0]
    filled: bool = False

    @staticmethod
    def allocate(runs: int, spec: MissionSpec) -> WorldNoise:
        per_block = runs * BLOCK * spec.targets.count * 4 * 8
        blocks = max(1, min(-(-spec.steps // BLOCK), WORLD_AHEAD_BYTES // per_block))
        return WorldNoise(np.empty((runs, min(blocks * BLOCK, spec.steps), spec.targets.count, 4)))

    def at(self, streams: list, spec: MissionSpec, step: int) -> int:
        """Index in ``normals`` of mission step ``step`` (a block start, asked in increasing order),
        drawing the next span first when ``step`` lies beyond the current one."""
        span = self.normals.shape[1]
        if not self.filled or step >= self.first + span:
            left = spec.steps - step
            if left < span:  # the last span is shorter
                self.normals = np.empty((self.normals.shape[0], left) + self.normals.shape[2:])
            for i, s in enumerate(streams):
                fill_standard_normal(s.world, self.normals[i])
            self.first, self.filled = step, True
        return step - self.first


@dataclass
class BlockDraws:
    """Buffers for one block of the other random numbers a batch may need, reused block after block.

    The guesses are (R, BLOCK, ...) so that each run's generator fills its own contiguous slice in
    place (``randomness.fill_uniform``), with exactly the numbers ``uniform`` of that shape would
    return: no per-block allocation and no stacking copy.
    """

    guesses: np.ndarray  # (R, T, B, GUESSES, 2) uniform; stale in runs that no longer guess
    planner: np.ndarray  # (T, R, A) uniform

    @property
    def steps(self) -> int:
        return self.planner.shape[0]

    @staticmethod
    def allocate(runs: int, spec: MissionSpec, steps: int) -> BlockDraws:
        """Buffers for blocks of ``steps`` steps (every block is BLOCK steps but maybe the last)."""
        b, a = spec.targets.count, spec.mavs
        return BlockDraws(
            guesses=np.zeros((runs, steps, b, GUESSES, 2)),
            planner=np.empty((steps, runs, a)),
        )


def draw_block(
    streams: list,
    spec: MissionSpec,
    steps: int,
    guessing: np.ndarray,
    buffers: BlockDraws,
    world: WorldNoise,
    block_start: int,
) -> dict[str, np.ndarray]:
    """One block of every random number the batch may need: (R, T, ...) arrays, planner's (T, R, A),
    the targets' normals as ``world`` (R, S, B, 4) with this block's first step at ``world_step``.

    ``guessing[r]`` says whether run r still has never-seen targets; once every target has been
    seen it stays so, and the run draws no more guesses (a decision that depends on the run alone;
    its slice of the guesses is then never read).  ``buffers`` must hold exactly ``steps`` steps.
    """
    if buffers.steps != steps:
        raise ValueError(f"buffers hold {buffers.steps} steps, the block has {steps}")
    b, a = spec.targets.count, spec.mavs
    world_step = world.at(streams, spec, block_start)
    sensor = []
    for i, (s, guess) in enumerate(zip(streams, guessing)):
        sensor.append(
            draw_sensor(s.sensor, spec.sensor, steps, b, a, miss_rng=s.sensor_miss, false_rng=s.sensor_false)
        )
        if guess:
            fill_uniform(s.tracker, buffers.guesses[i])
        buffers.planner[:, i] = s.planner.uniform(size=(steps, a))
    draws = {k: np.stack([d[k] for d in sensor]) for k in sensor[0]}
    draws["world"] = world.normals
    draws["world_step"] = world_step
    draws["guesses"] = buffers.guesses
    draws["planner"] = buffers.planner
    return draws


def run_batch(
    spec: MissionSpec,
    runs: Sequence[int],
    keep_trace: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BatchResult:
    """Simulate the missions ``runs`` (indices under ``spec.seed``) side by side.

    Each step is one compiled pass (``fused.step_runs``: observe, score, detect, track, believe,
    move) and one planner call; the numpy modules it fuses stay the reference it is tested against.
    """
    tree = spec.tree
    planner = make_planner(spec.planner)
    streams = [run_streams(spec.seed, int(i)) for i in runs]
    r = len(streams)
    targets = np.stack([initial_states(spec.targets, s.world) for s in streams])
    nodes = np.stack([start_nodes(spec, s.start) for s in streams])
    tracker = BatchTracker(spec.tracker, r, spec.targets.count, tree.length, tree.width)
    metrics = MetricsAccumulator(r, tree.eps, spec.alpha, spec.targets.count, keep_trace=keep_trace)
    tm = spec.tracker
    constants = StepConstants.build(
        tree,
        spec.sensor,
        spec.mavs,
        spec.targets.process_noise,
        spec.dt,
        tm.dt,
        tm.process_noise,
        tm.measurement_noise,
        tm.initial_position_var,
        tm.initial_velocity_var,
    )
    b = spec.targets.count
    best_depth = np.zeros((r, b), dtype=np.int64)
    buffers = BlockDraws.allocate(r, spec, min(BLOCK, spec.steps))
    world = WorldNoise.allocate(r, spec)
    elapsed: np.ndarray | None = None  # (R,) seconds since the last observation, under a transit model
    step_seconds_sum = np.zeros(r)
    relief = None if spec.relief is None else Relief(spec.relief, tree, nodes)
    for block_start in range(0, spec.steps, BLOCK):
        t_block = min(BLOCK, spec.steps - block_start)
        if t_block != buffers.steps:  # a shorter last block
            buffers = BlockDraws.allocate(r, spec, t_block)
        draws = draw_block(streams, spec, t_block, ~tracker.seen.all(axis=1), buffers, world, block_start)
        for t in range(t_block):
            beliefs = np.empty((r, b, 2))
            leaves = np.empty((2, r, b), dtype=np.int64)
            step_runs(
                constants,
                targets,
                nodes,
                tracker.mean,
                tracker.cov,
                tracker.seen,
                block_start + t > 0,
                draws,
                t,
                metrics.upsilon,
                metrics.psi,
                metrics.cost,
                metrics.depth_counts,
                best_depth,
                beliefs,
                leaves,
                elapsed=elapsed,
                move=spec.transit is None,
                active=None if relief is None else relief.active,
            )
            metrics.count_step(best_depth)
            if relief is None:
                planned = plan_step(
                    planner,
                    tree,
                    spec.alpha,
                    nodes,
                    beliefs,
                    tracker.mean,
                    tracker.seen,
                    draws["planner"][t],
                    spec.dt,
                    belief_leaves=(leaves[0], leaves[1]),
                )
                if spec.transit is not None:  # the time this move takes passes before the next observation
                    elapsed = spec.transit.step_seconds(tree, nodes, planned)
            else:
                planned, step_s = relief_step(
                    relief, spec, planner, nodes, beliefs, leaves, tracker, draws["planner"][t]
                )
                elapsed = step_s if spec.transit is not None else None
            if spec.transit is not None:
                move_runs(constants, targets, draws, t, elapsed, spec.targets.process_noise)
                step_seconds_sum += elapsed
            nodes = planned
        if progress is not None:
            progress(t_block * r)
    return BatchResult(
        runs=np.asarray(runs, dtype=np.int64),
        g=metrics.g,
        upsilon=metrics.upsilon,
        psi=metrics.psi,
        cost=metrics.cost,
        depth_counts=metrics.depth_counts,
        g_trace=metrics.g_trace(),
        mean_step_s=step_seconds_sum / spec.steps if spec.transit is not None else np.full(r, spec.dt),
        relief=None if relief is None else relief.result(),
    )


def relief_step(
    relief: Relief,
    spec: MissionSpec,
    planner: Planner,
    nodes: np.ndarray,
    beliefs: np.ndarray,
    leaves: np.ndarray,
    tracker: BatchTracker,
    random: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One planning step with batteries: plan the slots in the plan, let ready spares join, send home whoever
    cannot afford the step (the others of its run replanned without it, until nobody else must go), and let
    the step pass.  Returns the next nodes and the step's length (R,)."""
    relief.observe()
    belief_leaves = (leaves[0], leaves[1])
    planned = plan_masked(
        planner,
        spec.tree,
        spec.alpha,
        nodes,
        beliefs,
        tracker.mean,
        tracker.seen,
        random,
        spec.dt,
        belief_leaves,
        relief.active,
    )
    joined = relief.join(planned, beliefs, spec.alpha)
    while True:
        step_s = relief.step_seconds(spec.transit, spec.dt, nodes, planned)
        leave = relief.leavers(planned, step_s)
        if not leave.any():
            break
        relief.depart(leave, nodes)
        rows = np.flatnonzero(leave.any(axis=1))
        again = plan_masked(
            planner,
            spec.tree,
            spec.alpha,
            nodes,
            beliefs,
            tracker.mean,
            tracker.seen,
            random,
            spec.dt,
            belief_leaves,
            relief.active & ~joined,
            rows,
        )
        redo = np.zeros(nodes.shape, dtype=bool)
        redo[rows] = True
        redo &= ~joined
        planned[redo] = again[redo]
    relief.advance(step_s)
    return planned, step_s
