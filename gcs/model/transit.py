"""A real vehicle's step: how long the move to the next nodes takes, so offline time passes as live time does.

The paper's step is one second and its MAVs arrive at once.  A real fleet flies every move in the
live mission's lockstep phases (:mod:`gcs.mission.moves`): everyone climbs to the higher of its two
altitudes, crosses at its guided speed, descends, settles, and only then observes -- about a minute
per step for ArduCopter at 5 m/s across, 2.5 up and 1.5 down over the demo field, while the targets
walk on.  ArduCopter also takes its time over the last metres of every leg (its position controller
closing to within the arrival tolerance): ``approach_s`` per phase that moves anyone, measured on
SITL flights.  :meth:`TransitModel.step_seconds` is that time per run, from the nodes before and after
(each vehicle at its slot's altitude above its node), so ``gcs simulate`` with ``[vehicle_model]
kind = "transit"`` predicts what a real fleet scores, not an idealised one.  Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicles.core.quadtree import QuadTree


def leg_seconds(distance: np.ndarray, speed: float, accel: float) -> np.ndarray:
    """A trapezoidal speed profile over ``distance``: up to ``speed`` at ``accel`` and down again (a triangle
    when the leg is too short to reach it); 0 for no leg."""
    d = np.asarray(distance, dtype=float)
    full = d / speed + speed / accel
    short = 2.0 * np.sqrt(np.maximum(d, 0.0) / accel)
    return np.where(d <= 0.0, 0.0, np.where(d >= speed * speed / accel, full, short))


@dataclass(frozen=True)
class TransitModel:
    """Guided speeds (m/s), acceleration (m/s^2), and the fixed part of every step (s)."""

    horizontal: float = 5.0
    up: float = 2.5
    down: float = 1.5
    accel: float = 1.0
    settle_s: float = 1.0  # the dwell before a step's observations count ([gcs] settle_s)
    overhead_s: float = 0.0  # per step: command and setpoint latency (measured)
    layer_m: float = 0.0  # slot i flies i x this above its node ([gcs] vertical_spacing_m)
    approach_s: float = 0.0  # per phase that moves anyone: closing the last metres to the waypoint (measured)

    def positions(self, tree: QuadTree, nodes: np.ndarray) -> np.ndarray:
        """(R, A, 3) hover points: node centres, slot i ``i * layer_m`` higher."""
        p = tree.centre[np.asarray(nodes, dtype=np.int64)].astype(float)
        p[..., 2] += self.layer_m * np.arange(p.shape[-2])
        return p

    def step_seconds(self, tree: QuadTree, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """(R,) seconds from the observation at ``before`` (R, A) to the one at ``after``: the three
        lockstep phases, each as long as its slowest vehicle, then the fixed part."""
        return self.between(self.positions(tree, before), self.positions(tree, after))

    def between(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(R,) seconds of the lockstep move from points ``a`` to ``b`` (R, A, 3): what :meth:`step_seconds`
        times, open to points that are not hover points (a spare climbing in from its pad, :mod:`endurance`)."""
        high = np.maximum(a[..., 2], b[..., 2])
        phases = (
            leg_seconds(high - a[..., 2], self.up, self.accel).max(axis=-1),
            leg_seconds(
                np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]), self.horizontal, self.accel
            ).max(axis=-1),
            leg_seconds(high - b[..., 2], self.down, self.accel).max(axis=-1),
        )
        return (
            sum(p + np.where(p > 0, self.approach_s, 0.0) for p in phases) + self.settle_s + self.overhead_s
        )
