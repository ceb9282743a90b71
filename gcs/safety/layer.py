""":func:`guard`: the one gate between the mission's proposed setpoints and the link.

At every tick the mission proposes a point for each vehicle it commands.  The layer knows where
each vehicle is (measured), where it was told to hold (if it holds), and the obstacle columns of
vehicles it no longer commands.  Each vehicle gets the first of three candidates that keeps every
leg (*measured position -> commanded point*) at least ``separation`` from every other vehicle's
leg and from every obstacle:

1. **go**: its proposal, with the proposals clamped into the envelope as one stack
   (:func:`stack_clamp`: a clamp never merges two layers onto one altitude);
2. **hold**: the point it already holds at, else where it is, clamped into the envelope as one
   stack (a vehicle above the ceiling comes down in its own column);
3. **freeze**: exactly where it is (a leg of length zero), even outside the envelope -- chosen
   only when holding inside the envelope would bring it near another vehicle.  Separation comes
   before the ceiling.

Guarantees, checked by property tests:

* every point is finite; every point is inside the envelope unless that vehicle is frozen;
* if the measured positions are ``separation`` apart (from each other and from the obstacles),
  so are all the returned legs -- because freezing everyone is then safe and a conflict always
  steps one of its vehicles down a candidate;
* otherwise ``unresolved`` is set: no command can undo a conflict that already exists; the
  runtime monitor (measured positions) records it.

Who steps down first: the vehicle in the most conflicts among those on the highest candidate
(ties: the longer leg), one at a time, so at most 2n rounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.safety.envelope import Envelope, stack_clamp
from gcs.safety.geometry import close_legs, obstacle_distances


@dataclass(frozen=True)
class Guarded:
    """What the layer lets through: ``points`` (n, 3), which vehicles hold, and why."""

    points: np.ndarray
    held: np.ndarray  # (n,) bool
    reasons: list[str] = field(default_factory=list)
    clamped: bool = False
    unresolved: bool = False
    frozen: np.ndarray | None = None  # (n,) bool: held exactly where measured (maybe outside the envelope)


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a), axis=-1)


GO, HOLD, FREEZE = 0, 1, 2


def guard(
    measured: np.ndarray,
    proposed: np.ndarray,
    separation: float,
    env: Envelope,
    hold_at: np.ndarray | None = None,
    force_hold: np.ndarray | None = None,
    obstacles: np.ndarray | None = None,
    names: list[int] | None = None,
) -> Guarded:
    """Filter proposed setpoints (n, 3) of vehicles at ``measured`` (n, 3); see the module doc.

    ``hold_at`` (n, 3, NaN rows = none): the point a vehicle already holds at (kept as it is: a
    holding vehicle does not creep with its measured position).  ``force_hold`` (n,) bool:
    vehicles that must not go whatever they were proposed (the monitor braked them).
    ``obstacles`` (k, 2, 3): segments nobody's leg may come near.  A measured row that is not
    finite is replaced by the proposal (nothing better is known).
    """
    measured = np.array(measured, dtype=float).reshape(-1, 3)
    proposed = np.array(proposed, dtype=float).reshape(-1, 3)
    n = len(measured)
    names = list(range(n)) if names is None else list(names)
    reasons: list[str] = []
    level = np.full(n, GO)
    if force_hold is not None:
        forced = np.array(force_hold, dtype=bool)
        level[forced] = HOLD
        reasons += [f"sysid {names[i]}: braked (monitor)" for i in np.flatnonzero(forced)]
    bad_prop = ~_finite_rows(proposed)
    reasons += [
        f"sysid {names[i]}: proposed setpoint {proposed[i].tolist()} is not finite"
        for i in np.flatnonzero(bad_prop)
    ]
    level[bad_prop] = np.maximum(level[bad_prop], HOLD)
    bad_meas = ~_finite_rows(measured)
    reasons += [f"sysid {names[i]}: no finite measured position" for i in np.flatnonzero(bad_meas)]
    measured[bad_meas] = np.where(bad_prop[bad_meas, None], 0.0, proposed[bad_meas])
    if n == 0:
        return Guarded(points=measured, held=np.zeros(0, dtype=bool))

    hold = stack_clamp(measured, env)
    if hold_at is not None:
        h = np.array(hold_at, dtype=float).reshape(-1, 3)
        keep = _finite_rows(h) & env.contains(h)  # a frozen point outside the envelope is not a hold point
        hold[keep] = h[keep]
    go = proposed.copy()
    clamped = False
    movers = level == GO
    if movers.any():
        c = stack_clamp(proposed[movers], env)
        clamped = not np.allclose(c, proposed[movers])
        if clamped:
            reasons.append("proposed stack outside the envelope: moved as one stack")
        go[movers] = c
    candidates = np.stack([go, hold, measured])  # (3, n, 3): go, hold, freeze

    obst = np.zeros((0, 2, 3)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 2, 3)
    unresolved = False
    for _ in range(2 * n + 1):
        chosen = candidates[level, np.arange(n)]
        pair = close_legs(measured, chosen, separation)
        od = obstacle_distances(measured, chosen, obst)
        near = np.any(od < separation, axis=1) if od.size else np.zeros(n, dtype=bool)
        count = pair.sum(axis=1) + near * n  # an obstacle cannot step down: it counts for all
        open_ = (count > 0) & (level < FREEZE)
        if not open_.any():
            unresolved = bool(pair.any() or near.any())
            break
        top = level[open_].min()  # step down the vehicles that still go before those that hold
        pick = open_ & (level == top)
        length = np.linalg.norm(chosen - measured, axis=1)
        i = int(np.argmax(np.where(pick, count * 1e6 + length, -1.0)))
        others = [names[j] for j in np.flatnonzero(pair[i])]
        what = f"sysid(s) {others}" if others else "an obstacle column"
        level[i] += 1
        reasons.append(
            f"sysid {names[i]}: leg within {separation} m of {what}: "
            f"{'holds' if level[i] == HOLD else 'freezes where it is'}"
        )
    chosen = candidates[level, np.arange(n)]
    return Guarded(
        points=chosen,
        held=level > GO,
        reasons=reasons,
        clamped=clamped,
        unresolved=unresolved,
        frozen=level == FREEZE,
    )
