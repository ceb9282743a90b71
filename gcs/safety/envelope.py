"""The flight envelope: the fence box (region grown by the margin) and the ceiling.

The clamp that breaks the separation: after a take-off overshoot, clipping each
vehicle's setpoint to the ceiling on its own put three vehicles at exactly 120 m, and the next
horizontal phase ran at one altitude.  :func:`stack_clamp` instead shifts the whole stack of
layers down (or up) by one amount, so the vertical gaps between vehicles survive the clamp; only
the horizontal axes are clipped per vehicle, which cannot bring two layers together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Envelope:
    """Where a commanded point may be: ``lo <= p <= hi`` per axis (region frame, z up)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.all((p >= np.asarray(self.lo) - tol) & (p <= np.asarray(self.hi) + tol), axis=-1)

    @classmethod
    def of(cls, length: float, width: float, margin: float, floor: float, ceiling: float) -> Envelope:
        return cls((-margin, -margin, floor), (length + margin, width + margin, ceiling))


def stack_clamp(points: np.ndarray, env: Envelope) -> np.ndarray:
    """Bring (n, 3) points into ``env``: x, y clipped per point, z shifted as one stack.

    The stack is moved down by how far its top is above the ceiling (or up by how far its bottom
    is under the floor); only a stack taller than the envelope is also clipped, and then the
    separation checks of :func:`gcs.safety.layer.guard` catch what the clip merged.
    """
    p = np.array(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return p
    lo, hi = np.asarray(env.lo), np.asarray(env.hi)
    p[:, :2] = np.clip(p[:, :2], lo[:2], hi[:2])
    z = p[:, 2]
    if z.max() > hi[2]:
        z -= z.max() - hi[2]
    if z.min() < lo[2]:
        z += lo[2] - z.min()
    p[:, 2] = np.clip(z, lo[2], hi[2])
    return p
