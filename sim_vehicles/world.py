"""The shared world of the fleet: B moving targets and a truth log.

The targets move exactly as in the offline simulator (``vehicles.core.targets``: constant velocity,
process noise scaled with dt, reflection at the border), drawn from the run-0 "world" stream of
``--seed``, so a seed names one set of tracks.  The clock maps the wall clock to simulated time
at ``--speedup`` K; everything the fleet reports is simulated time.
"""

from __future__ import annotations

import json
import time
from typing import IO, Any

import numpy as np

from vehicles.core.targets import TargetModel, initial_states, step_states


class TargetWorld:
    """The true target states (B, 4) and their motion, one world tick at a time."""

    def __init__(self, model: TargetModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self.states = initial_states(model, rng)

    def step(self, dt: float) -> None:
        noise = self.rng.standard_normal(self.states.shape)
        self.states = step_states(self.states, noise, self.model, dt)


class TruthLog:
    """JSON lines: a header, then one line per world tick (true targets, vehicles, footprints).

    Enough to compute Upsilon, Psi and g of a live mission offline without trusting the GCS:
    which targets lay in which footprint at which altitude, tick by tick.
    """

    def __init__(self, fh: IO[str]) -> None:
        self.fh = fh

    def header(self, info: dict[str, Any]) -> None:
        self._write({"header": info})

    def tick(self, tick: int, t: float, targets: np.ndarray, vehicles: list[dict[str, Any]]) -> None:
        self._write(
            {
                "tick": tick,
                "t": round(t, 6),
                "wall": round(time.time(), 3),
                "targets": np.round(targets, 4).tolist(),
                "vehicles": vehicles,
            }
        )

    def _write(self, obj: dict[str, Any]) -> None:
        self.fh.write(json.dumps(obj, separators=(",", ":")))
        self.fh.write("\n")

    def close(self) -> None:
        self.fh.flush()
        self.fh.close()
