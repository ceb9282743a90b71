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


@numba.njit(cache=True)
def fill_standard_normal(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.standard_normal(out.shape)``, number for number, about 3x faster.

    Numba compiles NumPy's own ziggurat against the generator's bit generator, so the values and
    the state the generator is left in are those of ``rng.standard_normal`` (tested in
    ``tests/test_fused_step.py``); what it saves is NumPy's per-number call through the C API.
    """
    flat = out.reshape(-1)
    for i in range(flat.size):
        flat[i] = rng.standard_normal()


@numba.njit(cache=True)
def fill_uniform(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.uniform(size=out.shape)``, number for number (uniform in [0, 1))."""
    flat = out.reshape(-1)
    for i in range(flat.size):
        flat[i] = rng.random()
