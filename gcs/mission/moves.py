"""A move as a per-vehicle state machine: regroup, climb, across, descend -- each phase in lockstep.

Why not one shared deadline: when one vehicle overran, the remaining phases
went out back to back and became the straight-line move the phases exist to avoid.  Here:

* a phase advances only when every vehicle still in the move has arrived at its waypoint of that
  phase (vehicles with nothing to do in a phase are there already);
* a vehicle that does not arrive within its leg's deadline -- the time the leg takes at the vehicle's
  own speeds, times a margin (:mod:`gcs.fleet.speeds`), and never less than ``phase_timeout`` -- leaves
  the move (``dropped`` says which and why); the mission takes it out of the plan and holds it in its
  own column, and the others go on;
* the move always starts from the *measured* positions, and its first phase, the **regroup**,
  puts every vehicle vertically, in its own column, onto the nearest altitude of its own lattice
  (its slot's layer at some tree level).  Distinct slots have distinct lattices (checked at load),
  so after the regroup no two vehicles share an altitude, whatever state they were in: above the
  ceiling, all at one altitude, after a pause or a stall.  Recovery is this planned move, not a
  special case.

Pure: positions and time in, desired points out; the safety layer (:func:`gcs.safety.guard`)
disposes of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from gcs.mission.deconflict import transition

LegTimeout = Callable[[int, np.ndarray, np.ndarray], float]  # (sysid, from, to) -> seconds the leg may take


class Phase(IntEnum):
    REGROUP = 0
    CLIMB = 1
    ACROSS = 2
    DESCEND = 3
    DONE = 4


@dataclass
class MoveTick:
    """What the move wants now: a point per vehicle still in it, who left it, whether it is over."""

    desired: dict[int, np.ndarray]
    dropped: list[tuple[int, str]] = field(default_factory=list)
    phase: Phase = Phase.REGROUP
    done: bool = False


def regroup_points(start: np.ndarray, lattices: list[np.ndarray] | None, tol: float) -> np.ndarray:
    """Each vehicle straight up or down to the nearest altitude of its own lattice (if it is not on it)."""
    out = np.array(start, dtype=float).reshape(-1, 3)
    if lattices is None:
        return out
    for i, lattice in enumerate(lattices):
        z = out[i, 2]
        nearest = float(lattice[np.argmin(np.abs(lattice - z))])
        if abs(nearest - z) > tol:
            out[i, 2] = nearest
    return out


class Move:
    """Fly ``sysids`` from ``start`` (measured, (n, 3)) to ``target`` ((n, 3)) through the phases."""

    def __init__(
        self,
        sysids: list[int],
        start: np.ndarray,
        target: np.ndarray,
        tol: float,
        phase_timeout: float,
        now: float,
        lattices: list[np.ndarray] | None = None,
        stages: list[tuple[str, np.ndarray]] | None = None,
        leg_timeout: LegTimeout | None = None,
    ) -> None:
        """``stages`` (name, (n, 3)) replace the three phases after the regroup (the cells'
        waves, :func:`gcs.mission.deconflict.waved_transition`); by default climb, across, descend.

        ``phase_timeout`` is every leg's deadline at least; ``leg_timeout(sysid, a, b)``, if given, a
        longer one from the vehicle's own speeds, so a vehicle flying at its speed is never dropped."""
        self.sysids = list(sysids)
        self.tol, self.phase_timeout = tol, phase_timeout
        regroup = regroup_points(start, lattices, tol)
        if stages is None:
            climb, across, descend = transition(regroup, np.asarray(target, dtype=float).reshape(-1, 3))
            stages = [("climb", climb), ("across", across), ("descend", descend)]
        self.labels = [Phase.REGROUP] + [Phase[name.upper()] for name, _ in stages]
        self.waypoints = np.stack([regroup] + [np.asarray(p, dtype=float).reshape(-1, 3) for _, p in stages])
        self.index = {s: i for i, s in enumerate(self.sysids)}
        legs = np.concatenate([np.asarray(start, dtype=float).reshape(1, -1, 3), self.waypoints])
        self.deadlines = np.full(self.waypoints.shape[:2], float(phase_timeout))  # (stage, vehicle), seconds
        if leg_timeout is not None:
            for k in range(len(self.labels)):
                for i, s in enumerate(self.sysids):
                    self.deadlines[k, i] = max(phase_timeout, leg_timeout(s, legs[k, i], legs[k + 1, i]))
        self.active: set[int] = set(self.sysids)
        self.stage = 0
        self.since = now
        self.dropped: list[tuple[int, str]] = []

    @property
    def phase(self) -> Phase:
        return self.labels[self.stage] if self.stage < len(self.labels) else Phase.DONE

    def waypoint(self, sysid: int, phase: Phase | None = None) -> np.ndarray:
        k = min(self.stage, len(self.labels) - 1) if phase is None else self.labels.index(phase)
        return self.waypoints[k, self.index[sysid]]

    def leave(self, sysid: int) -> None:
        """The mission took ``sysid`` out of the plan (mode, link): the move goes on without it."""
        self.active.discard(sysid)

    def arrived(self, sysid: int, position: np.ndarray | None) -> bool:
        if position is None or not np.all(np.isfinite(position)):
            return False
        return bool(np.linalg.norm(np.asarray(position) - self.waypoint(sysid)) <= self.tol)

    def _late(self, positions: dict[int, np.ndarray | None]) -> list[int]:
        """The active vehicles not yet at their waypoint of this stage (one vectorised test for all)."""
        ids = sorted(self.active)
        p = np.array(
            [positions.get(s) if positions.get(s) is not None else (np.nan,) * 3 for s in ids], dtype=float
        )
        w = self.waypoints[self.stage, [self.index[s] for s in ids]]
        with np.errstate(invalid="ignore"):
            ok = np.linalg.norm(p.reshape(-1, 3) - w, axis=1) <= self.tol  # NaN: never arrived
        return [s for s, k in zip(ids, ok) if not k]

    def tick(self, now: float, positions: dict[int, np.ndarray | None]) -> MoveTick:
        dropped: list[tuple[int, str]] = []
        while self.stage < len(self.labels) and self.active:
            late = self._late(positions)
            if not late:
                self.stage += 1
                self.since = now
                continue
            overdue = [s for s in late if now - self.since > self.deadlines[self.stage, self.index[s]]]
            if overdue:
                for s in overdue:
                    self.active.discard(s)
                    dropped.append(
                        (
                            s,
                            (
                                f"not at its {self.phase.name.lower()} waypoint after "
                                f"{self.deadlines[self.stage, self.index[s]]:.0f} s"
                            ),
                        )
                    )
                continue
            break
        self.dropped += dropped
        done = self.stage >= len(self.labels) or not self.active
        return MoveTick({s: self.waypoint(s).copy() for s in sorted(self.active)}, dropped, self.phase, done)
