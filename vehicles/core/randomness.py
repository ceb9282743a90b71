"""Seeded random streams, one family per Monte Carlo run.

Run ``i`` of a batch seeded with ``seed`` always draws from ``SeedSequence(seed, spawn_key=(i,))``,
whatever the number of runs, workers or lockstep batch it shares; each concern (the world's
motion, the sensor's noise, misses and false positives, the tracker's guesses, randomised planners,
the start positions) has its own child stream, so changing the planner never changes the targets'
tracks or the sensor noise, and changing the miss or false-positive rate never changes the noise
(common random numbers for paired comparisons).  No global random state is used anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

# Appending a stream never changes the earlier ones (child i of a SeedSequence depends on i only).
STREAMS = ("world", "sensor", "tracker", "planner", "start", "sensor_miss", "sensor_false")


@dataclass
class RunStreams:
    world: np.random.Generator
    sensor: np.random.Generator  # measurement noise
    tracker: np.random.Generator
    planner: np.random.Generator
    start: np.random.Generator
    sensor_miss: np.random.Generator  # missed detections
    sensor_false: np.random.Generator  # false positives


def run_streams(seed: int, run: int) -> RunStreams:
    root = np.random.SeedSequence(entropy=seed, spawn_key=(run,))
    children = root.spawn(len(STREAMS))
    return RunStreams(*(np.random.default_rng(c) for c in children))


COMPILED_FILL_FROM = 4_096
"""Below this many numbers NumPy's own fill is faster (handing a Generator to numba costs ~40 us)."""


def fill_standard_normal(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.standard_normal(out.shape)``, number for number; ``out`` C-contiguous.

    Large blocks go through :func:`_normal_compiled`: numba compiles NumPy's own ziggurat against
    the generator's bit generator, so the values and the state the generator is left in are those
    of ``rng.standard_normal`` (tested in ``tests/unit/test_fused_step.py``), about 3x faster.
    """
    if out.size >= COMPILED_FILL_FROM:
        _normal_compiled(rng, out.reshape(-1))
    else:
        rng.standard_normal(out=out)


def fill_uniform(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.uniform(size=out.shape)``, number for number (uniform in [0, 1))."""
    if out.size >= COMPILED_FILL_FROM:
        _uniform_compiled(rng, out.reshape(-1))
    else:
        rng.random(out=out)  # uniform(0, 1) is 0 + 1 * random(): the same numbers


@numba.njit(cache=True)
def _normal_compiled(rng: np.random.Generator, flat: np.ndarray) -> None:  # pragma: no cover - compiled
    for i in range(flat.size):
        flat[i] = rng.standard_normal()


@numba.njit(cache=True)
def _uniform_compiled(rng: np.random.Generator, flat: np.ndarray) -> None:  # pragma: no cover - compiled
    for i in range(flat.size):
        flat[i] = rng.random()
