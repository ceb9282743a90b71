"""The mission's one way to command positions: proposals -> safety layer -> setpoint streams.

:class:`Commander` keeps what the mission *wants* for each vehicle it commands, and at every tick
passes all of it, with the measured positions, the obstacles and the monitor's brakes, through
:func:`gcs.safety.guard`; only what the layer returns reaches the streams.  A vehicle the layer
holds keeps its hold point until it is released (it does not creep with its measured position).
Holds are logged and recorded when they start, not at every tick.  Synchronous and socket-free:
the streams object is the edge.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from gcs.mission.setpoints import SetpointStreams
from gcs.safety import Envelope, SeparationMonitor, guard

log = logging.getLogger("gcs.mission.safe_setpoints")


class Commander:
    def __init__(
        self,
        streams: SetpointStreams,
        separation: float,
        env: Envelope,
        monitor: SeparationMonitor,
        record: Callable[..., None] = lambda kind, **f: None,
        bypass: bool = False,
    ) -> None:
        self.streams, self.separation, self.env, self.monitor = streams, separation, env, monitor
        self.record = record
        self.bypass = bypass  # tests only: what the mission did before the layer (proves the layer matters)
        self.wanted: dict[int, np.ndarray] = {}
        self.sent: dict[int, np.ndarray] = {}
        self.hold_at: dict[int, np.ndarray] = {}
        self.holds = 0  # hold events (a vehicle starts holding)
        self.clamps = 0  # ticks where the proposed stack was moved into the envelope
        self.unresolved = 0  # ticks where even holding could not keep the separation
        self._held: set[int] = set()
        self.frozen: set[int] = set()  # held exactly where they are (separation before the envelope)

    def want(self, sysid: int, point: np.ndarray) -> None:
        """The mission proposes ``point`` for ``sysid`` (sent at the next :meth:`tick`)."""
        self.wanted[sysid] = np.array(point, dtype=float).reshape(3)

    def release(self, sysid: int) -> None:
        """Stop commanding ``sysid`` (it left the plan to its autopilot, or the mission ends)."""
        self.wanted.pop(sysid, None)
        self.sent.pop(sysid, None)
        self.hold_at.pop(sysid, None)
        self._held.discard(sysid)
        self.frozen.discard(sysid)
        self.streams.stop(sysid)

    def release_all(self) -> None:
        for s in list(self.wanted):
            self.release(s)

    def commanded(self, sysid: int) -> np.ndarray | None:
        p = self.sent.get(sysid)
        return None if p is None else p.copy()

    def held(self, sysid: int) -> bool:
        return sysid in self._held

    def tick(self, positions: dict[int, np.ndarray | None], obstacles: list[np.ndarray]) -> None:
        """Guard every wanted point against the measured ``positions`` and send the result."""
        ids = sorted(self.wanted)
        if not ids:
            return
        proposed = np.array([self.wanted[s] for s in ids])
        measured = np.array([self._measured(s, positions.get(s)) for s in ids])
        if self.bypass:
            points, held = np.clip(proposed, self.env.lo, self.env.hi), np.zeros(len(ids), dtype=bool)
            self.frozen = set()
        else:
            braked = {s for pair in self.monitor.below for s in pair}
            hold_at = np.array([self.hold_at.get(s, np.full(3, np.nan)) for s in ids])
            g = guard(
                measured,
                proposed,
                self.separation,
                self.env,
                hold_at=hold_at,
                force_hold=np.array([s in braked for s in ids]),
                obstacles=np.array(obstacles).reshape(-1, 2, 3) if obstacles else None,
                names=ids,
            )
            points, held = g.points, g.held
            self.frozen = {s for s, f in zip(ids, g.frozen) if f}
            self.clamps += int(g.clamped)
            self.unresolved += int(g.unresolved)
            started = {s for s, h in zip(ids, held) if h} - self._held
            if started:
                self.holds += len(started)
                log.warning("safety: %s", "; ".join(g.reasons))
                self.record("safety_hold", sysids=sorted(started), reasons=g.reasons, unresolved=g.unresolved)
            elif g.unresolved and self.unresolved == 1:
                log.error("safety: cannot guarantee the separation even holding: %s", "; ".join(g.reasons))
        self._held = {s for s, h in zip(ids, held) if h}
        # what changed since the last point sent, as np.allclose(last, p, atol=1e-3) would say, for the
        # whole fleet at once (one allclose per vehicle was most of a 200-vehicle tick)
        nowhere = np.full(3, np.nan)
        lasts = np.array([self.sent.get(s, nowhere) for s in ids])
        same = np.all(
            np.abs(lasts - points) <= 1e-3 + 1e-5 * np.abs(points), axis=1
        )  # NaN (never sent): False
        for s, p, h, unchanged in zip(ids, points, held, same):
            if h:
                self.hold_at[s] = p.copy()
            else:
                self.hold_at.pop(s, None)
            stream = self.streams.streams.get(s)
            revive = stream is not None and not stream.active  # expired while we stalled: we still mean it
            if revive or not unchanged:
                self.sent[s] = p.copy()
                self.streams.set(s, (float(p[0]), float(p[1]), float(p[2])))
        self.streams.renew(ids)

    def _measured(self, sysid: int, p: np.ndarray | None) -> np.ndarray:
        """Where the leg starts: the measured position, else the last point sent, else the proposal."""
        if p is not None and np.all(np.isfinite(p)):
            return np.asarray(p, dtype=float)
        last = self.sent.get(sysid)
        return last if last is not None else self.wanted[sysid]
