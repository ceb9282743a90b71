""":func:`guard`: the one gate between the mission's proposed setpoints and the link.

At every tick the mission proposes a point for each vehicle it commands.  The layer knows where
each vehicle is (measured), where it was told to hold (if it holds), and the obstacle columns of
vehicles it no longer commands, and it returns points with these guarantees:

1. every returned point is inside the fence box and under the ceiling (:func:`stack_clamp`: the
   stack of layers moves as a whole, so a clamp never merges two vehicles onto one altitude);
2. the straight-line legs *measured position -> returned point* of any two vehicles are at least
   ``separation`` apart, and each leg is at least ``separation`` from every obstacle column --
   whenever holding would achieve it (precondition: the hold legs themselves are safe);
3. when a proposal cannot be guaranteed, that vehicle *holds* (its hold point: where it was told
   to hold, else where it is, clamped into the envelope in its own column) and the reason is
   returned for the log.  The planner waits; safety does not.

Conflicts are resolved greedily: the vehicle in most conflicts holds first (ties: the longer
leg), and the check repeats, so at most n rounds.  If conflicts remain among holding vehicles
alone, ``unresolved`` says so: no command can make it safe and the runtime monitor (measured
positions) is what reports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.safety.envelope import Envelope, stack_clamp
from gcs.safety.geometry import leg_distances, obstacle_distances


@dataclass(frozen=True)
class Guarded:
    """What the layer lets through: ``points`` (n, 3), which vehicles hold, and why."""

    points: np.ndarray
    held: np.ndarray  # (n,) bool
    reasons: list[str] = field(default_factory=list)
    clamped: bool = False
    unresolved: bool = False


def _finite_rows(a: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(a), axis=-1)


def guard(measured: np.ndarray, proposed: np.ndarray, separation: float, env: Envelope,
          hold_at: np.ndarray | None = None, force_hold: np.ndarray | None = None,
          obstacles: np.ndarray | None = None, names: list[int] | None = None) -> Guarded:
    """Filter proposed setpoints (n, 3) of vehicles at ``measured`` (n, 3); see the module doc.

    ``hold_at`` (n, 3, NaN rows = none): a hold point to keep (a vehicle already holding keeps its
    point, it does not creep with its measured position).  ``force_hold`` (n,) bool: vehicles that
    must hold whatever they were proposed (the monitor braked them).  ``obstacles`` (k, 2, 3):
    segments nobody's leg may come near.  A measured row that is not finite is replaced by the
    proposal (nothing better is known) and that vehicle holds there.
    """
    measured = np.array(measured, dtype=float).reshape(-1, 3)
    proposed = np.array(proposed, dtype=float).reshape(-1, 3)
    n = len(measured)
    names = list(range(n)) if names is None else list(names)
    reasons: list[str] = []
    held = np.zeros(n, dtype=bool) if force_hold is None else np.array(force_hold, dtype=bool).copy()
    for i in np.flatnonzero(held):
        reasons.append(f"sysid {names[i]}: braked (monitor)")
    bad_prop = ~_finite_rows(proposed)
    for i in np.flatnonzero(bad_prop & ~held):
        reasons.append(f"sysid {names[i]}: proposed setpoint {proposed[i].tolist()} is not finite")
    held |= bad_prop
    bad_meas = ~_finite_rows(measured)
    for i in np.flatnonzero(bad_meas):
        reasons.append(f"sysid {names[i]}: no finite measured position")
    measured[bad_meas] = np.where(bad_prop[bad_meas, None], 0.0, proposed[bad_meas])

    # hold points: kept if given, else where the vehicle is; clamped as one stack
    hold = measured.copy()
    if hold_at is not None:
        h = np.array(hold_at, dtype=float).reshape(-1, 3)
        keep = _finite_rows(h)
        hold[keep] = h[keep]
    hold = stack_clamp(hold, env) if n else hold

    # proposals: clamped as one stack (vehicles that hold anyway do not take part)
    chosen = hold.copy()
    clamped = False
    go = ~held
    if go.any():
        c = stack_clamp(proposed[go], env)
        clamped = not np.allclose(c, proposed[go])
        if clamped:
            reasons.append("proposed stack outside the envelope: moved as one stack")
        chosen[go] = c

    obst = np.zeros((0, 2, 3)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 2, 3)
    unresolved = False
    for _ in range(n + 1):
        d = leg_distances(measured, chosen) if n else np.zeros((0, 0))
        pair = d < separation
        od = obstacle_distances(measured, chosen, obst)
        near_obstacle = np.any(od < separation, axis=1) if od.size else np.zeros(n, dtype=bool)
        movers = ~held
        hit = movers & near_obstacle
        if hit.any():
            for i in np.flatnonzero(hit):
                reasons.append(f"sysid {names[i]}: leg within {separation} m of an obstacle column: holds")
            held |= hit
            chosen[hit] = hold[hit]
            continue
        conflicts = (pair.sum(axis=1)) * movers
        if conflicts.max(initial=0) == 0:
            unresolved = bool(pair.any() or near_obstacle.any())
            break
        length = np.linalg.norm(chosen - measured, axis=1)
        score = conflicts * 1e6 + length * movers
        i = int(np.argmax(score))
        others = [names[j] for j in np.flatnonzero(pair[i])]
        reasons.append(f"sysid {names[i]}: leg within {separation} m of sysid(s) {others}: holds")
        held[i] = True
        chosen[i] = hold[i]
    return Guarded(points=chosen, held=held, reasons=reasons, clamped=clamped, unresolved=unresolved)
