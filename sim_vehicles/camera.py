"""The downward camera: its ground footprint and what it reports (paper, Eq. 6), as pure functions.

The footprint of a camera with field-of-view angle ``fov`` at altitude z is the square of side
2 z tan(fov/2) centred under the vehicle, so it grows with altitude -- the paper's trade-off
between coverage and resolution.  A frame reports every target inside the footprint, unless it
is missed (``miss_probability``), at its true position plus noise N(0, u I2) (``noise`` = u,
the ground station's R), and with probability ``false_positive_rate`` adds one spurious
detection at a uniform point of the footprint carrying a uniformly chosen target id (targets are
identifiable, so a false positive is a misidentification), as in :mod:`vehicles.core.sensor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicles.core.targets import X, Y


@dataclass(frozen=True)
class CameraModel:
    fov_deg: float
    noise: float = 0.0  # u: R = u I2 (m^2)
    miss_probability: float = 0.0
    false_positive_rate: float = 0.0


@dataclass(frozen=True)
class Detection:
    """One reported target: its id, measured ground position (ENU, m) and position std (m)."""

    target: int
    x: float
    y: float
    std: float
    false_positive: bool = False


def footprint(fov_deg: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the square seen from (x, y, z); empty (a point) on the ground."""
    half = max(z, 0.0) * math.tan(math.radians(fov_deg) / 2.0)
    return (x - half, y - half, x + half, y + half)


def inside(box: tuple[float, float, float, float], xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = box
    return (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)


def detect(
    model: CameraModel, pos: np.ndarray, targets: np.ndarray, rng: np.random.Generator
) -> list[Detection]:
    """One camera frame from a vehicle at ``pos`` (ENU) over target states ``targets`` (B, 4).

    A vehicle on the ground sees nothing (its footprint is a point).  Draws are made for every
    target whether seen or not, so the random stream does not depend on the flight path.
    """
    b = targets.shape[0]
    noise = rng.standard_normal((b, 2))
    miss = rng.uniform(size=b)
    fp_occurs, fp_target = rng.uniform(size=2)
    fp_where = rng.uniform(size=2)
    z = float(pos[2])
    if z <= 0.05:
        return []
    box = footprint(model.fov_deg, float(pos[0]), float(pos[1]), z)
    seen = inside(box, targets[:, X], targets[:, Y]) & (miss >= model.miss_probability)
    std = math.sqrt(model.noise)
    out = [
        Detection(
            int(j), float(targets[j, X] + std * noise[j, 0]), float(targets[j, Y] + std * noise[j, 1]), std
        )
        for j in np.flatnonzero(seen)
    ]
    if b > 0 and fp_occurs < model.false_positive_rate:
        j = min(int(fp_target * b), b - 1)
        x0, y0, x1, y1 = box
        out.append(Detection(j, x0 + fp_where[0] * (x1 - x0), y0 + fp_where[1] * (y1 - y0), std, True))
    return out
