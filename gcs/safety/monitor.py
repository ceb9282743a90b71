"""The runtime separation monitor: what the vehicles *did*, not what we told them.

Every tick it takes the measured positions of the airborne vehicles, keeps the smallest 3-D
separation seen and the (wall or vehicle) time spent below ``separation``, and returns the pairs
that are too close so the mission can brake them (hold both).  Pure: the caller passes the time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SMALL_FLEET = 32  # up to this many airborne vehicles, plain (n, n) distances


@dataclass
class SeparationMonitor:
    separation: float
    min_separation: float = math.inf
    time_below_s: float = 0.0
    events: int = 0
    _last_t: float | None = None
    _below: set[tuple[int, int]] = field(default_factory=set)

    def observe(self, t: float, sysids: list[int], positions: np.ndarray) -> list[tuple[int, int, float]]:
        """Record one tick; returns the pairs (a, b, distance) that are *newly* closer than the separation.

        Non-finite rows are ignored (an unknown position is no evidence of a conflict, the
        inbound validation drops non-finite telemetry anyway).
        """
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        ok = np.all(np.isfinite(p), axis=1)
        ids = [s for s, k in zip(sysids, ok) if k]
        p = p[ok]
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        if len(p) < 2:
            if self._below:
                self.time_below_s += dt
            self._below = set()
            return []
        if len(p) <= SMALL_FLEET:  # a few vehicles: the (n, n) distances cost less than building a tree
            dist = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1))
            np.fill_diagonal(dist, np.inf)
            self.min_separation = min(self.min_separation, float(dist.min()))
            close = np.argwhere(np.triu(dist < self.separation, 1))
        else:
            from scipy.spatial import (
                cKDTree,  # the [live] extra's; imported here so the offline core never needs it
            )

            tree = cKDTree(p)  # hundreds of vehicles: nearest neighbours, not the (n, n) distance matrix
            nearest, _ = tree.query(p, k=2)
            self.min_separation = min(self.min_separation, float(nearest[:, 1].min()))
            close = tree.query_pairs(self.separation, output_type="ndarray")
        d = {(int(i), int(j)): float(np.linalg.norm(p[i] - p[j])) for i, j in close}
        d = {k: v for k, v in d.items() if v < self.separation}  # query_pairs includes the radius itself
        now_below = {(ids[i], ids[j]) for i, j in d}
        if self._below:  # the interval since the last tick was spent below
            self.time_below_s += dt
        at = {s: k for k, s in enumerate(ids)}
        new = []
        for a, b in sorted(now_below - self._below):
            i, j = sorted((at[a], at[b]))
            new.append((a, b, d[(i, j)]))
        self.events += len(new)
        self._below = now_below
        return new

    @property
    def below(self) -> set[tuple[int, int]]:
        """The pairs currently closer than the separation."""
        return set(self._below)

    def summary(self) -> dict:
        return {
            "min_measured_separation_m": None
            if self.min_separation == math.inf
            else round(self.min_separation, 3),
            "time_below_separation_s": round(self.time_below_s, 3),
            "separation_events": self.events,
        }
